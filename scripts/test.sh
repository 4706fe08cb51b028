#!/usr/bin/env bash
# The whole test suite, the README's one test command: the Rust workspace (physics, env,
# baselines, CLI and server) and the Python package (gymnasium, stable-baselines3).
set -euo pipefail
cd "$(dirname "$0")/.."
echo "== Rust tests"
cargo test --workspace --release --locked
echo "== Python tests"
bash scripts/test-python.sh
