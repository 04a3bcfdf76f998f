"""Training on the tiny data set: real steps, checkpoints, resume, DDP, predict into the harness."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dogma_bench.cli import main
from dogma_bench.evaluate import read_predictions, validate_predictions
from dogma_bench.models import ModelError, load_checkpoint, run_model
from dogma_bench.models.checkpoint import checkpoint_config
from dogma_bench.pipeline import build_store
from dogma_bench.store import open_store
from dogma_bench.train import TrainConfig, TrainError, train
from dogma_bench.train.data import TargetWindows, store_anchors
from dogma_bench.store.torch_dataset import DogmaWindows
from tests.conftest import DATASETS


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("train") / "tiny.zarr"
    build_store(DATASETS / "tiny.toml", path, sequences=4, workers=1, progress=False)
    return str(path)


def _weights(path):
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def _loss_on(model, windows):
    from dogma_bench.models.loss import grid_loss
    from dogma_bench.train.data import collate_targets

    model.eval()
    with torch.no_grad():
        losses = []
        for i in range(len(windows)):
            batch = collate_targets([windows[i]])
            out, _ = run_model(model, batch["x"])
            losses.append(float(grid_loss(out, {k: batch[k] for k in ("static", "iou", "dw", "dl", "dori", "a_max")})[0]))
    return float(np.mean(losses))


def test_a_few_steps_lower_the_loss(tiny, tmp_path):
    from dogma_bench.models import create_model

    store = open_store(tiny)
    windows = TargetWindows(DogmaWindows(tiny, "train", window=4, stride=4), store.grid, store_anchors(store))
    torch.manual_seed(0)
    before = _loss_on(create_model("convlstm", "tiny", dropout=0.0), windows)  # the run's initial weights
    cfg = TrainConfig(model="convlstm", window=4, stride=2, max_steps=30, lr=1e-3, val_windows=2, dropout=0.0)
    summary = train(cfg, tiny, tmp_path / "run")
    rows = [json.loads(l) for l in (tmp_path / "run" / "history.jsonl").read_text().splitlines()]
    assert sum("loss" in r for r in rows) == 30 and summary["steps"] == 30
    assert any("validation" in r for r in rows)
    after = _loss_on(load_checkpoint(tmp_path / "run" / "model.pt")[0], windows)
    assert after < 0.5 * before, (before, after)


def test_checkpoint_round_trip_and_weights_only(tiny, tmp_path):
    train(TrainConfig(model="cnn", window=2, max_steps=3, val_windows=0), tiny, tmp_path / "run")
    raw = torch.load(tmp_path / "run" / "model.pt", map_location="cpu", weights_only=True)
    assert raw["format"] == "dogma-bench-checkpoint" and raw["model"] == "cnn"
    model, config = load_checkpoint(tmp_path / "run" / "model.pt")
    assert not model.training and config["train"]["steps"] == 3
    assert config["data_fingerprint"] == open_store(tiny).fingerprint
    assert json.loads((tmp_path / "run" / "config.json").read_text())["model"] == "cnn"
    for k, v in model.state_dict().items():
        assert torch.equal(v, raw["state_dict"][k])
    x = torch.rand(1, 2, 7, 64, 64)
    out, _ = run_model(model, x)
    assert out.iou.shape == (1, 2, 120, 64, 64)


def test_resume_continues_the_same_run(tiny, tmp_path):
    cfg = dict(model="convlstm", window=3, stride=3, lr=1e-3, val_windows=1, checkpoint_every=2, crop=32)
    train(TrainConfig(**cfg, max_steps=6), tiny, tmp_path / "straight")
    train(TrainConfig(**cfg, max_steps=3), tiny, tmp_path / "split")
    train(TrainConfig(**cfg, max_steps=6), tiny, tmp_path / "split", resume=True)
    a, b = _weights(tmp_path / "straight" / "model.pt"), _weights(tmp_path / "split" / "model.pt")
    for k in a:
        assert torch.equal(a[k], b[k]), k
    with pytest.raises(TrainError, match="already holds a run"):
        train(TrainConfig(**cfg, max_steps=2), tiny, tmp_path / "straight")
    with pytest.raises(TrainError, match="nothing to resume"):
        train(TrainConfig(**cfg, max_steps=2), tiny, tmp_path / "empty", resume=True)


def test_crops_move_the_targets_with_the_grid(tiny):
    store = open_store(tiny)
    windows = DogmaWindows(tiny, "train", window=2)
    full = TargetWindows(windows, store.grid, store_anchors(store))
    cut = TargetWindows(windows, store.grid, store_anchors(store), crop=32, seed=3)
    for i in range(len(windows)):
        a, b = full[i], cut[i]
        r0, c0 = b["origin"]
        sl = (slice(None), slice(r0, r0 + 32), slice(c0, c0 + 32))
        assert torch.equal(a["x"][:, :, r0 : r0 + 32, c0 : c0 + 32], b["x"])
        torch.testing.assert_close(a["a_max"][sl], b["a_max"], atol=1e-5, rtol=0)
        assert torch.equal(a["static"][sl], b["static"])


def test_train_config_errors():
    with pytest.raises(TrainError, match="window must be a positive integer"):
        TrainConfig(window=0)
    with pytest.raises(TrainError, match="channels must be one of"):
        TrainConfig(channels="velocities")


def test_cli_train_predict_and_score(tiny, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--model", "cnn", "--data", tiny, "--out", str(run), "--window", "2", "--max-steps", "2"]) == 0
    pred = tmp_path / "pred.zarr"
    assert main(["predict", "--checkpoint", str(run / "model.pt"), "--data", tiny, "--out", str(pred)]) == 0
    p = read_predictions(pred)
    assert p.meta["model"] == "cnn" and p.meta["data_fingerprint"] == open_store(tiny).fingerprint
    validate_predictions(p, open_store(tiny), "test")
    assert main(["evaluate", str(pred), "--data", tiny, "--out", str(tmp_path / "report")]) == 0
    assert (tmp_path / "report" / "metrics.json").is_file()
    capsys.readouterr()
    # bad input: one line, exit 2, nothing written
    assert main(["predict", "--checkpoint", str(tmp_path / "nope.pt"), "--data", tiny, "--out", str(tmp_path / "p2")]) == 2
    assert "does not exist" in capsys.readouterr().err and not (tmp_path / "p2").exists()
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    assert main(["predict", "--checkpoint", str(junk), "--data", tiny, "--out", str(tmp_path / "p3")]) == 2
    assert "not a readable torch checkpoint" in capsys.readouterr().err
    assert main(["predict", "--checkpoint", str(run / "model.pt"), "--model", "convlstm", "--data", tiny,
                 "--out", str(tmp_path / "p4")]) == 2
    assert "does not match the checkpoint" in capsys.readouterr().err
    assert main(["train", "--model", "nope", "--data", tiny, "--out", str(tmp_path / "r2"), "--max-steps", "1"]) == 2
    assert "unknown model 'nope'" in capsys.readouterr().err
    assert main(["train", "--data", tiny, "--out", str(run), "--max-steps", "1"]) == 2
    assert "already holds a run" in capsys.readouterr().err


def test_checkpoint_that_does_not_fit_the_model(tiny, tmp_path):
    train(TrainConfig(model="cnn", window=2, max_steps=1, val_windows=0), tiny, tmp_path / "run")
    data = torch.load(tmp_path / "run" / "model.pt", weights_only=True)
    data["model"] = "convlstm"
    torch.save(data, tmp_path / "wrong.pt")
    with pytest.raises(ModelError, match="does not fit model 'convlstm'"):
        load_checkpoint(tmp_path / "wrong.pt")
    del data["anchors"]
    torch.save(data, tmp_path / "incomplete.pt")
    with pytest.raises(ModelError, match="missing anchors"):
        checkpoint_config(tmp_path / "incomplete.pt")


@pytest.mark.slow
def test_readme_torchrun_line_two_gloo_processes_match_one_process(tiny, tmp_path):
    """The README's multi-process line, as written (``-m dogma_bench``), with 2 gloo processes on
    the tiny set; dropout off (each process draws its own masks), so that 2 processes at batch 1
    are the same maths as one process at batch 2."""
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    line = next(l for l in readme.splitlines() if l.startswith("torchrun "))
    args = line.split()
    assert args[args.index("-m") + 1] == "dogma_bench" and args[args.index("-m") + 2] == "train"
    args[args.index("--nproc_per_node") + 1] = "2"
    args[args.index("--data") + 1] = tiny
    args[args.index("--out") + 1] = str(tmp_path / "ddp")
    args[0] = shutil.which("torchrun", path=str(Path(sys.executable).parent))
    assert args[0], "torchrun comes with torch"
    common = ["--window", "2", "--stride", "2", "--max-steps", "3", "--lr", "1e-3", "--threads", "1", "--dropout", "0"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    ddp = subprocess.run([*args, *common, "--batch-size", "1"], env=env, capture_output=True, text=True, timeout=600)
    assert ddp.returncode == 0, ddp.stderr[-2000:]
    single = subprocess.run([sys.executable, "-m", "dogma_bench", "train", "--model", args[args.index("--model") + 1],
                             "--data", tiny, *common, "--batch-size", "2", "--out", str(tmp_path / "one")], env=env,
                            capture_output=True, text=True, timeout=600)
    assert single.returncode == 0, single.stderr[-2000:]
    a, b = _weights(tmp_path / "ddp" / "model.pt"), _weights(tmp_path / "one" / "model.pt")
    loose = 0
    for k in a:
        # the balanced loss sums its windows in another order than two processes do: Adam turns last-bit
        # gradient differences of near-zero weights into differences of a few 1e-6, on some CPUs up to ~2e-5
        # (AMD EPYC, AVX2); a wrong gradient would move weights by the learning rate (1e-3) everywhere
        torch.testing.assert_close(a[k], b[k], rtol=1e-4, atol=1e-4)
        loose += int(((a[k] - b[k]).abs() > 1e-5 + 1e-4 * b[k].abs()).sum())
    # on AMD EPYC 117 of 276 995 weights (0.04 %) differ by more than 1e-5
    assert loose <= sum(v.numel() for v in a.values()) // 1_000, f"{loose} weights differ by more than 1e-5"
    assert json.loads((tmp_path / "ddp" / "train_config.json").read_text())["world_size"] == 2


def test_average_checkpoints(tiny, tmp_path, capsys):
    cfg = dict(model="cnn", window=2, val_windows=0, checkpoint_every=1)
    train(TrainConfig(**cfg, max_steps=1), tiny, tmp_path / "run")
    shutil.copy(tmp_path / "run" / "model.pt", tmp_path / "step1.pt")
    train(TrainConfig(**cfg, max_steps=3), tiny, tmp_path / "run", resume=True)
    a, b = _weights(tmp_path / "step1.pt"), _weights(tmp_path / "run" / "model.pt")
    assert main(["average-checkpoints", str(tmp_path / "step1.pt"), str(tmp_path / "run" / "model.pt"),
                 "--out", str(tmp_path / "avg" / "model.pt")]) == 0
    model, config = load_checkpoint(tmp_path / "avg" / "model.pt")
    assert config["train"]["averaged_steps"] == [1, 3]
    for k, v in model.state_dict().items():
        torch.testing.assert_close(v, (a[k] + b[k]) / 2)
    other = tmp_path / "other"
    train(TrainConfig(**{**cfg, "model": "convlstm"}, max_steps=1), tiny, other)
    capsys.readouterr()
    assert main(["average-checkpoints", str(tmp_path / "step1.pt"), str(other / "model.pt"), "--out", str(tmp_path / "x.pt")]) == 2
    assert "differs" in capsys.readouterr().err and not (tmp_path / "x.pt").exists()


def test_truth_supervision_targets_are_the_visible_truth(tiny):
    from dogma_bench.conventions import MIN_VISIBILITY
    from dogma_bench.geometry import rasterize_box

    store = open_store(tiny)
    seq = store.split("train")[0]
    windows = DogmaWindows(tiny, "train", window=2, stride=2, truth_cells=True, boxes="truth")
    item = TargetWindows(windows, store.grid, store_anchors(store), supervision="truth")[0]
    truth = store.truth_boxes(seq)
    first = truth[truth["frame"] == windows.items[0][1]]
    visible, hidden = np.zeros((store.grid.rows, store.grid.cols), bool), np.zeros((store.grid.rows, store.grid.cols), bool)
    for row in first.itertuples():
        rasterize_box(visible if row.visibility >= MIN_VISIBILITY else hidden, store.grid, row.x, row.y, row.width,
                      row.length, row.yaw)
    assert visible.any()
    assert np.array_equal(item["a_max"][0].numpy() > 0, visible)
    assert np.array_equal(item["care"][0].numpy() == 0, hidden & ~visible)
    occupied = item["x"][0, 0].numpy() > 0.5
    road_user = store.truth_cells(seq, slice(0, 1))[0]
    assert np.array_equal(item["dynamic"][0].numpy() > 0, occupied & road_user)
    assert np.array_equal(item["static"][0].numpy() > 0, occupied & ~road_user)
    with pytest.raises(ValueError, match="truth supervision needs"):
        TargetWindows(DogmaWindows(tiny, "train", window=2), store.grid, store_anchors(store), supervision="truth")


def test_supervision_warm_start_and_val_ap_are_recorded(tiny, tmp_path):
    first = tmp_path / "first"
    train(TrainConfig(model="convlstm", loss="paper", window=2, max_steps=2, val_windows=0), tiny, first)
    cfg = TrainConfig(model="convlstm", supervision="truth", window=2, max_steps=2, val_windows=1, val_ap_every=2,
                      init_from=str(first / "model.pt"), lr_schedule="cosine", warmup_steps=1)
    train(cfg, tiny, tmp_path / "run")
    _, config = load_checkpoint(tmp_path / "run" / "model.pt")
    assert config["train"]["config"]["supervision"] == "truth" and config["train"]["config"]["lr_decay_steps"] == 2
    assert config["config"]["options"]["centre_offsets"] is True
    meta = json.loads((tmp_path / "run" / "train_config.json").read_text())["initialised_from"]
    assert meta["copied"] > 10 and meta["partial"] == ["heads.out.weight", "heads.out.bias"]
    rows = [json.loads(l) for l in (tmp_path / "run" / "history.jsonl").read_text().splitlines()]
    val_ap = [r["val_ap"] for r in rows if "val_ap" in r]
    assert len(val_ap) == 1 and set(val_ap[0]) == {"truth", "truth_iou_0.3", "labels"}
    assert all(0.0 <= v <= 1.0 for v in val_ap[0].values())
    # best.pt: the weights at the best val AP, a checkpoint like model.pt that records its AP
    best_net, best = load_checkpoint(tmp_path / "run" / "best.pt")
    assert best["train"]["val_ap"] == val_ap[0] and best["train"]["steps"] == 2
    assert json.loads((tmp_path / "run" / "config.json").read_text())["train"]["steps"] == 2  # model.pt's, not best.pt's


def test_best_checkpoint_keeps_the_best_val_ap_over_a_resume(tiny, tmp_path):
    from dogma_bench.train.checkpoints import best_val_ap as _best_val_ap

    run = tmp_path / "run"
    base = dict(model="cnn", window=2, val_windows=0, val_ap_every=1, checkpoint_every=1)
    train(TrainConfig(max_steps=2, **base), tiny, run)
    rows = [json.loads(l) for l in (run / "history.jsonl").read_text().splitlines()]
    scores = [r["val_ap"]["truth"] for r in rows if "val_ap" in r]
    assert len(scores) == 2 and _best_val_ap(run / "history.jsonl") == max(scores)
    first_best = load_checkpoint(run / "best.pt")[1]["train"]
    assert first_best["val_ap"]["truth"] == max(scores) and first_best["steps"] == 1 + scores.index(max(scores))
    train(TrainConfig(max_steps=3, **base), tiny, run, resume=True)
    rows = [json.loads(l) for l in (run / "history.jsonl").read_text().splitlines()]
    scores = [r["val_ap"]["truth"] for r in rows if "val_ap" in r]
    best = load_checkpoint(run / "best.pt")[1]["train"]
    assert len(scores) == 3 and best["val_ap"]["truth"] == max(scores)
    assert best["steps"] == 1 + scores.index(max(scores))  # the first step that reached the best


def _written_out_rate(cfg, step):
    """The schedule as formulas: linear warm-up, then a cosine to the floor, then the floor."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    if cfg.lr_schedule == "cosine" and cfg.lr_decay_steps:
        done = min(max(step - cfg.warmup_steps, 0) / max(cfg.lr_decay_steps - cfg.warmup_steps, 1), 1.0)
        return cfg.lr * (cfg.lr_floor + (1 - cfg.lr_floor) * 0.5 * (1 + np.cos(np.pi * done)))
    return cfg.lr


@pytest.mark.parametrize("kwargs", [dict(lr=1e-3, lr_schedule="cosine", warmup_steps=10, lr_decay_steps=110, lr_floor=0.1),
                                    dict(lr=3e-4, lr_schedule="cosine", warmup_steps=50, lr_decay_steps=3200),
                                    dict(lr=3e-4, lr_schedule="cosine", warmup_steps=1, lr_decay_steps=300, lr_floor=0.0),
                                    dict(lr=3e-4, lr_schedule="cosine", lr_decay_steps=40),
                                    dict(lr=2e-4, warmup_steps=7), dict(lr=1e-3)])
def test_the_scheduler_gives_the_written_out_rates(kwargs):
    from dogma_bench.train.schedule import learning_rates, make_scheduler

    cfg = TrainConfig(**kwargs)
    rates = learning_rates(cfg, 3400)
    np.testing.assert_allclose(rates, [_written_out_rate(cfg, s) for s in range(3400)], rtol=1e-9, atol=0)
    # a resumed run's scheduler, stepped to where the run stopped, goes on with the same rates
    optimizer = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=cfg.lr)
    make_scheduler(optimizer, cfg, start=75)
    assert optimizer.param_groups[0]["lr"] == rates[75]


def test_learning_rate_schedule_and_old_configs():
    from dogma_bench.train.schedule import learning_rates

    rates = learning_rates(TrainConfig(lr=1e-3, lr_schedule="cosine", warmup_steps=10, lr_decay_steps=110, lr_floor=0.1), 501)
    assert rates[0] == pytest.approx(1e-4) and rates[9] == pytest.approx(1e-3)
    assert rates[60] == pytest.approx(1e-3 * (0.1 + 0.9 * 0.5)) and rates[500] == pytest.approx(1e-4)
    assert TrainConfig.from_dict({"model": "cnn", "val_ap_frames": 30}).val_ap_every == 0  # a field that is gone
    old = TrainConfig.from_dict({"model": "cnn", "loss": {"static": 0.5, "iou": 1.0, "dw": 0.01, "dl": 0.05, "dori": 0.25,
                                                          "foreground_gain": 400.0, "focus_iou": 4.0, "focus_offsets": 1.0,
                                                          "weight_decay": 1e-7}})
    assert old.loss == "paper" and old.centre_offsets is False and old.log_sizes is False
    for bad, match in ((dict(loss="focal"), "loss must be one of"), (dict(supervision="oracle"), "supervision must be one of"),
                       (dict(lr_schedule="step"), "lr_schedule must be one of"),
                       (dict(occluded_labels="keep"), "occluded_labels must be one of")):
        with pytest.raises(TrainError, match=match):
            TrainConfig(**bad)


def test_tune_decode_writes_the_best_into_the_checkpoint_and_predict_uses_it(tiny, tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--model", "cnn", "--data", tiny, "--out", str(run), "--window", "2", "--max-steps", "2",
                 "--supervision", "truth"]) == 0
    capsys.readouterr()
    assert main(["tune-decode", "--checkpoint", str(run / "model.pt"), "--data", tiny, "--split", "test"]) == 2
    assert "test split is for the final table only" in capsys.readouterr().err
    split = next(s for s in ("val", "train") if open_store(tiny).split(s))
    assert main(["tune-decode", "--checkpoint", str(run / "model.pt"), "--data", tiny, "--split", split, "--frames", "3",
                 "--write"]) == 0
    assert "score_threshold" in capsys.readouterr().out
    _, config = load_checkpoint(run / "model.pt")
    assert set(config["decode"]) == {"score_threshold", "nms_iou", "max_candidates", "vote"}
    assert json.loads((run / "config.json").read_text())["decode"] == config["decode"]
    pred = tmp_path / "pred.zarr"
    assert main(["predict", "--checkpoint", str(run / "model.pt"), "--data", tiny, "--out", str(pred)]) == 0
    meta = read_predictions(pred).meta
    assert meta["supervision"] == "truth"
    # the operating point found on the tuning split is the tracker's score gate, checkpoint -> meta
    if "tracking" in config:
        assert 0.0 <= config["tracking"]["min_score"] <= 1.0
        assert meta["track_min_score"] == config["tracking"]["min_score"]
    else:  # no box matched on the tuning split: no operating point, the tracker's default applies
        assert "track_min_score" not in meta
    boxes = read_predictions(pred).boxes
    assert len(boxes) == 0 or float(boxes["score"].min()) >= config["decode"]["score_threshold"] - 1e-9
    assert main(["learning-curve", str(run), "--out", str(tmp_path / "curve.png")]) == 0
    assert (tmp_path / "curve.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["learning-curve", str(tmp_path / "nothing"), "--out", str(tmp_path / "c2.png")]) == 2
    assert "does not exist" in capsys.readouterr().err and not (tmp_path / "c2.png").exists()


def test_score_form_is_checked():
    from dogma_bench.models.loss import BalancedLoss

    with pytest.raises(ValueError, match="score_form must be one of 'paper', 'bce'"):
        BalancedLoss(score_form="focal")
    with pytest.raises(TrainError, match="score_form"):
        TrainConfig(balanced_loss={"score_form": "focal"})


def test_dynamic_cells_without_a_box_are_not_background(tiny):
    store = open_store(tiny)
    windows = DogmaWindows(tiny, "train", window=2, stride=2)
    data = TargetWindows(windows, store.grid, store_anchors(store))
    found = 0
    for i in range(len(data)):
        item = data[i]
        dynamic, boxed, care = item["dynamic"] > 0, item["a_max"] > 0, item["care"] > 0
        assert torch.equal(dynamic, torch.from_numpy(item_cells(windows, i) == 2))
        assert not (care & dynamic & ~boxed).any()  # left out of the score terms
        assert care[~dynamic | boxed].all()  # everything else counts (the labels ignore no box)
        found += int((dynamic & ~boxed).sum())
    assert found > 0  # the tiny set has such cells: the rule is exercised


def item_cells(windows, i):
    return windows[i]["cells"].numpy()
