#!/usr/bin/env bash
# The Python bindings end to end from a checkout (README "Python"): a fresh virtual
# environment in a temporary folder, maturin, NumPy and pytest from PyPI, the wheel built
# from crates/python, installed, and tests/test_smoke.py run against it on a simulator frame.
#
# Run after `cargo test --workspace` (as .ci/run does): the wheel then compiles only pyo3
# and the bindings (~1.5 min on two cores), reusing the workspace's artifacts. maturin
# builds in the dev profile (pyproject.toml), whose dependency artifacts are the ones
# `cargo test --workspace` built (the same fingerprints); `maturin build --profile test`
# would not do: it runs `cargo rustc --profile test`, which compiles the library in test
# mode (a test harness, not an importable module).
set -euo pipefail
cd "$(dirname "$0")/../.."
python=${PYTHON:-python3}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

"$python" -m venv "$tmp/venv"
"$tmp/venv/bin/pip" install --quiet "maturin>=1.9,<2" numpy pytest
"$tmp/venv/bin/maturin" build --manifest-path crates/python/Cargo.toml --out "$tmp/wheels"
"$tmp/venv/bin/pip" install --quiet "$tmp"/wheels/geotask-*.whl

# One simulator frame (640x480 RGB) for the ranking test, read back through numpy.
cargo xtask render --task insertion --out "$tmp/insertion.png"
GEOTASK_FRAME="$tmp/insertion.png" "$tmp/venv/bin/python" -m pytest -q -p no:cacheprovider \
    crates/python/tests
