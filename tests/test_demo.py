"""``dogma-bench demo`` / ``run_demo``: end to end on the tiny recipe, reuse on a rerun, bad input."""

from __future__ import annotations

import io
import json
import tomllib
from pathlib import Path

import pytest
from rich.console import Console

from dogma_bench.cli import main
from dogma_bench.demo import DEMO_RECIPE, DEMO_SEED, DemoError, demo_recipe, run_demo
from dogma_bench.sim import Recipe, load_recipe

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "datasets" / "tiny.toml"


def _console() -> tuple[Console, io.StringIO]:
    buf = io.StringIO()
    return Console(file=buf, width=200, force_terminal=False), buf


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory) -> dict[str, Path]:
    """A cnn and a convlstm trained for two steps on a tiny store of seed 0 (all train)."""
    from dogma_bench.pipeline import build_store
    from dogma_bench.train import TrainConfig, train

    root = tmp_path_factory.mktemp("demo-models")
    data = root / "train.zarr"
    build_store(TINY, data, sequences=2, seed=0, workers=1, progress=False)
    paths = {}
    for name in ("cnn", "convlstm"):
        summary = train(TrainConfig(model=name, window=2, max_steps=2, val_windows=0), str(data), root / name)
        paths[name] = Path(summary["model"])
    return paths


def test_embedded_recipe_is_benchmark_small():
    embedded = Recipe.from_dict(tomllib.loads(DEMO_RECIPE), name="benchmark-small")
    assert embedded == load_recipe(ROOT / "datasets" / "benchmark-small.toml")
    demo = demo_recipe()
    assert (demo.grid, demo.frames, demo.rig.preset) == ("small", 100, "paper")
    assert (demo.splits.val, demo.splits.test) == (0.0, 1.0)


def test_demo_end_to_end_and_reuse(tmp_path, checkpoints):
    out = tmp_path / "demo"
    console, buf = _console()
    first = run_demo(out, sequences=2, checkpoints=checkpoints, workers=1, console=console, recipe=TINY)
    text = buf.getvalue()

    # every sequence is in the scored split, built with seed 1
    from dogma_bench.store import open_store

    store = open_store(first["store"])
    assert store.split("test") == store.sequences and len(store.sequences) == 2
    assert store.attrs["seed"] == DEMO_SEED
    # three rows side by side, the report and the recording
    assert len(first["results"]) == 3 and "naive-velocity" in first["results"]
    for f in ("metrics.json", "table.md", "table.csv", "table.tex", "pr.png", "roc.png", "hota.png"):
        assert (first["report"] / f).is_file(), f
    table_md = (first["report"] / "table.md").read_text()
    assert "naive-velocity" in table_md and "cnn" in table_md and "convlstm" in table_md
    rrd = first["recording"]
    assert rrd.is_file() and rrd.suffix == ".rrd" and rrd.stat().st_size > 0
    assert all(p.is_dir() for p in first["predictions"].values())
    assert json.loads((out / "demo.json").read_text())["format"] == "dogma-bench-demo"
    assert "scored against the" in text and "demo finished in" in text and str(out) in text
    assert first["reused"] == []

    # the rerun reuses everything: no rebuild, no new predictions, no rescoring, same recording
    mtimes = {p: p.stat().st_mtime_ns for p in [first["store"] / "zarr.json", first["recording"],
                                                first["report"] / "metrics.json",
                                                *(q / "zarr.json" for q in first["predictions"].values())]}
    console, buf = _console()
    second = run_demo(out, sequences=2, checkpoints=checkpoints, workers=1, console=console, recipe=TINY)
    assert second["reused"] == ["data", "predictions", "report", "recording"]
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes
    assert "reusing" in buf.getvalue() and "scored against the" in buf.getvalue()
    assert second["results"] == json.loads((first["report"] / "metrics.json").read_text())["models"]

    # a changed checkpoint redoes its predictions, the report and (convlstm) the recording, nothing else
    swapped = {"cnn": checkpoints["cnn"], "convlstm": checkpoints["cnn"]}
    third = run_demo(out, sequences=2, checkpoints=swapped, workers=1, console=_console()[0], recipe=TINY)
    assert third["reused"] == ["data"]


def test_demo_bad_input(tmp_path, checkpoints, capsys):
    with pytest.raises(DemoError, match="at least 1"):
        run_demo(tmp_path / "a", sequences=0, checkpoints=checkpoints, recipe=TINY)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(DemoError, match="not a dogma-bench demo folder"):
        run_demo(foreign, checkpoints=checkpoints, recipe=TINY)
    assert sorted(p.name for p in foreign.iterdir()) == ["notes.txt"]
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(DemoError, match="not a folder"):
        run_demo(afile, checkpoints=checkpoints, recipe=TINY)
    with pytest.raises(DemoError, match="cannot write"):
        run_demo(afile / "sub", checkpoints=checkpoints, recipe=TINY)
    with pytest.raises(DemoError, match="does not exist"):
        run_demo(tmp_path / "b", checkpoints={"cnn": tmp_path / "missing.pt", "convlstm": checkpoints["convlstm"]},
                 recipe=TINY)
    with pytest.raises(DemoError, match="no baseline slot"):
        run_demo(tmp_path / "b", checkpoints={"rnn": checkpoints["cnn"]}, recipe=TINY)
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()

    # the command line: one error line, exit 2, no traceback
    capsys.readouterr()
    for args in (["demo", "--sequences", "0", "--out", str(tmp_path / "c")], ["demo", "--out", str(foreign)]):
        assert main(args) == 2
        err = capsys.readouterr().err
        assert err.startswith("error: ") and len(err.strip().splitlines()) == 1 and "Traceback" not in err
