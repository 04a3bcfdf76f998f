"""The scoring protocol, the column registry and the typed results: one definition each, versioned, validated."""

from __future__ import annotations

import copy
import dataclasses
import json
import re
from pathlib import Path

import pytest

from dogma_bench.cli import main
from dogma_bench.evaluate.columns import COLUMNS, CONSOLE, MARKDOWN, REPORT, SITE, column, columns_for
from dogma_bench.evaluate.results import MetricsFile, ResultsError, read_metrics
from dogma_bench.leaderboard.entries import BENCHMARK_SMALL_FINGERPRINT, render_markdown
from dogma_bench.leaderboard.site import build_site
from dogma_bench.protocol import PROTOCOL, PROTOCOL_VERSION, PUBLISHED_DIGESTS, ScoringProtocol, is_current_protocol
from tests.test_leaderboard_site import ENTRIES, _entry, _write_board

ROOT = Path(__file__).resolve().parents[1]


def test_the_protocol_is_the_published_one():
    # changing any number without raising the version fails here
    assert PUBLISHED_DIGESTS[PROTOCOL.version] == PROTOCOL.digest()
    changed = dataclasses.replace(PROTOCOL, bootstrap_resamples=2000)
    assert changed.digest() != PROTOCOL.digest()
    assert PROTOCOL.to_dict()["range_rings"][-1] == [40.0, "inf"] and json.dumps(PROTOCOL.to_dict())


def test_the_protocol_refuses_inconsistent_rules():
    with pytest.raises(ValueError, match="headline_iou"):
        ScoringProtocol(headline_iou=0.7)
    with pytest.raises(ValueError, match="tp_distance"):
        ScoringProtocol(tp_distance=3.0)
    with pytest.raises(ValueError, match="grid_edge"):
        ScoringProtocol(grid_edge="whole box")
    with pytest.raises(dataclasses.FrozenInstanceError):
        PROTOCOL.version = 2
    assert is_current_protocol(PROTOCOL_VERSION) and not is_current_protocol(True) and not is_current_protocol("1")


def test_each_constant_is_defined_once():
    """The protocol's numbers are assigned in dogma_bench/protocol.py and only read elsewhere."""
    patterns = [r"=\s*\(0\.3, 0\.5\)", r"=\s*\(0\.5, 1\.0, 2\.0, 4\.0\)", r"RESAMPLES\s*=\s*1000", r"SEED\s*=\s*0\b",
                r"TRACK_MIN_SCORE\s*=\s*0\.5", r"AUC_BINS\s*=\s*10_?000", r"TP_DISTANCE\s*=\s*2\.0"]
    # label quality (labels/quality.py: QUALITY_IOUS) measures the labels, not a submission: not the protocol's
    elsewhere = {ROOT / "dogma_bench" / "protocol.py", ROOT / "dogma_bench" / "labels" / "quality.py"}
    found = {p: [] for p in patterns}
    for path in sorted(set((ROOT / "dogma_bench").rglob("*.py")) - elsewhere):
        text = path.read_text()
        for p in patterns:
            if re.search(p, text):
                found[p].append(path.name)
    assert all(not files for files in found.values()), found


def test_one_registry_of_columns():
    keys = [c.key for c in COLUMNS]
    assert len(keys) == len(set(keys))
    assert all(c.better in ("high", "low", None) and c.where <= {REPORT, CONSOLE, MARKDOWN, SITE} for c in COLUMNS)
    assert [c.key for c in columns_for(CONSOLE)] == ["model", "ap", "ap_iou_0.3", "auc", "occluded_recall", "hota",
                                                     "occlusion_survival", "memory_gain_ap", "memory_gain_occluded_recall"]
    assert column("width").title == "Width [m]" and column("orientation_deg").digits == 1
    # text columns: no number format, no best value
    assert all(c.better is None for c in COLUMNS if c.is_text)
    # what each table shows comes from the registry: the README's head and the site's data-keys
    md = render_markdown(copy.deepcopy(ENTRIES))
    assert "| # | " + " | ".join(c.title for c in columns_for(MARKDOWN)) + " |" in md


def test_free_text_is_a_literal_markdown_cell():
    e = _entry("a|b *bold* [x](javascript:1)", "<b>team</b>", ap=0.5, auc=0.9, position=0.2, ms=1.0)
    e["data_fingerprint"] = BENCHMARK_SMALL_FINGERPRINT
    row = [line for line in render_markdown([e]).splitlines() if line.startswith("| 1 |")][0]
    assert row.count(" | ") == len(columns_for(MARKDOWN))  # no extra column from the pipe
    assert "a\\|b \\*bold\\* \\[x\\]\\(javascript:1\\)" in row and "&lt;b&gt;team&lt;/b&gt;" in row


def test_older_protocol_entries_are_listed_apart_and_marked(tmp_path):
    now = _entry("now", "lab a", ap=0.3, auc=0.9, position=0.2, ms=1.0)
    old = _entry("old", "lab b", ap=0.9, auc=0.99, position=0.1, ms=1.0)  # better, but another protocol
    unknown = _entry("unknown", "lab c", ap=0.8, auc=0.99, position=0.1, ms=1.0)
    for e in (now, old, unknown):
        e["data_fingerprint"] = BENCHMARK_SMALL_FINGERPRINT
    old["protocol_version"] = PROTOCOL_VERSION - 1
    del unknown["protocol_version"]
    ranked, apart = render_markdown([old, now, unknown]).split("Scored on an older version")
    assert "| 1 | now |" in ranked and "old" not in ranked and "unknown" not in ranked
    assert f"| - | old *(protocol {PROTOCOL_VERSION - 1})*" in apart and "| - | unknown *(protocol unknown)*" in apart
    site = build_site(_write_board(tmp_path / "board", [old, now, unknown]), tmp_path / "site")
    index = (site / "index.html").read_text()
    assert index.count('class="older" title="scored under another protocol') == 2
    assert f"older: {PROTOCOL_VERSION - 1}" in index and "older: unknown" in index
    card = next(p for p in (site / "entries").glob("*.html") if "old" in p.name and "lab-b" in p.name).read_text()
    assert "not comparable until rescored" in card


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    """A real report: the tiny store, the naive predictions, ``evaluate``."""
    work = tmp_path_factory.mktemp("protocol")
    assert main(["build", "tiny", "--out", str(work / "t.zarr"), "--sequences", "8"]) == 0  # 2 in the test split
    assert main(["predict-naive", "--data", str(work / "t.zarr"), "--out", str(work / "p.zarr"),
                 "--split", "test"]) == 0
    assert main(["evaluate", str(work / "p.zarr"), "--data", str(work / "t.zarr"), "--split", "test",
                 "--out", str(work / "report")]) == 0
    return work / "report" / "metrics.json"


def test_metrics_json_carries_the_protocol_and_reads_back(report):
    saved = json.loads(report.read_text())
    assert saved["protocol_version"] == PROTOCOL_VERSION and saved["protocol"] == PROTOCOL.to_dict()
    assert all(m["protocol_version"] == PROTOCOL_VERSION for m in saved["models"].values())
    back = read_metrics(report)
    assert isinstance(back, MetricsFile) and back.to_dict() == saved  # nothing lost or added on the way
    assert f"protocol {PROTOCOL_VERSION}" in (report.parent / "table.md").read_text()


@pytest.mark.parametrize("damage, message", [
    (lambda d: d.pop("protocol_version"), "protocol_version is None"),
    (lambda d: d.update(protocol_version="1"), "not a protocol version"),
    (lambda d: d["protocol"].update(version=7), "differs from protocol.version"),
    (lambda d: next(iter(d["models"].values()))["detection"].update(ap="high"), "detection.ap is 'high'"),
    (lambda d: next(iter(d["models"].values()))["detection"].update(ap=1.5), "not a number in [0, 1]"),
    (lambda d: next(iter(d["models"].values()))["detection"]["rmse"].update(width_interval=[0.1]), "not an interval"),
    (lambda d: next(iter(d["models"].values())).update(against="vibes"), "not one of truth, labels"),
    (lambda d: next(iter(d["models"].values())).pop("segmentation"), "segmentation is missing"),
    (lambda d: d.update(models=[]), "models is missing or not an object"),
])
def test_a_damaged_metrics_json_is_named_in_one_line(report, tmp_path, damage, message):
    data = json.loads(report.read_text())
    damage(data)
    bad = tmp_path / "metrics.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ResultsError) as err:
        read_metrics(bad)
    text = str(err.value)
    assert message in text and str(bad) in text and "\n" not in text


def test_unreadable_metrics_json(tmp_path):
    with pytest.raises(ResultsError, match="cannot read"):
        read_metrics(tmp_path / "missing.json")
    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(ResultsError, match="is not JSON"):
        read_metrics(tmp_path / "m.json")


def test_an_empty_split_is_refused_in_one_line(tmp_path, capsys):
    assert main(["build", "tiny", "--out", str(tmp_path / "t.zarr"), "--sequences", "2"]) == 0  # none in test
    assert main(["predict-naive", "--data", str(tmp_path / "t.zarr"), "--out", str(tmp_path / "p.zarr"), "--split", "test"]) == 0
    capsys.readouterr()
    code = main(["evaluate", str(tmp_path / "p.zarr"), "--data", str(tmp_path / "t.zarr"), "--split", "test",
                 "--out", str(tmp_path / "report")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: the test split of") and "no sequences" in err and "train" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "report").exists()
