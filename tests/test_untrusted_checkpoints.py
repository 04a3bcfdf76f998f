"""Hostile checkpoints: a model path stored in a file never runs code, malformed fields and
resource bombs are refused before anything is built, mismatched averages are refused; each with
one ``error:`` line naming the file, exit code 2, no traceback, nothing written."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from dogma_bench.anchors import default_anchors
from dogma_bench.cli import main
from dogma_bench.conventions import CHANNELS
from dogma_bench.limits import ResourceLimitError
from dogma_bench.models import ModelError, create_model, load_checkpoint, save_checkpoint
from dogma_bench.pipeline import build_store
from dogma_bench.sim import load_recipe
from tests.conftest import DATASETS, ROOT, refused_in_one_line

TINY_GRID = {"rows": 64, "cols": 64, "resolution": 0.3}

#: a module a hostile checkpoint names; importing it leaves a file behind (the side effect)
PLANTED = """
import os
from pathlib import Path
Path(os.environ["DOGMA_BENCH_TEST_SIDE_EFFECT"]).write_text("imported")

import torch
from dogma_bench.models import GridModel, ModelOutput

class Model(GridModel):
    def __init__(self, preset="tiny", in_channels=7):
        super().__init__(preset=preset, in_channels=in_channels)
        self.bias = torch.nn.Parameter(torch.zeros(1))

    def forward(self, x, state=None):
        B, T, _, r, c = x.shape
        z = lambda k: torch.sigmoid(self.bias + torch.zeros(B, T, k, r, c))
        return ModelOutput(static=z(1), iou=z(120), dw=z(10), dl=z(10), dori=z(12)), state
"""


@pytest.fixture(scope="module")
def store_path(tmp_path_factory) -> Path:
    """A real tiny store: one sequence of 5 frames, in the test split, plus one in val."""
    path = tmp_path_factory.mktemp("untrusted-ckpt") / "tiny.zarr"
    recipe = load_recipe(DATASETS / "tiny.toml")
    recipe = dataclasses.replace(recipe, frames=5, splits=dataclasses.replace(recipe.splits, val=0.5, test=0.5))
    build_store(recipe, path, sequences=2, workers=1, progress=False)
    return path


def _good_checkpoint(path: Path, name: str = "cnn") -> Path:
    model = create_model(name, "tiny")
    save_checkpoint(path, model, channels=list(CHANNELS), anchors=default_anchors(), grid=dict(TINY_GRID),
                    data_fingerprint=None, train={"steps": 1})
    return path


def _rewrite(path: Path, **changes) -> Path:
    data = torch.load(path, weights_only=True)
    data.update(changes)
    torch.save(data, path)
    return path


@pytest.fixture()
def planted(tmp_path, monkeypatch):
    """``evil_dogma_plant.py`` in the working folder and on ``sys.path``; the file it writes on import."""
    name = "evil_dogma_plant"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(PLANTED))
    side_effect = tmp_path / "imported.txt"
    monkeypatch.setenv("DOGMA_BENCH_TEST_SIDE_EFFECT", str(side_effect))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.chdir(tmp_path)
    sys.modules.pop(name, None)
    yield name, side_effect
    sys.modules.pop(name, None)


@pytest.mark.parametrize("command", ["predict", "tune-decode"])
def test_checkpoint_naming_a_planted_module_never_imports_it(store_path, planted, tmp_path, capsys, command):
    module, side_effect = planted
    ckpt = _rewrite(_good_checkpoint(tmp_path / "model.pt"), model=f"{module}:Model")
    argv = {"predict": ["predict", "--checkpoint", str(ckpt), "--data", str(store_path), "--out", str(tmp_path / "p.zarr")],
            "tune-decode": ["tune-decode", "--checkpoint", str(ckpt), "--data", str(store_path), "--frames", "2"]}[command]
    line = refused_in_one_line(capsys, argv, str(ckpt), f"{module}:Model", "not built in or an installed plugin",
                      f"--model {module}:Model")
    assert module not in sys.modules and not side_effect.exists(), line
    assert not (tmp_path / "p.zarr").exists()


def test_checkpoint_naming_this_prints_no_zen(store_path, tmp_path, capsys):
    was_imported = "this" in sys.modules
    ckpt = _rewrite(_good_checkpoint(tmp_path / "model.pt"), model="this:X")
    refused_in_one_line(capsys, ["predict", "--checkpoint", str(ckpt), "--data", str(store_path), "--out", str(tmp_path / "p.zarr")],
               "'this:X'")
    assert was_imported or "this" not in sys.modules
    with pytest.raises(ModelError, match="not built in or an installed plugin"):
        load_checkpoint(ckpt)


def test_a_wrong_model_typed_does_not_trust_the_checkpoint(store_path, planted, tmp_path, capsys):
    module, side_effect = planted
    ckpt = _rewrite(_good_checkpoint(tmp_path / "model.pt"), model=f"{module}:Model")
    refused_in_one_line(capsys, ["predict", "--checkpoint", str(ckpt), "--data", str(store_path), "--model", "cnn",
                        "--out", str(tmp_path / "p.zarr")], "not built in or an installed plugin")
    assert module not in sys.modules and not side_effect.exists()


def test_typed_model_path_is_trusted(store_path, planted, tmp_path, capsys):
    """The explicit-trust path: the user types the checkpoint's ``module:Class``, and only then it loads."""
    module, side_effect = planted
    ckpt = _rewrite(_good_checkpoint(tmp_path / "model.pt"), model=f"{module}:Model",
                    config={"preset": "tiny", "in_channels": 7, "options": {}},
                    state_dict={"bias": torch.zeros(1)})
    out = tmp_path / "p.zarr"
    code = main(["predict", "--checkpoint", str(ckpt), "--data", str(store_path), "--model", f"{module}:Model",
                 "--out", str(out)])
    assert code == 0, capsys.readouterr().err
    assert side_effect.exists() and out.is_dir()


def test_subprocess_predict_from_the_folder_of_the_planted_module(store_path, tmp_path):
    """``python -m dogma_bench predict`` run where ``evil.py`` lies (``-m`` puts that folder on sys.path)."""
    (tmp_path / "evil.py").write_text(textwrap.dedent(PLANTED))
    side_effect = tmp_path / "imported.txt"
    ckpt = _rewrite(_good_checkpoint(tmp_path / "model.pt"), model="evil:Model")
    env = {**os.environ, "DOGMA_BENCH_TEST_SIDE_EFFECT": str(side_effect), "PYTHONPATH": str(ROOT)}
    result = subprocess.run([sys.executable, "-m", "dogma_bench", "predict", "--checkpoint", str(ckpt), "--data",
                             str(store_path), "--out", str(tmp_path / "p.zarr")], cwd=tmp_path, env=env,
                            capture_output=True, text=True, timeout=300)
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, result.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and "'evil:Model'" in lines[0], result.stderr
    assert not side_effect.exists() and not (tmp_path / "p.zarr").exists()


def test_resume_of_a_run_naming_a_planted_module(store_path, planted, tmp_path, capsys):
    module, side_effect = planted
    run = tmp_path / "run"
    run.mkdir()
    _good_checkpoint(run / "model.pt")
    torch.save({"model": {}}, run / "last.pt")
    from dogma_bench.store import open_store

    saved = {"data": str(store_path), "data_fingerprint": open_store(store_path).fingerprint,
             "config": {"model": f"{module}:Model", "max_steps": 1}}
    (run / "train_config.json").write_text(json.dumps(saved))
    refused_in_one_line(capsys, ["train", "--data", str(store_path), "--out", str(run), "--resume"],
               "train_config.json", f"--model {module}:Model")
    assert module not in sys.modules and not side_effect.exists()


def _base_fields() -> dict:
    model = create_model("convlstm", "tiny")
    return {"model": "convlstm", "config": model.config()}


#: field -> (a hostile value, what the message names)
MALFORMED = {
    "preset": ({"config": {"preset": "huge", "in_channels": 7, "options": {}}}, "config.preset"),
    "in_channels string": ({"config": {"preset": "tiny", "in_channels": "7", "options": {}}}, "config.in_channels"),
    "in_channels 10**9": ({"config": {"preset": "tiny", "in_channels": 10**9, "options": {}}}, "config.in_channels"),
    "option overriding in_channels": ({"config": {"preset": "tiny", "in_channels": 7,
                                                  "options": {"in_channels": 10**9}}}, "config.options"),
    "option table": ({"config": {"preset": "tiny", "in_channels": 7, "options": {"dropout": {"a": 1}}}},
                     "config.options.dropout"),
    "unknown channel": ({"channels": ["m_occ", "bogus"]}, "channels"),
    "grid rows string": ({"grid": {"rows": "64", "cols": 64, "resolution": 0.3}}, "grid.rows"),
    "grid rows negative": ({"grid": {"rows": -64, "cols": 64, "resolution": 0.3}}, "grid.rows"),
    "grid 10**6 cells a side": ({"grid": {"rows": 10**6, "cols": 10**6, "resolution": 0.3}}, "grid.rows"),
    "grid resolution zero": ({"grid": {"rows": 64, "cols": 64, "resolution": 0.0}}, "grid.resolution"),
    "anchors: 3 shapes": ({"anchors": {"shapes": [[1.0, 2.0]] * 3, "orientations_deg": [0.0] * 12}}, "anchors.shapes"),
    "anchors: negative shape": ({"anchors": {"shapes": [[1.0, -2.0]] * 10, "orientations_deg": [0.0] * 12}},
                                "anchors.shapes"),
    "anchors: orientations text": ({"anchors": {"shapes": [[1.0, 2.0]] * 10, "orientations_deg": "all"}},
                                   "anchors.orientations_deg"),
    "decode threshold text": ({"decode": {"score_threshold": "low"}}, "decode.score_threshold"),
    "decode unknown key": ({"decode": {"code": "x"}}, "decode"),
    "decode 10**6 candidates": ({"decode": {"max_candidates": 10**6}}, "memory budget"),
    "tracking out of range": ({"tracking": {"min_score": 2.0}}, "tracking"),
    "train supervision": ({"train": {"config": {"supervision": "oracle"}}}, "train.config.supervision"),
    "weights not tensors": ({"state_dict": {"w": [1, 2, 3]}}, "state_dict"),
    "model name with a newline": ({"model": "cnn\nerror: forged"}, "model"),
    "fingerprint": ({"data_fingerprint": "abc"}, "data_fingerprint"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_checkpoint_field(store_path, tmp_path, capsys, case):
    changes, field = MALFORMED[case]
    ckpt = _rewrite(_good_checkpoint(tmp_path / "model.pt"), **changes)
    out = tmp_path / "p.zarr"
    refused_in_one_line(capsys, ["predict", "--checkpoint", str(ckpt), "--data", str(store_path), "--out", str(out)],
               str(ckpt), field)
    assert not out.exists()


def test_option_making_the_model_huge_is_refused_before_allocation(store_path, tmp_path, capsys):
    """10⁶ ConvLSTM channels: terabytes of weights, measured on the meta device and refused."""
    ckpt = _good_checkpoint(tmp_path / "model.pt", "convlstm")
    config = torch.load(ckpt, weights_only=True)["config"]
    _rewrite(ckpt, config={**config, "options": {**config["options"], "lstm_channels": 10**6}})
    refused_in_one_line(capsys, ["predict", "--checkpoint", str(ckpt), "--data", str(store_path), "--out", str(tmp_path / "p.zarr")],
               str(ckpt), "lstm_channels", "memory budget")


def test_a_sane_model_over_a_small_budget_is_refused(tmp_path, monkeypatch):
    ckpt = _good_checkpoint(tmp_path / "model.pt")
    monkeypatch.setenv("DOGMA_BENCH_MEMORY_BUDGET", "1K")
    with pytest.raises(ResourceLimitError, match="memory budget of 1.0 KiB"):
        load_checkpoint(ckpt)
    monkeypatch.delenv("DOGMA_BENCH_MEMORY_BUDGET")
    model, config = load_checkpoint(ckpt)
    assert config["model"] == "cnn" and not model.training


def _variant(tmp_path: Path, name: str, change) -> Path:
    path = _good_checkpoint(tmp_path / name / "model.pt")
    data = torch.load(path, weights_only=True)
    change(data["state_dict"])
    torch.save(data, path)
    return path


@pytest.mark.parametrize("how", ["missing weight", "extra weight", "shape", "dtype", "model"])
def test_average_of_mismatched_checkpoints(tmp_path, capsys, how):
    first = _good_checkpoint((tmp_path / "a").mkdir() or tmp_path / "a" / "model.pt")
    key = next(iter(torch.load(first, weights_only=True)["state_dict"]))
    if how == "model":
        (tmp_path / "b").mkdir()
        second = _good_checkpoint(tmp_path / "b" / "model.pt", "convlstm")
        needle = "in model"
    else:
        (tmp_path / "b").mkdir()
        change = {"missing weight": lambda s: s.pop(key), "extra weight": lambda s: s.update(extra=torch.zeros(2)),
                  "shape": lambda s: s.update({key: torch.zeros(3)}),
                  "dtype": lambda s: s.update({key: s[key].double()})}[how]
        second = _variant(tmp_path, "b", change)
        needle = {"missing weight": "presence", "extra weight": "presence", "shape": "shape", "dtype": "dtype"}[how]
    out = tmp_path / "new" / "avg.pt"
    refused_in_one_line(capsys, ["average-checkpoints", str(first), str(second), "--out", str(out)], str(second), needle)
    assert not out.parent.exists()


def test_average_of_one_run_still_works(tmp_path):
    from dogma_bench.models.checkpoint import average_checkpoints

    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = _good_checkpoint(tmp_path / "a" / "model.pt"), _good_checkpoint(tmp_path / "b" / "model.pt")
    out = average_checkpoints([a, b], tmp_path / "avg" / "model.pt")
    model, config = load_checkpoint(out)
    assert config["train"]["averaged_steps"] == [1, 1]


def test_checkpoint_of_an_installed_plugin_loads_without_trust(planted, tmp_path):
    """An entry point is installed code: a checkpoint naming it loads; the same class named by its
    module path in the file does not."""
    module, side_effect = planted
    dist = tmp_path / "evil_dogma_plant-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: evil-dogma-plant\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[dogma_bench.models]\nplanted = {module}:Model\n")
    ckpt = _rewrite(_good_checkpoint(tmp_path / "model.pt"), model="planted",
                    config={"preset": "tiny", "in_channels": 7, "options": {}}, state_dict={"bias": torch.zeros(1)})
    model, config = load_checkpoint(ckpt)
    assert config["model"] == "planted" and side_effect.exists()
    _rewrite(ckpt, model=f"{module}:Model")
    with pytest.raises(ModelError, match="not built in or an installed plugin"):
        load_checkpoint(ckpt)
