"""Memory at work: the recurrent layouts, stateful truncated BPTT, input withholding, the truth
horizon, the memory ablation (``--reset-state-every``) and the new run fields in checkpoints."""

import json

import numpy as np
import pandas as pd
import pytest
import torch

from dogma_bench.conventions import MIN_VISIBILITY
from dogma_bench.evaluate.predictions import PredictionError, check_meta, read_predictions
from dogma_bench.models import ModelError, create_model, load_checkpoint, run_model
from dogma_bench.models.checkpoint import checkpoint_config
from dogma_bench.models.predict import online_frames
from dogma_bench.pipeline import build_store
from dogma_bench.store import open_store
from dogma_bench.store.torch_dataset import DogmaWindows, _with_hidden_age
from dogma_bench.train import TrainConfig, TrainError, train
from dogma_bench.train.data import TARGETS, TargetWindows, collate_targets, store_anchors
from dogma_bench.train.loop import _Feed
from dogma_bench.train.sampling import withhold_input
from tests.conftest import DATASETS


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("memory") / "tiny.zarr"
    build_store(DATASETS / "tiny.toml", path, sequences=4, workers=1, progress=False)
    return str(path)


@pytest.fixture(scope="module")
def cnn_run(tiny, tmp_path_factory):
    run = tmp_path_factory.mktemp("cnn") / "run"
    train(TrainConfig(model="cnn", window=2, max_steps=1, val_windows=0), tiny, run)
    return run


@pytest.mark.parametrize("memory", ["normed", "multiscale"])
def test_memory_layouts_run_online_like_one_window(memory):
    torch.manual_seed(0)
    model = create_model("convlstm", "tiny", dropout=0.0, memory=memory).eval()
    assert model.config()["options"]["memory"] == memory
    x = torch.rand(1, 5, 7, 48, 48)
    with torch.no_grad():
        whole, _ = model(x)
        first, state = model(x[:, :2])
        rest, _ = model(x[:, 2:], state)
        reset, _ = model(x[:, 2:])
    torch.testing.assert_close(rest.iou, whole.iou[:, 2:])
    assert not torch.allclose(reset.iou, whole.iou[:, 2:])  # the state reaches the heads
    if memory == "multiscale":
        assert isinstance(state, tuple) and len(state) == 3 and all(len(s) == 2 for s in state)


def test_paper_layout_keeps_its_config_and_weights():
    torch.manual_seed(0)
    model = create_model("convlstm", "tiny")
    assert "memory" not in model.config()["options"]
    assert not any("norm" in k or "skip_lstms" in k for k in model.state_dict())
    torch.manual_seed(0)
    explicit = create_model("convlstm", "tiny", memory="paper")
    for k, v in model.state_dict().items():
        assert torch.equal(v, explicit.state_dict()[k])
    with pytest.raises(ModelError, match="memory must be one of"):
        create_model("convlstm", "tiny", memory="deep")


def test_stateful_feed_walks_whole_sequences_with_one_crop(tiny):
    cfg = TrainConfig(bptt="stateful", window=4, burn_in=3, batch_size=2, crop=32, seed=5)
    store = open_store(tiny)
    windows = DogmaWindows(tiny, "train", window=7)
    feed = _Feed(cfg, TargetWindows(windows, store.grid, store_anchors(store), crop=32, seed=5), 0, 1)
    steps = []
    for epoch, batch, fresh, scored_from, ends in feed(0):
        steps.append((epoch, batch["x"].shape[1], fresh, scored_from, ends))
        if ends:
            break
    frames = min(store.frames(s) for s in store.split("train"))
    assert steps[0] == (0, 7, True, 3, False)                      # burn-in + window, from frame 0
    assert all(not s[2] and s[3] == 0 for s in steps[1:])          # then consecutive, state carried
    assert sum(s[1] for s in steps) == frames and steps[-1][4]
    # one crop per sequence for its whole run, and each window starts where the last one ended
    chunks = list(feed.train_set.chunk(store.split("train")[0], s, 4, feed.train_set.sequence_crop(0))["origin"]
                  for s in (7, 11))
    assert chunks[0] == chunks[1]


def test_stateful_training_carries_the_state_into_the_loss(tiny, tmp_path):
    """With a learning rate too small to move the weights, the loss of step 2 is that of the
    second window run from the state the first left, not from a zero state."""
    cfg = TrainConfig(model="convlstm", bptt="stateful", window=3, batch_size=2, crop=32, lr=1e-12, dropout=0.0,
                      max_steps=2, val_windows=0, seed=2, memory="multiscale")
    train(cfg, tiny, tmp_path / "run")
    rows = [json.loads(l) for l in (tmp_path / "run" / "history.jsonl").read_text().splitlines()]
    logged = rows[1]["loss"]
    store = open_store(tiny)
    data = TargetWindows(DogmaWindows(tiny, "train", window=3), store.grid, store_anchors(store), crop=32, seed=2)
    feed = _Feed(cfg, data, 0, 1)
    torch.manual_seed(cfg.seed)
    model = create_model("convlstm", "tiny", dropout=0.0, centre_offsets=True, log_sizes=True, memory="multiscale")
    batches = feed(0)
    _, first, *_ = next(batches)
    _, second, fresh, *_ = next(batches)
    assert not fresh
    with torch.no_grad():
        _, state = run_model(model, first["x"])
        carried = float(cfg.loss_of(run_model(model, second["x"], state)[0], {k: second[k] for k in TARGETS})[0])
        zero = float(cfg.loss_of(run_model(model, second["x"])[0], {k: second[k] for k in TARGETS})[0])
    # float32 losses of ~60 agree to ~1e-5; the zero state's differs a hundred times more
    assert abs(logged - carried) <= 1e-5 and abs(carried - zero) > 1e-3, (logged, carried, zero)


def test_stateful_resume_continues_the_same_run(tiny, tmp_path):
    cfg = dict(model="convlstm", bptt="stateful", window=3, batch_size=1, crop=32, lr=1e-3, val_windows=0, checkpoint_every=2,
               memory="normed", window_max=5, window_curriculum_steps=4)
    train(TrainConfig(**cfg, max_steps=5), tiny, tmp_path / "straight")
    train(TrainConfig(**cfg, max_steps=3), tiny, tmp_path / "split")
    train(TrainConfig(**cfg, max_steps=5), tiny, tmp_path / "split", resume=True)
    a = torch.load(tmp_path / "straight" / "model.pt", weights_only=True)["state_dict"]
    b = torch.load(tmp_path / "split" / "model.pt", weights_only=True)["state_dict"]
    for k in a:
        assert torch.equal(a[k], b[k]), k
    windows = [json.loads(l).get("window") for l in (tmp_path / "straight" / "history.jsonl").read_text().splitlines()]
    assert [w for w in windows if w] == [3, 4, 4, 4, 5]  # 3 + (2 · step / 4) rounded to even


def test_burn_in_frames_are_not_scored(tiny):
    from dogma_bench.train.loop import _train_step
    from dogma_bench.train.schedule import make_scheduler

    store = open_store(tiny)
    data = TargetWindows(DogmaWindows(tiny, "train", window=4), store.grid, store_anchors(store), crop=32)
    batch = collate_targets([data[0]])
    cfg = TrainConfig(lr=1e-12)
    losses = []
    for poison in (False, True):
        torch.manual_seed(0)
        model = create_model("convlstm", "tiny", dropout=0.0, centre_offsets=True, log_sizes=True)
        optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
        b = {k: (v.clone() if torch.is_tensor(v) else v) for k, v in batch.items()}
        if poison:  # targets of the burn-in frames that would change the loss if they were scored
            b["static"][:, :2] = 1 - b["static"][:, :2]
        losses.append(_train_step(model, optimizer, make_scheduler(optimizer, cfg), b, cfg, 0, scored_from=2)[0])
    assert losses[0] == losses[1]


def test_withholding_blanks_frames_and_leaves_the_rest():
    cfg = TrainConfig(withhold_rate=1.0, withhold_frames=2, withhold_region="square", seed=3)
    channels = ("m_occ", "m_free", "v_east", "v_north", "var_v_east", "var_v_north", "cov_v_en")
    x = torch.rand(6, 7, 20, 20) + 0.1
    y = withhold_input(x, channels, cfg, [4, 0], scored_from=2)
    assert torch.equal(y, withhold_input(x, channels, cfg, [4, 0], scored_from=2))  # drawn from the key
    changed = (y != x).any(dim=1)
    frames = changed.flatten(1).any(dim=1).nonzero().flatten().tolist()
    assert 1 <= len(frames) <= 2 and frames[0] >= 2 and frames == list(range(frames[0], frames[0] + len(frames)))
    assert changed[frames[0]].sum() == 10 * 10  # a square of half the side
    t = frames[0]
    assert (y[t, 0][changed[t]] == 0).all() and (y[t, 4][changed[t]] == x[t, 4].max()).all()
    assert torch.equal(withhold_input(x, channels, TrainConfig(), [4, 0]), x)


def test_truth_horizon_makes_recently_hidden_boxes_positives(tiny):
    store = open_store(tiny)
    seq = store.split("train")[0]
    windows = DogmaWindows(tiny, "train", window=store.frames(seq), truth_cells=True, boxes="truth", hidden_horizon=5)
    item = windows.read_frames(seq, 0, store.frames(seq))
    truth = store.truth_boxes(seq)
    hidden = truth[truth["visibility"] < MIN_VISIBILITY]
    counts = len(item["boxes"]), len(item["hidden"]), len(item["ignored"])
    assert counts[0] == (truth["visibility"] >= MIN_VISIBILITY).sum() and counts[1] + counts[2] == len(hidden)
    # the hidden age on a track seen, hidden 3 frames, seen, hidden 7 frames; and one never seen
    table = pd.DataFrame({"frame": [*range(13), 0, 1], "track_id": [0] * 13 + [1, 1],
                          "visibility": [1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 1, 0.1, 0.1]})
    ages = _with_hidden_age(table)["hidden_age"].tolist()
    assert ages[:13] == [0, 1, 2, 3, 0, 1, 2, 3, 4, 5, 6, 7, 0] and min(ages[13:]) > 10**6
    targets = TargetWindows(windows, store.grid, store_anchors(store), supervision="truth", hidden_weight=3.0).chunk(seq, 0, 10)
    assert set(np.unique(targets["weight"].numpy())) <= {1.0, 3.0}
    with pytest.raises(TrainError, match="truth_horizon needs --supervision truth"):
        TrainConfig(truth_horizon=3)


def test_reset_every_k_is_k_frame_pieces_from_zero_state(tiny):
    store = open_store(tiny)
    torch.manual_seed(1)
    model = create_model("convlstm", "tiny", dropout=0.0, memory="normed").eval()
    config = {"channels": list(store.channels), "grid": {"resolution": store.grid.resolution}}
    seq = store.split("val")[0]
    got = [frame["iou"] for _, frame, _ in online_frames(model, config, store, seq, chunk=4, frames=14, reset_state_every=3)]
    x = torch.from_numpy(store.dogma(seq, slice(0, 14)).astype(np.float32))[None]
    with torch.no_grad():
        expected = [run_model(model, x[:, s : s + 3])[0].iou[0].numpy() for s in range(0, 14, 3)]
    expected = [f for piece in expected for f in piece]
    assert len(got) == 14
    for a, b in zip(got, expected):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    online = [frame["iou"] for _, frame, _ in online_frames(model, config, store, seq, chunk=4, frames=14)]
    assert not np.allclose(online[5], got[5])
    with pytest.raises(ModelError, match="reset_state_every"):
        next(online_frames(model, config, store, seq, reset_state_every=0))


def test_predict_records_the_reset_and_meta_checks_it(tiny, tmp_path, capsys):
    from dogma_bench.cli import main

    run = tmp_path / "run"
    train(TrainConfig(model="convlstm", window=2, max_steps=1, val_windows=0), tiny, run)
    out = tmp_path / "reset.zarr"
    assert main(["predict", "--checkpoint", str(run / "model.pt"), "--data", tiny, "--out", str(out),
                 "--reset-state-every", "1"]) == 0
    assert read_predictions(out).meta["reset_state_every"] == 1
    capsys.readouterr()
    assert main(["predict", "--checkpoint", str(run / "model.pt"), "--data", tiny, "--out", str(tmp_path / "p"),
                 "--reset-state-every", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--reset-state-every must be at least 1" in err
    meta = dict(read_predictions(out).meta)
    for bad in (0, 1.5, True, "1"):
        with pytest.raises(PredictionError, match="reset_state_every"):
            check_meta({**meta, "reset_state_every": bad})


@pytest.mark.parametrize("field,value", [("bptt", "tbptt"), ("burn_in", -1), ("withhold_rate", 2.0), ("memory", "deep"),
                                         ("withhold_region", "ring"), ("window_max", 0), ("hidden_weight", "heavy"),
                                         ("truth_horizon", 1.5)])
def test_checkpoint_run_fields_are_validated(cnn_run, tmp_path, field, value):
    run = cnn_run
    data = torch.load(run / "model.pt", weights_only=True)
    assert checkpoint_config(run / "model.pt")["train"]["config"]["bptt"] == "windows"
    data["train"]["config"][field] = value
    torch.save(data, tmp_path / "bad.pt")
    with pytest.raises(ModelError, match=f"train.config.{field}"):
        load_checkpoint(tmp_path / "bad.pt")


def test_train_config_refuses_bad_memory_recipes():
    for bad, match in ((dict(bptt="tbptt"), "bptt must be one of"), (dict(burn_in=8, window=8), "burn_in"),
                       (dict(window_max=4, window=8, bptt="stateful"), "window_max"),
                       (dict(window_max=12), "needs --bptt stateful"), (dict(withhold_rate=1.5), "withhold_rate"),
                       (dict(withhold_region="ring"), "withhold_region must be one of"), (dict(hidden_weight=-1.0), "hidden_weight")):
        with pytest.raises(TrainError, match=match):
            TrainConfig(**bad)


def test_memory_needs_a_recurrent_model(tiny, tmp_path):
    with pytest.raises(TrainError, match="needs a recurrent model"):
        train(TrainConfig(model="cnn", memory="normed", window=2, max_steps=1), tiny, tmp_path / "run")
    assert not (tmp_path / "run").exists()
