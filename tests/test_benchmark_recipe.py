"""Regression: the first sequence of the published benchmark data set, bit for bit.

The digest covers every array and table of the sequence (docs/store-format.md). It changes
whenever the simulator, the sensor model, the filter or the store layout changes what is
written; each change of it must be explained here, and the README's fingerprint of the full
data set (120 sequences) rebuilt and updated with it.

History:
- 7ce05a0e...: first release of the store (simulator, DOGMa; labels still empty).
- fc75ac3a...: every build now writes the automatic labels (labels/cells, labels/boxes).
- 2e15add9...: benchmark-small v2, labels version 2 (issue 14): box extents from the cells' footprint
  without size bias, boxes placed on the face toward the sensor, flicker tracks dropped; the DOGMa
  and truth are unchanged (a fresh build and a relabel of the v1 store give the same digests).
  The full data set's fingerprint moved from 1f146c66... (v1, still listed in
  dogma_bench/store/versions.py) to 1e8330cd....
- a8dace52...: the same v2 built on a CPU with AVX2 and no AVX-512 (an AMD EPYC): numpy's vectorised
  float64 sin/cos/exp and libm differ in the last bit between CPU families. Full data set: fa00ab05...
  (an ``other_builds`` entry of v2 in dogma_bench/store/versions.py).
- 2e963681...: benchmark-small v3 (issue 26): transcendentals from IEEE-exact operations, no BLAS or libm in
  the data path, box-muller-simd normals (one digest on every CPU; tests/test_cpu_independent.py builds
  it with every CPU-specific path off); occluders, groups, crossings behind parked cars, 36 pedestrians
  and 9 cars; labels version 3 (car pieces joined, occlusions bridged, ``occluded`` label boxes).
  Full data set: 5d5c5075....
"""

import pytest
import zarr

from dogma_bench.sim import load_recipe
from dogma_bench.pipeline import build_store
from tests.conftest import DATASETS, ROOT

SEQ_00000_DIGEST = "2e9636810b14e8859a0eaedbd7f809987aba43c0e5c4af81fce83758183188fc"
FULL_FINGERPRINT = "5d5c50756eb76ddd70de48246c19dce6a4032f4ddcfa7508d74b8c163515490a"


def test_benchmark_small_recipe():
    recipe = load_recipe(DATASETS / "benchmark-small.toml")
    assert (recipe.sequences, recipe.frames, recipe.grid) == (120, 100, "small")


@pytest.mark.slow
def test_first_sequence_of_benchmark_small_is_reproduced(tmp_path):
    build_store(DATASETS / "benchmark-small.toml", tmp_path / "b.zarr", sequences=1, workers=1, progress=False)
    digest = zarr.open_group(str(tmp_path / "b.zarr" / "sequences" / "seq-00000"), mode="r").attrs["digest"]
    assert digest == SEQ_00000_DIGEST


def test_readme_publishes_the_fingerprint():
    from dogma_bench.store.versions import current_version

    assert FULL_FINGERPRINT in (ROOT / "README.md").read_text()
    assert current_version("benchmark-small").fingerprints == (FULL_FINGERPRINT,)  # one build on every CPU
