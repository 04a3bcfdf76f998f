"""Regression: the first sequence of the published benchmark data set, bit for bit.

The digest covers every array and table of the sequence (docs/store-format.md). It changes
whenever the simulator, the sensor model, the filter or the store layout changes what is
written; each change of it must be explained here, and the README's fingerprint of the full
data set (120 sequences) rebuilt and updated with it.

History:
- 7ce05a0e...: first release of the store (simulator, DOGMa; labels still empty).
"""

import pytest
import zarr

from dogma_bench.sim import load_recipe
from dogma_bench.store import build_store
from tests.conftest import DATASETS, ROOT

SEQ_00000_DIGEST = "7ce05a0ea243d7b22597775c708491218c475432fad28bae2688df1879464914"
FULL_FINGERPRINT = "344df97e54ad3aaf4b0c54ae9a48c21a73c4a30b420511785d2ca05423009fe3"


def test_benchmark_small_recipe():
    recipe = load_recipe(DATASETS / "benchmark-small.toml")
    assert (recipe.sequences, recipe.frames, recipe.grid) == (120, 100, "small")


@pytest.mark.slow
def test_first_sequence_of_benchmark_small_is_reproduced(tmp_path):
    build_store(DATASETS / "benchmark-small.toml", tmp_path / "b.zarr", sequences=1, workers=1, progress=False)
    digest = zarr.open_group(str(tmp_path / "b.zarr" / "sequences" / "seq-00000"), mode="r").attrs["digest"]
    assert digest == SEQ_00000_DIGEST


def test_readme_publishes_the_fingerprint():
    assert FULL_FINGERPRINT in (ROOT / "README.md").read_text()
