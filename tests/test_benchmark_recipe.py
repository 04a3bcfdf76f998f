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
- a8dace52...: the same v2 built on a CPU with AVX2 and no AVX-512 (an AMD EPYC, 2026-12-17): numpy's
  vectorised float64 sin/cos/exp differ in the last bit between the two CPU families, so a build is
  bit-identical within a family only. Full data set: fa00ab05... (an ``other_builds`` entry of v2 in
  dogma_bench/store/versions.py). Until the build avoids those kernels, the pin is per family.
"""

import pytest
import zarr

from dogma_bench.sim import load_recipe
from dogma_bench.pipeline import build_store
from tests.conftest import DATASETS, ROOT

SEQ_00000_DIGEST = {  # by CPU family (see the history above)
    "avx512": "2e15add9f616d60c90e0cf543dd0e72d9111077dcb6199b26560f44c25f98de1",
    "avx2": "a8dace52c5a4cad0546298e47a25b015676c144160d9d936c4a45180f918a9f8",
}
FULL_FINGERPRINT = "1e8330cd110ca0ee837d033dad0b558fffc1805bfd5c88958e3f00ef3379f88e"
AVX2_FINGERPRINT = "fa00ab05f6afb6ae52563ee9d04b4e50405d03e31c3a9daeb76160a491af3542"


def cpu_family() -> str:
    """Which of numpy's float64 transcendental kernels this CPU runs (AVX-512 ones or the others)."""
    from numpy._core._multiarray_umath import __cpu_features__

    return "avx512" if __cpu_features__.get("AVX512_SKX") else "avx2"


def test_benchmark_small_recipe():
    recipe = load_recipe(DATASETS / "benchmark-small.toml")
    assert (recipe.sequences, recipe.frames, recipe.grid) == (120, 100, "small")


@pytest.mark.slow
def test_first_sequence_of_benchmark_small_is_reproduced(tmp_path):
    build_store(DATASETS / "benchmark-small.toml", tmp_path / "b.zarr", sequences=1, workers=1, progress=False)
    digest = zarr.open_group(str(tmp_path / "b.zarr" / "sequences" / "seq-00000"), mode="r").attrs["digest"]
    assert digest == SEQ_00000_DIGEST[cpu_family()]


def test_readme_publishes_the_fingerprint():
    from dogma_bench.store.versions import current_version

    assert FULL_FINGERPRINT in (ROOT / "README.md").read_text()
    assert current_version("benchmark-small").fingerprint == FULL_FINGERPRINT
    assert current_version("benchmark-small").fingerprints == (FULL_FINGERPRINT, AVX2_FINGERPRINT)
    assert AVX2_FINGERPRINT in (ROOT / "README.md").read_text()
