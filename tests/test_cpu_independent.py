"""The data set's numbers do not depend on the CPU's vector extensions (docs/determinism.md).

A fresh process builds the first sequence of benchmark-small with every CPU-specific code path
we know of turned off: NumPy's runtime dispatch (every dispatched feature this CPU has, named in
``NPY_DISABLE_CPU_FEATURES``), numba compiling for a generic x86-64 (``NUMBA_CPU_NAME=generic``:
SSE2, no AVX, no FMA), glibc's FMA/AVX2 variants of libm (``GLIBC_TUNABLES``), OpenBLAS' per-CPU
kernels (``OPENBLAS_CORETYPE=Prescott``) and torch's vectorised CPU kernels
(``ATEN_CPU_CAPABILITY=default``). Another process builds it as it runs by default. Both must give
the one pinned digest: there are no per-CPU pins.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from tests.conftest import DATASETS, ROOT

from tests.test_benchmark_recipe import SEQ_00000_DIGEST as V3_FIRST_SEQUENCE_DIGEST  # the one pin, explained there

_CPU_VARS = ("NPY_DISABLE_CPU_FEATURES", "NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES", "GLIBC_TUNABLES",
             "OPENBLAS_CORETYPE", "ATEN_CPU_CAPABILITY")


def default_cpu_env() -> dict[str, str]:
    """This process' environment without any of the variables that steer CPU-specific code."""
    env = {k: v for k, v in os.environ.items() if k not in _CPU_VARS}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return env


def generic_cpu_env() -> dict[str, str]:
    """:func:`default_cpu_env` with every CPU-specific code path turned off."""
    from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__

    env = default_cpu_env()
    env.update(
        # NumPy refuses to disable its baseline, and only dispatched features that are on matter
        NPY_DISABLE_CPU_FEATURES=" ".join(f for f in __cpu_dispatch__ if __cpu_features__.get(f)),
        NUMBA_CPU_NAME="generic",
        GLIBC_TUNABLES="glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4,-AVX512F",
        OPENBLAS_CORETYPE="Prescott",
        ATEN_CPU_CAPABILITY="default",
    )
    return env


# what the child reports besides its result: which of NumPy's dispatched features it still ran
# and which CPU numba compiled for
_REPORT = """
from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
import numba.core.config
report["numpy_dispatched_on"] = [f for f in __cpu_dispatch__ if __cpu_features__.get(f)]
report["numba_cpu"] = numba.core.config.CPU_NAME or "host"
print("REPORT " + json.dumps(report))
"""


def run_child(code: str, env: dict[str, str], timeout: float = 1200) -> dict:
    """Run ``code`` (which fills a dict ``report``) in a fresh Python; its report, with the CPU facts."""
    src = "import json\nreport = {}\n" + code + _REPORT
    proc = subprocess.run([sys.executable, "-c", src], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-3000:]
    line = [ln for ln in proc.stdout.splitlines() if ln.startswith("REPORT ")][-1]
    return json.loads(line[len("REPORT "):])


_BUILD = f"""
import tempfile, zarr
from pathlib import Path
from dogma_bench.pipeline import build_store
with tempfile.TemporaryDirectory() as tmp:
    out = Path(tmp) / "b.zarr"
    build_store(Path({str(DATASETS / "benchmark-small.toml")!r}), out, sequences=1, workers=1, progress=False)
    report["digest"] = zarr.open_group(str(out / "sequences" / "seq-00000"), mode="r").attrs["digest"]
"""


@pytest.mark.slow
def test_first_sequence_is_the_same_on_a_generic_cpu():
    generic = run_child(_BUILD, generic_cpu_env())
    assert generic["numpy_dispatched_on"] == [] and generic["numba_cpu"] == "generic"
    default = run_child(_BUILD, default_cpu_env())
    assert default["numba_cpu"] == "host"
    assert generic["digest"] == default["digest"]
    assert default["digest"] == V3_FIRST_SEQUENCE_DIGEST


_NAIVE = """
import hashlib
import numpy as np
from dogma_bench.grid import preset
from dogma_bench.naive import naive_frame
grid = preset("small")
rng = np.random.default_rng(5)
h = hashlib.sha256()
for _ in range(4):
    state = np.zeros((7, grid.rows, grid.cols), np.float32)
    state[0] = rng.random(grid.shape)  # m_occ: about a third of the cells occupied and fast enough to join a box
    state[2:4] = (rng.random((2, *grid.shape)) * 6.0 - 3.0)  # velocities east/north, m/s
    score, boxes = naive_frame(state, grid)
    h.update(score.tobytes())
    h.update(np.asarray(boxes, dtype=np.float64).tobytes())
    report.setdefault("boxes", 0)
    report["boxes"] += len(boxes)
report["digest"] = h.hexdigest()
"""


def test_naive_predictor_is_the_same_on_a_generic_cpu():
    generic = run_child(_NAIVE, generic_cpu_env(), timeout=300)
    default = run_child(_NAIVE, default_cpu_env(), timeout=300)
    assert generic["numpy_dispatched_on"] == [] and default["boxes"] > 100
    assert generic["digest"] == default["digest"]
