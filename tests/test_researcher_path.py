"""The researcher's path (issue 20): ``python -m dogma_bench``, recipes by name, the example
plugin and its contract, ``leaderboard add --dry-run``, one output rule for every writing command,
and mismatch messages that name the fix. Everything runs for real on the tiny data set."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

import pytest
import torch
from torch import nn

from dogma_bench.cli import main
from dogma_bench.evaluate import read_predictions, write_predictions
from dogma_bench.leaderboard import BENCHMARK_SMALL_FINGERPRINT, LeaderboardError
from dogma_bench.leaderboard.board import submit
from dogma_bench.models import HEADS, GridModel, ModelOutput, register_model
from dogma_bench.naive import naive_predict
from dogma_bench.pipeline import build_store
from dogma_bench.sim.recipe import RecipeError, load_recipe, shipped_recipes
from dogma_bench.store import open_store
from dogma_bench.train import TrainConfig
from tests.conftest import DATASETS, ROOT

EXAMPLE = ROOT / "examples" / "plugin-model"


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A labelled tiny store (4 sequences, split 2 / 1 / 1) and a 2-step cnn checkpoint on it."""
    work = tmp_path_factory.mktemp("path")
    store = work / "tiny.zarr"
    build_store("tiny", store, workers=1, progress=False)  # by name
    assert main(["train", "--model", "cnn", "--data", str(store), "--out", str(work / "cnn"), "--window", "2",
                 "--max-steps", "2", "--threads", "1"]) == 0
    return work, str(store), work / "cnn" / "model.pt"


# --- 1. python -m dogma_bench -------------------------------------------------------------------


def test_python_m_dogma_bench_runs_the_command_line(tmp_path):
    for module in ("dogma_bench", "dogma_bench.cli"):
        done = subprocess.run([sys.executable, "-m", module, "recipes"], capture_output=True, text=True, cwd=tmp_path,
                              check=False, timeout=120)
        assert done.returncode == 0 and "benchmark-small" in done.stdout, done.stderr
    done = subprocess.run([sys.executable, "-m", "dogma_bench", "build", "nope", "--out", "x.zarr"], capture_output=True,
                          text=True, cwd=tmp_path, check=False, timeout=120)
    assert done.returncode == 2 and done.stderr.startswith("error: ") and "Traceback" not in done.stderr
    assert not (tmp_path / "x.zarr").exists()


# --- 2. recipes by name -------------------------------------------------------------------------


def test_recipes_are_found_by_name_from_any_folder(tmp_path, monkeypatch, capsys):
    assert set(shipped_recipes()) == {p.stem for p in DATASETS.glob("*.toml")}
    monkeypatch.chdir(tmp_path)
    assert load_recipe("tiny") == load_recipe(DATASETS / "tiny.toml")
    assert load_recipe("benchmark-small.toml").name == "benchmark-small"
    assert load_recipe("datasets/small.toml") == load_recipe(DATASETS / "small.toml")  # the README's old spelling
    own = tmp_path / "mine.toml"
    own.write_text('grid = "tiny"\nframes = 5\n')
    assert load_recipe(own).frames == 5  # a path still works
    with pytest.raises(RecipeError, match="neither a file nor a shipped recipe; shipped recipes: .*benchmark-small"):
        load_recipe("benchmark-smal")
    code, out, _ = run(capsys, "recipes")
    assert code == 0 and all(name in out for name in shipped_recipes())
    code, out, err = run(capsys, "scene", "tiny", "--frame", "1", "--out", tmp_path / "s.png")
    assert code == 0 and (tmp_path / "s.png").is_file(), err


def test_recipes_are_package_data():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert config["tool"]["setuptools"]["package-data"]["dogma_bench.recipes"] == ["*.toml"]
    link = ROOT / "dogma_bench" / "recipes"
    assert link.is_symlink() and link.resolve() == DATASETS.resolve()


# --- 3. the example plugin ----------------------------------------------------------------------


def test_the_docs_example_is_the_example_file():
    docs = (ROOT / "docs" / "models.md").read_text()
    model = (EXAMPLE / "tinynet" / "model.py").read_text()
    assert f"```python\n{model}```" in docs
    project = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]
    assert project["entry-points"]["dogma_bench.models"] == {"tinynet": "tinynet.model:TinyNet"}
    assert 'tinynet = "tinynet.model:TinyNet"' in docs


def test_the_example_readme_has_five_commands_that_ci_runs():
    text = (EXAMPLE / "README.md").read_text()
    block = text.split("<!-- the five commands -->", 1)[1].split("```bash\n", 1)[1].split("```", 1)[0]
    commands = [c for c in block.splitlines() if c.strip()]
    assert [c.split()[1] for c in commands] == ["build", "train", "predict", "evaluate", "leaderboard"]
    assert commands[-1].endswith("--dry-run")
    assert "examples/plugin-model/run_ci.sh" in (ROOT / ".ci" / "run").read_text()
    assert "torch==2.13.0" in (EXAMPLE / "run_ci.sh").read_text()


def test_the_example_plugin_end_to_end(tiny, tmp_path, capsys, monkeypatch):
    """The README's five commands in-process, with the class named as module:Class (the package
    is not installed in this venv; run_ci.sh installs it and uses the entry point): a path read
    from the checkpoint runs only when typed again, so predict names it."""
    _, store, _ = tiny
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.chdir(tmp_path)
    spec = "tinynet.model:TinyNet"
    code, out, err = run(capsys, "train", "--model", spec, "--data", store, "--out", "runs/tinynet", "--max-steps", "3",
                         "--threads", "1")
    assert code == 0, err
    assert "stopped by --max-steps 3" in out
    code, _, err = run(capsys, "predict", "--checkpoint", "runs/tinynet/model.pt", "--data", store, "--split", "test",
                       "--out", "tinynet.zarr", "--team", "my team", "--code", "https://example.org/tinynet", "--model", spec)
    assert code == 0, err
    code, _, err = run(capsys, "evaluate", "tinynet.zarr", "--data", store, "--split", "test", "--out", "report")
    assert code == 0 and Path("report/metrics.json").is_file(), err
    code, out, err = run(capsys, "leaderboard", "add", "tinynet.zarr", "--data", store, "--dry-run")
    assert code == 0, err
    assert "passes every check of a submission" in out and "not the benchmark's" in out
    assert open_store(store).fingerprint[:12] in out
    assert not Path("leaderboard").exists()  # nothing written


def test_dry_run_makes_every_check_but_the_fingerprint(tiny, tmp_path):
    work, store, _ = tiny
    s = open_store(store)
    boxes, dynamic = naive_predict(s, "test")
    meta = {"model": "m", "team": "t", "code": "https://example.org/m", "checkpoint_sha256": "c" * 64,
            "data_fingerprint": s.fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 1.0}
    pred = write_predictions(tmp_path / "p.zarr", meta, boxes, dynamic)
    board = tmp_path / "board"
    entry = submit(pred, store, board=board, dry_run=True)
    assert entry["data_fingerprint"] == s.fingerprint != BENCHMARK_SMALL_FINGERPRINT and not board.exists()
    with pytest.raises(LeaderboardError, match="--dry-run"):  # a real submission still refuses it, naming the way out
        submit(pred, store, board=board)
    # the other checks still run: a real entry by the same model and team is a duplicate
    submit(pred, store, board=board, required_fingerprint=s.fingerprint)
    with pytest.raises(LeaderboardError, match="already has 'm' by 't'"):
        submit(pred, store, board=board, dry_run=True)
    # the site command follows the output rule too
    site = ["leaderboard", "site", "--board", str(board), "--out", str(tmp_path / "site")]
    assert main(site) == 0 and main(site) == 2 and main([*site, "--overwrite"]) == 0
    val = write_predictions(tmp_path / "v.zarr", {**meta, "split": "val", "model": "v"}, *naive_predict(s, "val"))
    with pytest.raises(LeaderboardError, match="test split"):
        submit(val, store, board=tmp_path / "b2", dry_run=True)


# --- 4. the plugin contract ---------------------------------------------------------------------


class _Base(GridModel):
    """A small working plugin; the subclasses below each break one rule."""

    def __init__(self, preset="small", in_channels=7, dropout=0.1, width=4):
        super().__init__(preset=preset, in_channels=in_channels, dropout=dropout, width=width)
        self.conv = nn.Conv2d(in_channels, width, 3, padding=1)
        self.heads = nn.ModuleDict({k: nn.Conv2d(width, n, 1) for k, n in HEADS.items()})

    def outputs(self, x):
        B, T, C, r, c = x.shape
        h = torch.relu(self.conv(x.reshape(B * T, C, r, c)))
        out = {k: head(h).reshape(B, T, -1, r, c) for k, head in self.heads.items()}
        out["static"], out["iou"] = torch.sigmoid(out["static"]), torch.sigmoid(out["iou"])
        return out

    def forward(self, x, state=None):
        return ModelOutput(**self.outputs(x)), state


class OldDocsExample(_Base):
    """The example docs/models.md used to give: no ``dropout``."""

    def __init__(self, preset="small", in_channels=7, width=4):
        super().__init__(preset=preset, in_channels=in_channels, width=width)


class ForgetsItsWidth(_Base):
    def __init__(self, preset="small", in_channels=7, dropout=0.1):
        width = {"tiny": 4, "small": 8, "paper": 16}[preset]
        GridModel.__init__(self, preset="small", in_channels=in_channels, dropout=dropout)  # not the preset it used
        self.conv = nn.Conv2d(in_channels, width, 3, padding=1)
        self.heads = nn.ModuleDict({k: nn.Conv2d(width, n, 1) for k, n in HEADS.items()})


class ReturnsOnlyTheOutput(_Base):
    def forward(self, x, state=None):
        return ModelOutput(**self.outputs(x))


class LogitHeads(_Base):
    def forward(self, x, state=None):
        out = self.outputs(x)
        out["iou"] = torch.logit(out["iou"].clamp(1e-4, 1 - 1e-4)) - 20
        return ModelOutput(**out), state


class TooFewAnchors(_Base):
    def forward(self, x, state=None):
        out = self.outputs(x)
        out["iou"] = out["iou"][:, :, :100]
        return ModelOutput(**out), state


class NumpyState(_Base):
    def forward(self, x, state=None):
        return ModelOutput(**self.outputs(x)), x.numpy()


@pytest.mark.parametrize("cls,rule,words", [
    (OldDocsExample, "constructor", "does not take 'dropout'"),
    (ForgetsItsWidth, "config", "pass every architecture argument to GridModel.__init__"),
    (ReturnsOnlyTheOutput, "forward", "returned ModelOutput"),
    (LogitHeads, "heads", "outside [0, 1]: end it with a sigmoid"),
    (TooFewAnchors, "heads", "head 'iou' has shape"),
    (NumpyState, "state", "state of type ndarray"),
])
def test_a_plugin_that_breaks_a_rule_gets_one_message_naming_it(tiny, tmp_path, capsys, cls, rule, words):
    _, store, _ = tiny
    out = tmp_path / "run"
    code, stdout, err = run(capsys, "train", "--model", f"{__name__}:{cls.__name__}", "--data", store, "--out", out,
                            "--window", "2", "--max-steps", "2", "--threads", "1")
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err
    assert f"breaks the plugin contract, rule {rule!r}" in err and words in err and "docs/models.md" in err
    assert not out.exists()  # nothing left behind: no run folder, no train_config.json
    assert "train " not in stdout and "━" not in stdout  # no progress bar before the failure


def test_models_lists_whole_descriptions(capsys):
    @register_model("test-long-description")
    class LongDescription(_Base):
        """A model whose first sentence runs over
        two lines of its docstring, and must be shown whole.

        A second paragraph that is not shown."""

    code, out, _ = run(capsys, "models")
    assert code == 0
    text = " ".join(out.split())
    assert "A model whose first sentence runs over two lines of its docstring, and must be shown whole." in text
    assert "second paragraph" not in text


# --- 5. one output rule, --max-steps vs --epochs, mismatch messages -----------------------------


def test_epochs_and_max_steps_are_resolved_explicitly(tiny, tmp_path, capsys):
    per_epoch = 10
    assert TrainConfig().step_limit(per_epoch) == (10, "1 epoch of 10 steps")
    assert TrainConfig(max_steps=25).step_limit(per_epoch) == (25, "--max-steps 25")
    assert TrainConfig(epochs=1, max_steps=25).step_limit(per_epoch) == (10, "1 epoch of 10 steps, before --max-steps 25")
    assert TrainConfig(epochs=3, max_steps=25).step_limit(per_epoch)[0] == 25
    _, store, _ = tiny
    # the tiny train split: 2 sequences x 3 windows of 4 frames every 13 -> 6 steps an epoch
    code, out, err = run(capsys, "train", "--model", "cnn", "--data", store, "--out", tmp_path / "r", "--window", "4",
                         "--stride", "13", "--epochs", "1", "--max-steps", "20", "--threads", "1")
    assert code == 0, err
    steps = len([line for line in (tmp_path / "r" / "history.jsonl").read_text().splitlines() if '"validation"' not in line])
    assert steps < 20 and f"stopped by 1 epoch of {steps} steps, before --max-steps 20" in out


def test_train_output_rule(tiny, tmp_path, capsys):
    _, store, _ = tiny
    args = ["train", "--model", "cnn", "--data", store, "--window", "2", "--max-steps", "1", "--threads", "1"]
    foreign = tmp_path / "notes"
    foreign.mkdir()
    (foreign / "mine.txt").write_text("keep me")
    code, _, err = run(capsys, *args, "--out", foreign)
    assert code == 2 and "--overwrite" in err and (foreign / "mine.txt").read_text() == "keep me"
    assert run(capsys, *args, "--out", foreign, "--overwrite")[0] == 0
    assert (foreign / "model.pt").is_file() and not (foreign / "mine.txt").exists()
    code, _, err = run(capsys, *args, "--out", foreign)
    assert code == 2 and "--resume" in err and "--overwrite" in err
    # a failure after the checks (here the data: no such store) leaves nothing behind
    code, _, err = run(capsys, "train", "--model", "cnn", "--data", tmp_path / "none.zarr", "--out", tmp_path / "r2")
    assert code == 2 and "dogma-bench build tiny" in err and not (tmp_path / "r2").exists()


def test_predict_output_rule(tiny, tmp_path, capsys):
    _, store, ckpt = tiny
    out = tmp_path / "p.zarr"
    args = ["predict", "--checkpoint", ckpt, "--data", store, "--out", out]
    assert run(capsys, *args)[0] == 0
    before = read_predictions(out).meta
    code, _, err = run(capsys, *args, "--split", "val")
    assert code == 2 and "already exists" in err and "--overwrite" in err and read_predictions(out).meta == before
    assert run(capsys, *args, "--split", "val", "--overwrite")[0] == 0 and read_predictions(out).meta["split"] == "val"
    code, _, err = run(capsys, *args[:-1], tmp_path / "q.zarr", "--split", "nope")
    assert code == 2 and "predict with --split one of" in err and not (tmp_path / "q.zarr").exists()
    assert not list(tmp_path.glob(".*tmp"))


def test_evaluate_output_rule_and_split_hint(tiny, tmp_path, capsys):
    _, store, ckpt = tiny
    pred = tmp_path / "p.zarr"
    assert run(capsys, "predict", "--checkpoint", ckpt, "--data", store, "--out", pred)[0] == 0
    report = tmp_path / "report"
    args = ["evaluate", pred, "--data", store, "--out", report]
    assert run(capsys, *args)[0] == 0
    (report / "notes.txt").write_text("mine")
    stamp = (report / "metrics.json").stat().st_mtime_ns
    code, _, err = run(capsys, *args)
    assert code == 2 and "--overwrite" in err and (report / "metrics.json").stat().st_mtime_ns == stamp
    assert run(capsys, *args, "--overwrite")[0] == 0
    assert (report / "notes.txt").read_text() == "mine" and (report / "metrics.json").stat().st_mtime_ns != stamp
    # a failure (predictions for another split) leaves nothing behind and names both fixes
    code, _, err = run(capsys, "evaluate", pred, "--data", store, "--split", "val", "--out", tmp_path / "r2")
    assert code == 2 and "score with --split test, or predict with --split val" in err
    assert not (tmp_path / "r2").exists() and not list(tmp_path.glob(".*tmp"))


def test_build_output_rule(tmp_path, capsys, monkeypatch):
    import dogma_bench.pipeline.build as build_module

    foreign = tmp_path / "x.zarr"
    foreign.mkdir()
    (foreign / "mine.txt").write_text("keep me")
    args = ["build", "tiny", "--sequences", "1", "--workers", "1"]
    code, _, err = run(capsys, *args, "--out", foreign)
    assert code == 2 and "--overwrite" in err and (foreign / "mine.txt").read_text() == "keep me"
    assert run(capsys, *args, "--out", foreign, "--overwrite")[0] == 0
    assert open_store(foreign).fingerprint and not (foreign / "mine.txt").exists()
    assert run(capsys, *args, "--out", foreign)[0] == 0  # the same definition: resumed (nothing to do), not refused
    code, _, err = run(capsys, *args, "--out", foreign, "--seed", "3")
    assert code == 2 and "--overwrite" in err
    # a build that fails before any sequence is finished leaves no store behind (fault injected in the task)

    def fails(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(build_module, "build_sequence", fails)
    with pytest.raises(OSError, match="disk full"):
        build_store("tiny", tmp_path / "new.zarr", sequences=1, workers=1, progress=False)
    assert not (tmp_path / "new.zarr").exists()


def test_view_output_rule(tiny, tmp_path, capsys):
    _, store, _ = tiny
    seq = open_store(store).sequences[0]
    rrd = tmp_path / "a.rrd"
    args = ["view", store, "--sequence", seq, "--frames", "0:2", "--no-scans", "--no-channels", "--out", rrd]
    assert run(capsys, *args)[0] == 0
    size = rrd.stat().st_size
    code, _, err = run(capsys, *args)
    assert code == 2 and "already exists" in err and "--overwrite" in err and rrd.stat().st_size == size
    assert run(capsys, *args, "--overwrite")[0] == 0
    code, _, err = run(capsys, *args[:3], "seq-09999", *args[4:-1], tmp_path / "b.rrd")
    assert code == 2 and not (tmp_path / "b.rrd").exists() and not list(tmp_path.glob(".*tmp"))


def test_mismatch_messages_name_the_fix(tiny, tmp_path, capsys):
    _, store, ckpt = tiny
    s = open_store(store)
    boxes, dynamic = naive_predict(s, "test")
    meta = {"model": "m", "team": "t", "code": "https://example.org/m", "checkpoint_sha256": "c" * 64,
            "data_fingerprint": "0" * 64, "split": "test", "hardware": "cpu", "ms_per_frame": 1.0}
    other = write_predictions(tmp_path / "other.zarr", meta, boxes, dynamic)
    code, _, err = run(capsys, "evaluate", other, "--data", store, "--out", tmp_path / "r")
    assert code == 2 and f"predict again with --data {store}" in err
    # a model trained on other cells: a checkpoint whose grid says 0.2 m, on the 0.3 m tiny set
    data = torch.load(ckpt, weights_only=True)
    data["grid"] = {**data["grid"], "resolution": 0.2}
    torch.save(data, tmp_path / "other-grid.pt")
    code, _, err = run(capsys, "predict", "--checkpoint", tmp_path / "other-grid.pt", "--data", store,
                       "--out", tmp_path / "p.zarr")
    assert code == 2 and "predict on a data set built with the grid it was trained on" in err
    assert f"dogma-bench train --data {store}" in err
    code, _, err = run(capsys, "leaderboard", "add", other, "--data", store)
    assert code == 2 and "dogma-bench build benchmark-small --out benchmark-small.zarr" in err and "--dry-run" in err
