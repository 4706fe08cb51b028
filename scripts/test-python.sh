#!/usr/bin/env bash
# Builds the Python package into a venv, runs its lints (scripts/lint-python.sh) and its tests
# (py-bindings/tests).
# The venv is RIDEGYM_VENV (default .venv at the repository root); it is created if missing.
# Dependencies are pinned in py-bindings/requirements-test.txt; stable-baselines3 pulls in
# torch (several GB with its CUDA wheels), so the first run takes a while.
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${RIDEGYM_VENV:-.venv}"
if [ ! -x "$venv/bin/python" ]; then
    python3 -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r py-bindings/requirements-test.txt
# The server binary, for the remote-client tests (py-bindings/tests/test_remote.py).
cargo build --release --locked --bin ridegym
# maturin develop installs into the active venv.
VIRTUAL_ENV="$(cd "$venv" && pwd)" PATH="$(cd "$venv" && pwd)/bin:$PATH" \
    "$venv/bin/maturin" develop --release --quiet -m py-bindings/Cargo.toml
RIDEGYM_VENV="$venv" bash scripts/lint-python.sh
"$venv/bin/python" -m pytest -q py-bindings/tests "$@"
