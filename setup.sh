#!/usr/bin/env bash
# Set up dogma-bench on a fresh machine and run the main job.
#
#   bash setup.sh                 # .venv + torch 2.13.0 (CPU) + the package, then the main job
#   bash setup.sh --install-only  # the same without the main job
#
# torch is installed first, pinned, so that the package's own range (torch>=2.2,<3) is already
# met and pip never pulls a multi-GB CUDA build.
set -euo pipefail
cd "$(dirname "$0")"

PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check "torch==2.13.0"
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e ".[test]"

if [ "${1:-}" != "--install-only" ]; then
    # the main job: simulate a scene of the default recipe, draw it, run the DOGMa, draw that
    .venv/bin/dogma-bench scene datasets/small.toml --seed 0 --frame 30 --out out/scene.png
    .venv/bin/dogma-bench dogma datasets/small.toml --seed 0 --frame 30 --out out/dogma.png
    # ... and build the tiny data set store (kept and reused when run again)
    .venv/bin/dogma-bench build datasets/tiny.toml --out out/tiny.zarr
    .venv/bin/dogma-bench info out/tiny.zarr
fi
