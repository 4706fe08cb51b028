#!/usr/bin/env bash
# Python lints: ruff (lint and format) on the package, its tests and the Python benchmarks;
# mypy (strict) on the package; stubtest of _ridegym.pyi against the compiled module.
# Configuration in py-bindings/pyproject.toml. Uses the venv of scripts/test-python.sh
# (RIDEGYM_VENV, default .venv) with requirements-test.txt installed and the package built
# (scripts/test-python.sh calls this after `maturin develop`).
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${RIDEGYM_VENV:-.venv}"
py="$(cd "$venv" && pwd)/bin/python"
config=py-bindings/pyproject.toml
paths=(py-bindings/python py-bindings/tests benchmarks/python)
echo "== ruff check"
"$py" -m ruff check --config "$config" "${paths[@]}"
echo "== ruff format --check"
"$py" -m ruff format --check --config "$config" "${paths[@]}"
echo "== mypy"
(cd py-bindings && "$py" -m mypy --config-file pyproject.toml)
echo "== stubtest ridegym._ridegym"
(cd py-bindings && "$py" -m mypy.stubtest --concise --mypy-config-file pyproject.toml ridegym._ridegym)
echo "stubtest: no findings"
