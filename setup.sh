#!/usr/bin/env bash
# Set up dogma-bench on a fresh machine and run the main job.
#
#   bash setup.sh                 # .venv + torch 2.13.0 (CPU) + the package, then the demo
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
# the nuScenes devkit, the reference the distance-AP test compares with: its metadata pins
# numpy < 2 (it runs on numpy 2), so it goes in without its dependencies (the ones its modules
# import are in the test extra above); pip's notice about that pin goes to .venv/nuscenes-devkit-install.log
.venv/bin/python -m pip install --quiet --disable-pip-version-check --no-deps "nuscenes-devkit==1.2.0" \
    2> .venv/nuscenes-devkit-install.log || { cat .venv/nuscenes-devkit-install.log >&2; exit 1; }

if [ "${1:-}" != "--install-only" ]; then
    # the main job: three unseen benchmark-small sequences built and labelled, the naive reference
    # and both shipped baselines run and scored side by side, a report and a Rerun recording
    # (all under dogma-bench-demo/; a rerun reuses what is there)
    .venv/bin/dogma-bench demo --out dogma-bench-demo
fi
