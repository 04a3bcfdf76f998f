"""Data set versions: the published fingerprints, and how stores and leaderboard entries are named by them."""

import copy
import json

from dogma_bench.leaderboard import render_markdown
from dogma_bench.leaderboard.entries import BENCHMARK_SMALL_FINGERPRINT, is_current
from dogma_bench.leaderboard.site import build_site
from dogma_bench.store import open_store
from dogma_bench.store.check import store_info
from dogma_bench.store.versions import LABELS_VERSION, VERSIONS, current_version, find_version, version_label
from tests.test_leaderboard_site import _entry

V1 = "1f146c66026255ae59223438ea443a3dc1f56281aeb6ffe18fcfdd2573bbbead"


def test_every_published_fingerprint_is_listed_once():
    fingerprints = [v.fingerprint for v in VERSIONS]
    assert len(set(fingerprints)) == len(fingerprints) and all(len(f) == 64 for f in fingerprints)
    assert find_version(V1).version == 1  # the first release stays listed
    newest = current_version("benchmark-small")
    assert newest.fingerprint == BENCHMARK_SMALL_FINGERPRINT and newest.labels_version == LABELS_VERSION
    assert newest.version > 1


def test_versions_are_named_for_readers():
    assert version_label(BENCHMARK_SMALL_FINGERPRINT) == f"benchmark-small v{current_version('benchmark-small').version}"
    assert version_label(V1).startswith("benchmark-small v1 (older version")
    assert version_label("0" * 64) == "unpublished data set" and version_label(None) == "unpublished data set"


def test_an_entry_scored_on_an_older_version_is_shown_as_such(tmp_path):
    new = _entry("new model", "lab a", ap=0.30, auc=0.90, position=0.2, ms=10.0)
    new["data_fingerprint"] = BENCHMARK_SMALL_FINGERPRINT
    old = _entry("old model", "lab b", ap=0.60, auc=0.95, position=0.1, ms=10.0)  # better, but on v1
    old["data_fingerprint"] = V1
    assert is_current(new) and not is_current(old)
    text = render_markdown([old, new])
    ranked, older = text.split("Scored on an older version")
    assert "| 1 | new model |" in ranked and "old model" not in ranked  # never ranked with the current ones
    assert "| - | old model *(benchmark-small v1 (older version" in older
    board = tmp_path / "board"
    (board / "entries").mkdir(parents=True)
    for i, e in enumerate((new, old)):
        (board / "entries" / f"e{i}.json").write_text(json.dumps(copy.deepcopy(e)))
    build_site(board, tmp_path / "site")
    index = (tmp_path / "site" / "index.html").read_text()
    assert 'class="older"' in index and "benchmark-small v1 (older version" in index
    assert f"benchmark-small v{current_version('benchmark-small').version}</span>" in index


def test_a_built_store_records_its_labels_version(tmp_path):
    from dogma_bench.pipeline import build_store
    from tests.conftest import DATASETS

    build_store(DATASETS / "tiny.toml", tmp_path / "t.zarr", sequences=1, workers=1, progress=False)
    store = open_store(tmp_path / "t.zarr")
    assert store.attrs["labels_version"] == LABELS_VERSION
    info = store_info(store)
    assert info.version == "unpublished data set" and info.labels_version == LABELS_VERSION
