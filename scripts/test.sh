#!/usr/bin/env bash
# The whole test suite: the README's one test command.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --workspace --release --locked
