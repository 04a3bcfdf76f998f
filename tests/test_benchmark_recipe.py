"""Regression: the first sequence of the published benchmark data set, bit for bit.

The digest covers every array and table of the sequence (docs/store-format.md). It changes
whenever the simulator, the sensor model, the filter or the store layout changes what is
written; each change of it must be explained here, and the README's fingerprint of the full
data set (120 sequences) rebuilt and updated with it.

History:
- 7ce05a0e...: first release of the store (simulator, DOGMa; labels still empty).
- fc75ac3a...: every build now writes the automatic labels (labels/cells, labels/boxes).
"""

import pytest
import zarr

from dogma_bench.sim import load_recipe
from dogma_bench.pipeline import build_store
from tests.conftest import DATASETS, ROOT

SEQ_00000_DIGEST = "fc75ac3ad9d7f1762c4e752bc03cc9d1397d9050b7a03110325be5aea71d061a"
FULL_FINGERPRINT = "1f146c66026255ae59223438ea443a3dc1f56281aeb6ffe18fcfdd2573bbbead"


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
