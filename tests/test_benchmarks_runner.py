"""The benchmark runner's summary, its Markdown and README rewriting, and the GPU script's CPU smoke run."""

from __future__ import annotations

import json

import pytest

from benchmarks import summary
from benchmarks.summary import END, START, render_markdown, rewrite_readme, summary_rows

RESULTS = {
    "raycast": {"beams_per_frame": 116804, "scan_frame_ms": 3.0, "per_beam_loop_ms": 1800.0, "speedup_vs_loop": 600.0,
                "cast_only_ms": 1.0, "target": "<= 10 ms per frame, >= 100x the loop"},
    "labels": {"labels_frames_per_s": 500.0, "cell_rule_loop_frames_per_s": 100.0},  # no speedup key: computed
    "targets": {"encode_ms_per_frame": 17.0},  # no baseline: a row without one
    "models": {
        "pipeline": {"full": {"items_frames_per_s": 15.0, "read_frames_per_s": 300.0}},
        "cnn": {"train_full": {"frames_per_s": 2.0, "peak_mb": 800.0}, "infer_online": {"ms_per_frame": 50.0}},
        "convlstm": {"train_full": {"frames_per_s": 1.5, "peak_mb": 900.0}, "infer_online": {"ms_per_frame": 60.0}},
        "quick": True,
    },
    "not_a_benchmark": {"x": 1.0},
    "scoring": {"seconds": "not a number"},  # a value of another type is skipped, not an error
}


def _row(rows, benchmark, start):
    found = [r for r in rows if r["benchmark"] == benchmark and r["figure"].startswith(start)]
    assert found, f"no {benchmark} row starting {start!r} in {[r['figure'] for r in rows]}"
    return found[0]


def test_summary_rows_map_headline_figures_and_skip_the_rest():
    rows = summary_rows(RESULTS)
    assert all(set(summary.COLUMNS) <= set(r) for r in rows)
    assert {r["benchmark"] for r in rows} == {"raycast", "labels", "targets", "models"}
    scan = _row(rows, "raycast", "scan one frame")
    assert (scan["value"], scan["unit"], scan["baseline_value"], scan["ratio"], scan["ratio_kind"]) == (
        3.0, "ms", 1800.0, 600.0, "faster")
    assert "116,804 beams" in scan["figure"] and "100x" in scan["target"]
    cast = _row(rows, "raycast", "cast only")
    assert cast["baseline"] == "" and cast["baseline_value"] is None and cast["ratio"] is None
    labels = _row(rows, "labels", "label generation")
    assert labels["ratio"] == pytest.approx(5.0)  # a rate: value / baseline
    assert _row(rows, "targets", "target encoding")["ratio"] is None
    lstm = _row(rows, "models", "convlstm training (full)")
    assert lstm["baseline"] == "cnn" and lstm["ratio"] == pytest.approx(0.75) and lstm["ratio_kind"] == "of baseline"
    assert lstm["figure"].endswith("(quick)")
    cnn = _row(rows, "models", "cnn training (full)")
    assert cnn["baseline"] == "data + targets pipeline" and cnn["baseline_value"] == 15.0
    assert _row(rows, "models", "convlstm inference, online")["ratio"] == pytest.approx(1.2)
    assert _row(rows, "models", "convlstm peak memory, train full")["ratio"] == pytest.approx(900 / 800, rel=1e-3)
    # in the suite's order
    order = [r["benchmark"] for r in rows]
    assert order.index("raycast") < order.index("labels") < order.index("targets") < order.index("models")


def test_summary_rows_of_the_committed_result_shapes():
    results = {"dogma": {"small": {"grid": "192x192 @ 0.2 m", "particles": 300000, "filter_ms_per_step": 12.0,
                                   "numpy_ms_per_step": 96.0, "speedup_vs_numpy": 8.0, "bandwidth_bound_ms": 0.5,
                                   "ratio_to_bound": 24.0}},
               "store": {"bytes_per_frame": 2048, "compression_ratio": 3.0},
               "tracking": {"against": {"labels": {"tracking_and_scores_s": 2.0, "detection_scoring_s": 0.5,
                                                   "ratio_tracking_to_detection": 4.0}}},
               "loader": {"raw_zarr": {"windows_per_s": 100.0}, "loader_0_workers": {"windows_per_s": 20.0},
                          "loader_2_workers": {"windows_per_s": 30.0}}}
    rows = summary_rows(results)
    step = _row(rows, "dogma", "small: filter step (")
    assert step["ratio"] == 8.0 and step["target"] == "<= 8 ms/step" and "3e5 particles" in step["figure"]
    size = _row(rows, "store", "size on disk")
    assert (size["value"], size["baseline_value"], size["ratio_kind"]) == (2.0, 6.0, "smaller")
    assert _row(rows, "tracking", "tracker")["ratio"] == 4.0
    assert _row(rows, "loader", "DataLoader of DogmaWindows, 2")["ratio"] == pytest.approx(0.3)
    assert summary_rows({}) == []


def test_render_markdown_table_and_machine_line():
    rows = summary_rows(RESULTS)
    md = render_markdown(rows, {"cpu_model": "Test CPU", "cpus": 2, "python": "3.11.7", "max_loadavg_1min_at_start": 0.1})
    lines = md.strip().splitlines()
    assert lines[0].startswith("Machine: Test CPU; 2 CPUs; Python 3.11.7; load average at start up to 0.1")
    assert lines[2] == "| benchmark | figure | value | unit | baseline | baseline value | ratio | target |"
    table = [line for line in lines[2:] if line.startswith("|")]
    assert len(table) == 2 + len(rows)
    assert all(line.count("|") == 9 for line in table)  # 8 columns, no stray pipe
    assert "| raycast | scan one frame of the paper rig (116,804 beams) | 3.00 | ms | per-beam loop | 1,800 | 600x faster |" in md
    assert "≤ 10 ms" in md
    assert "| (no results) |" in render_markdown([], "a machine")
    pipe = [{"benchmark": "b", "figure": "a | b", "value": 1.0, "unit": "s", "baseline": "", "baseline_value": None,
             "ratio": None, "ratio_kind": "", "target": ""}]
    assert "a \\| b" in render_markdown(pipe, "m")


def test_rewrite_readme_replaces_only_the_marked_section():
    text = f"# Bench\n\nintro\n\n## Latest results\n\n{START}\nold table\n{END}\n\n## After\nkept\n"
    new = rewrite_readme(text, "new table\n")
    assert "old table" not in new and f"{START}\nnew table\n{END}" in new
    assert new.startswith("# Bench\n\nintro\n") and new.endswith("## After\nkept\n")
    assert rewrite_readme(new, "new table") == new  # idempotent
    appended = rewrite_readme("# Bench\n", "t")
    assert appended == f"# Bench\n\n## Latest results\n\n{START}\nt\n{END}\n"


def test_the_readme_has_the_markers():
    text = (summary.Path(summary.__file__).parent / "README.md").read_text()
    assert text.count(START) == 1 and text.count(END) == 1 and text.index(START) < text.index(END)


def test_runner_summary_only_runs_nothing_and_writes_summary_and_readme(tmp_path, monkeypatch, capsys):
    from benchmarks import __main__ as runner

    results = tmp_path / "results"
    results.mkdir()
    for name in ("raycast", "labels"):
        (results / f"{name}.json").write_text(json.dumps({**RESULTS[name], "machine": {"processor": "x86_64", "cpus": 2}}))
    readme = tmp_path / "README.md"
    readme.write_text(f"# B\n\n{START}\n{END}\n")
    monkeypatch.setattr(runner, "README", readme)
    monkeypatch.setattr(runner, "BENCHMARKS", [])  # --summary must not import or run anything
    assert runner.main(["--summary", "--write-readme", "--out", str(results)]) == 0
    out = capsys.readouterr().out
    assert "benchmark summary" in out and "label generation" in out
    saved = json.loads((results / "summary.json").read_text())
    assert saved["machine"] == {"processor": "x86_64", "cpus": 2}
    assert [r["benchmark"] for r in saved["rows"]] == ["raycast", "raycast", "labels"]
    text = readme.read_text()
    assert "| labels | label generation | 500 | frames/s |" in text and text.startswith("# B\n")
    assert sorted(p.name for p in results.iterdir()) == ["labels.json", "raycast.json", "summary.json"]
    assert runner.main(["--summary", "--out", str(tmp_path / "empty")]) == 1


def test_gpu_paper_cpu_smoke_tiny(tmp_path):
    torch = pytest.importorskip("torch")
    from benchmarks import gpu_paper

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # two threads on busy cores cost tens of times more
    try:
        out = tmp_path / "gpu_paper.json"
        result = gpu_paper.run(device="cpu", steps=1, frames=2, preset="tiny", out=out, quiet=True)
    finally:
        torch.set_num_threads(threads)
    saved = json.loads(out.read_text())
    assert saved["grid"] == "64x64" and saved["frames"] == 2 and saved["machine"]["device"] == "cpu"
    for name in ("cnn", "convlstm"):
        r = result[name]
        assert r["forward_online"]["ms_per_frame"] > 0 and r["forward_window"]["ms_per_frame"] > 0
        assert r["train_step"]["ms_per_step"] > 0 and r["train_step"]["loss_finite"] is True
        assert r["train_step"]["peak_mb"] is None  # no GPU memory figure on a CPU
    assert set(result["convlstm_over_cnn"]) == {"forward_online", "forward_window", "train_step"}
    rows = summary_rows({"gpu_paper": saved})
    assert _row(rows, "gpu_paper", "convlstm training step")["baseline"] == "cnn"


def test_gpu_paper_targets_have_the_loss_shapes():
    torch = pytest.importorskip("torch")
    from benchmarks.gpu_paper import plausible_inputs, plausible_targets

    gen = torch.Generator().manual_seed(0)
    x = plausible_inputs(3, 16, 12, "cpu", gen)
    t = plausible_targets(3, 16, 12, "cpu", gen)
    assert x.shape == (1, 3, 7, 16, 12) and bool(((x[:, :, 0] + x[:, :, 1]) <= 1 + 1e-6).all())
    assert {k: tuple(v.shape) for k, v in t.items()} == {
        "static": (1, 3, 16, 12), "iou": (1, 3, 120, 16, 12), "dw": (1, 3, 10, 16, 12), "dl": (1, 3, 10, 16, 12),
        "dori": (1, 3, 12, 16, 12), "a_max": (1, 3, 16, 12)}
    assert bool((t["iou"] <= t["a_max"].unsqueeze(2) + 1e-6).all())


def test_ratio_text_reads_both_ways():
    row = {"ratio": 0.8, "ratio_kind": "faster"}
    assert summary.fmt_ratio(row) == "1.25x slower"
    assert summary.fmt_ratio({"ratio": 631.0, "ratio_kind": "faster"}) == "631x faster"
    assert summary.fmt_ratio({"ratio": 3.16, "ratio_kind": "smaller"}) == "3.16x smaller"
    assert summary.fmt_ratio({"ratio": 0.77, "ratio_kind": "of baseline"}) == "0.77x baseline"
    assert summary.fmt_ratio({"ratio": None, "ratio_kind": ""}) == ""


def _versus_side(ism_digest: str, step_digest: str, step_ms: float) -> dict:
    stages = {"predict": step_ms / 2, "update": step_ms / 2}
    return {"ism_ms": 1.0, "ism_digest": ism_digest,
            "generators": {"box-muller": {"step_ms": step_ms, "step_cpu_ms": step_ms, "digest": step_digest,
                                          "stages_ms": stages, "stages_cpu_ms": stages}}}


def test_versus_summary_tells_changed_numbers_from_same_ones():
    from benchmarks import versus

    same = versus.summarise([_versus_side("a", "s", 10.0)] * 3, [_versus_side("a", "s", 5.0)] * 3)
    assert same["ism_identical"] and same["generators"]["box-muller"]["identical"]
    assert same["generators"]["box-muller"]["old"]["step_ms"] == 10.0 and same["generators"]["box-muller"]["new"]["step_ms"] == 5.0
    changed = versus.summarise([_versus_side("a", "s", 10.0)], [_versus_side("b", "t", 5.0)])
    assert not changed["ism_identical"] and not changed["generators"]["box-muller"]["identical"]
    assert "GRIDS DIFFER" in versus.render("tiny", changed) and "STEPS DIFFER" in versus.render("tiny", changed)
    with pytest.raises(SystemExit, match="cannot check out"):
        versus.main(["--rev", "no-such-revision-anywhere", "--scales", "tiny"])


def test_evaluate_versus_summary_per_set_and_stage():
    from benchmarks import evaluate_versus

    def side(total, digest):
        return {"total_s": total, "sets": 2, "digest": digest,
                "stages_s": {s: total / 4 for s in evaluate_versus.STAGES}}

    s = evaluate_versus.summarise([side(20.0, "x"), side(22.0, "x")], [side(4.0, "x"), side(6.0, "x")])
    assert s["identical_scores"] and s["old"]["per_set_s"] == pytest.approx(10.5) and s["new"]["per_set_s"] == 2.5
    assert s["speedup"] == pytest.approx(4.2) and s["new"]["stages_per_set_s"]["_segmentation"] == pytest.approx(0.625)
    assert not evaluate_versus.summarise([side(20.0, "x")], [side(4.0, "y")])["identical_scores"]
    with pytest.raises(SystemExit, match="cannot check out"):
        evaluate_versus.main(["--rev", "no-such-revision-anywhere", "--data", "x", "--predictions", "p"])


def test_frames_since_seen_counts_from_the_last_visible_frame_of_each_track():
    import numpy as np
    import pandas as pd

    from benchmarks.occluded_recall import frames_since_seen

    # track 1: hidden from its start, seen at frame 2, hidden 3-5, seen again at 6; track 2 in another
    # sequence with the same id: seen at 0, then hidden; rows out of frame order
    truth = pd.DataFrame({
        "sequence": ["a"] * 7 + ["b"] * 3,
        "track_id": [1] * 7 + [1] * 3,
        "frame": [0, 1, 2, 3, 4, 5, 6, 2, 0, 1],
        "visibility": [0.0, 0.1, 0.9, 0.2, 0.0, 0.29, 0.3, 0.0, 1.0, 0.0],
    })
    since = frames_since_seen(truth)
    np.testing.assert_array_equal(since, [np.nan, np.nan, 0, 1, 2, 3, 0, 2, 0, 1])
