#!/usr/bin/env bash
# The single entry point for every test of the project (what CI runs).
# Unit, property and closed-loop tests run with cargo-nextest; the test
# profile is optimised (see Cargo.toml) so the lockstep flights stay fast.
set -euo pipefail
cd "$(dirname "$0")"
cargo nextest run --workspace --no-fail-fast "$@"
