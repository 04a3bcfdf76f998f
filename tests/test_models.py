"""Models: shapes per preset, state carried across calls, registry and plugins, the loss, decode."""

import math
import sys
import textwrap

import numpy as np
import pytest
import torch

from dogma_bench.anchors import default_anchors
from dogma_bench.grid import GridSpec
from dogma_bench.models import (
    HEADS,
    GridModel,
    ModelError,
    ModelOutput,
    available_models,
    check_output,
    create_model,
    model_class,
    run_model,
)
from dogma_bench.models.blocks import ConvLSTMCell
from dogma_bench.models.decode import DecodeParams, decode_frame
from dogma_bench.models.loss import LossWeights, grid_loss
from dogma_bench.targets import encode


@pytest.mark.parametrize("name", ["cnn", "convlstm"])
@pytest.mark.parametrize("preset,size", [("tiny", 64), ("small", 192), ("tiny", 50)])
def test_output_shapes(name, preset, size):
    model = create_model(name, preset).eval()
    x = torch.rand(1, 2, 7, size, size + 3)
    with torch.no_grad():
        out, _ = run_model(model, x)
    for head, k in HEADS.items():
        assert tuple(getattr(out, head).shape) == (1, 2, k, size, size + 3)
    assert float(out.iou.min()) >= 0 and float(out.iou.max()) <= 1
    assert float(out.static.min()) >= 0 and float(out.static.max()) <= 1


@pytest.mark.parametrize("name", ["cnn", "convlstm"])
def test_paper_preset_shapes_on_meta_device(name):
    with torch.device("meta"):
        model = create_model(name, "paper")
        out, state = model(torch.empty(1, 2, 7, 901, 901))
    assert tuple(out.iou.shape) == (1, 2, 120, 901, 901)
    assert tuple(out.dori.shape) == (1, 2, 12, 901, 901)
    if name == "convlstm":
        h, c = state
        assert tuple(h.shape) == (1, 512, 26, 26)  # docs/models.md: 5x5 ConvLSTM, 512 channels at 26 x 26
        assert model.lstm.gates.kernel_size == (5, 5)
    else:
        assert state is None


def test_paper_encoder_resolutions():
    model = create_model("cnn", "paper")
    sizes = [901]
    with torch.device("meta"):
        h = model.stem(torch.empty(1, 7, 901, 901))
        for stage in model.encoder:
            h = stage(h)
            sizes.append(h.shape[-1])
    assert sizes == [901, 301, 101, 51, 26]


def test_masses_only_variant():
    model = create_model("convlstm", "tiny", in_channels=2).eval()
    out, _ = run_model(model, torch.rand(1, 3, 2, 64, 64))
    assert tuple(out.static.shape) == (1, 3, 1, 64, 64)


def test_state_carried_across_calls_equals_one_window():
    torch.manual_seed(0)
    model = create_model("convlstm", "tiny").eval()
    x = torch.rand(1, 7, 7, 64, 64)
    with torch.no_grad():
        whole, _ = model(x)
        parts, state = [], None
        for a, b in ((0, 1), (1, 4), (4, 7)):  # frame by frame, then in chunks
            out, state = model(x[:, a:b], state)
            parts.append(out)
    for head in HEADS:
        joined = torch.cat([getattr(p, head) for p in parts], dim=1)
        # float32 convolutions pick their kernels by input shape (oneDNN), so chunks of 1, 3 and 3 frames
        # and the whole window agree to rounding only: 1.07e-6 apart on an AMD EPYC
        torch.testing.assert_close(joined, getattr(whole, head), rtol=0, atol=1e-5)
    # and memory matters: the last frame alone differs from the last frame after the others
    with torch.no_grad():
        alone, _ = model(x[:, 6:7])
    assert (alone.iou - whole.iou[:, 6:7]).abs().max() > 1e-4


def test_convlstm_cell_forget_bias_and_state():
    cell = ConvLSTMCell(4, 6, 3)
    assert torch.all(cell.gates.bias[6:12] == 1.0) and torch.all(cell.gates.bias[:6] == 0.0)
    x = torch.rand(2, 4, 5, 5)
    h, (h2, c) = cell(x)
    assert h.shape == (2, 6, 5, 5) and torch.equal(h, h2)
    h3, _ = cell(x, (h, c))
    assert not torch.allclose(h3, h)


def test_registry_names_and_classes():
    assert {"cnn", "convlstm"} <= set(available_models())
    assert model_class("convlstm").__name__ == "ConvLstmModel"
    assert model_class("dogma_bench.models.cnn:CnnModel") is model_class("cnn")
    with pytest.raises(ModelError, match="unknown model 'nope'"):
        model_class("nope")
    with pytest.raises(ModelError, match="cannot import module"):
        model_class("no_such_pkg.mod:Thing")
    with pytest.raises(ModelError, match="has no attribute"):
        model_class("dogma_bench.models.cnn:Missing")
    with pytest.raises(ModelError, match="not a dogma_bench.models.GridModel"):
        model_class("collections:OrderedDict")
    with pytest.raises(ModelError, match="cannot be built"):
        create_model("cnn", preset="huge")


PLUGIN = """
import torch
from dogma_bench.models import GridModel, ModelOutput

class Constant(GridModel):
    '''Predicts nothing anywhere.'''
    def __init__(self, preset="small", in_channels=7, iou_channels=120):
        super().__init__(preset=preset, in_channels=in_channels, iou_channels=iou_channels)
        self.bias = torch.nn.Parameter(torch.zeros(1))
        self.iou_channels = iou_channels

    def forward(self, x, state=None):
        B, T, _, r, c = x.shape
        z = lambda k: self.bias + torch.zeros(B, T, k, r, c)
        return ModelOutput(static=z(1), iou=z(self.iou_channels), dw=z(10), dl=z(10), dori=z(12)), state
"""


@pytest.fixture()
def plugin(tmp_path, monkeypatch):
    pkg = tmp_path / "myplugin"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(textwrap.dedent(PLUGIN))
    dist = tmp_path / "myplugin-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: myplugin\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[dogma_bench.models]\nconstant = myplugin:Constant\nbroken = myplugin:Nope\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "myplugin"
    sys.modules.pop("myplugin", None)


def test_plugin_by_module_path_and_entry_point(plugin):
    x = torch.rand(1, 2, 7, 16, 16)
    for name in ("myplugin:Constant", "constant"):
        model = create_model(name, "tiny")
        out, _ = run_model(model, x)
        assert out.iou.shape == (1, 2, 120, 16, 16)
    assert "constant" in available_models()
    with pytest.raises(ModelError, match="entry point failed to load"):
        model_class("broken")


def test_plugin_with_wrong_head_shape_is_named(plugin):
    model = create_model("myplugin:Constant", "tiny", iou_channels=100)
    with pytest.raises(ModelError, match=r"head 'iou' has shape \(1, 2, 100, 16, 16\), expected \(1, 2, 120, 16, 16\)"):
        run_model(model, torch.rand(1, 2, 7, 16, 16))


def _output(B, T, r, c, fill):
    return ModelOutput(static=torch.full((B, T, 1, r, c), fill), iou=torch.full((B, T, 120, r, c), fill),
                       dw=torch.full((B, T, 10, r, c), fill), dl=torch.full((B, T, 10, r, c), fill),
                       dori=torch.full((B, T, 12, r, c), fill))


def _targets(B, T, r, c):
    t = {"static": torch.zeros(B, T, r, c), "iou": torch.zeros(B, T, 120, r, c), "dw": torch.zeros(B, T, 10, r, c),
         "dl": torch.zeros(B, T, 10, r, c), "dori": torch.zeros(B, T, 12, r, c), "a_max": torch.zeros(B, T, r, c)}
    return t


def test_loss_hand_computed_background():
    # 2x3 cells, every output 0.5, every target 0: per frame
    # L_s = 0.5/2 * 6 * 0.25; L_iou = 1/2 * 6*120 * 0.25; L_dw = 0.01/2 * 6*10*0.25; ...
    out, tg = _output(1, 1, 2, 3, 0.5), _targets(1, 1, 2, 3)
    total, parts = grid_loss(out, tg)
    expected = {"static": 0.25 * 6 * 0.25, "iou": 0.5 * 720 * 0.25, "dw": 0.005 * 60 * 0.25,
                "dl": 0.025 * 60 * 0.25, "dori": 0.125 * 72 * 0.25}
    for k, v in expected.items():
        assert parts[k] == pytest.approx(v, rel=1e-6)
    assert float(total) == pytest.approx(sum(expected.values()), rel=1e-6)


def test_loss_foreground_weighting_and_frame_mean():
    out, tg = _output(1, 2, 1, 1, 0.0), _targets(1, 2, 1, 1)
    tg["a_max"][0, 0, 0, 0] = 0.5
    tg["iou"][0, 0, :, 0, 0] = 0.5  # frame 0: one object cell with A = 0.5
    tg["dw"][0, 0, :, 0, 0] = 0.2
    w = LossWeights()
    _, parts = grid_loss(out, tg, w)
    iou_weight = 1 + 400 * 0.5 ** 4  # f = 4 for the IoU term
    off_weight = 1 + 400 * 0.5  # f = 1 for the offsets
    assert parts["iou"] == pytest.approx(1.0 / 2 * iou_weight * 120 * 0.25 / 2, rel=1e-6)  # mean over 2 frames
    assert parts["dw"] == pytest.approx(0.01 / 2 * off_weight * 10 * 0.04 / 2, rel=1e-6)
    assert parts["static"] == 0.0 and parts["dori"] == 0.0


def test_loss_weights_validated():
    with pytest.raises(ValueError, match="loss weight iou"):
        LossWeights(iou=-1.0)
    with pytest.raises(ValueError, match="missing"):
        grid_loss(_output(1, 1, 2, 2, 0.0), {"static": torch.zeros(1, 1, 2, 2)})


def test_decode_recovers_a_box_from_perfect_outputs():
    grid = GridSpec(64, 64, 0.3)
    anchors = default_anchors()
    box = np.array([[2.0, -1.5, 1.8, 4.3, math.radians(20.0)]])
    t = encode(box, grid, anchors)
    frame = {"static": np.zeros((64, 64), np.float32), **{k: t[k] for k in ("iou", "dw", "dl", "dori")}}
    # every cell proposes a box at its own centre, scored by its IoU with the object: the best cell
    # wins and NMS removes the cells whose boxes overlap it (the ones scored at least 0.5 here)
    boxes, dyn = decode_frame(frame, grid, anchors, DecodeParams(score_threshold=0.5))
    assert len(boxes) == 1
    x, y, w, length, yaw, score = boxes[0]
    assert w == pytest.approx(1.8, abs=1e-5) and length == pytest.approx(4.3, abs=1e-5)
    assert math.degrees(yaw) == pytest.approx(20.0, abs=1e-3)
    assert math.hypot(x - 2.0, y + 1.5) <= 0.3  # the best cell's centre, within a cell
    assert dyn.shape == (64, 64) and np.array_equal(dyn, 1.0 - frame["static"])  # 1 - static, the paper's segmentation
    # with the optional centre head, the box sits on the object's centre, not on its cell's
    boxes, _ = decode_frame({**frame, "centre": t["centre"]}, grid, anchors, DecodeParams(score_threshold=0.5))
    assert len(boxes) == 1 and boxes[0, 0] == pytest.approx(2.0, abs=1e-5) and boxes[0, 1] == pytest.approx(-1.5, abs=1e-5)


def test_decoding_keeps_the_torch_thread_count():
    # numba's OpenMP layer used to reset the OpenMP thread count that torch shares: `predict
    # --threads 1` then ran the network on every core from the second chunk on (and its boxes
    # differed in the 6th digit from a one-thread run). Run in a fresh process, as predict is.
    import subprocess

    code = textwrap.dedent("""
        import numpy as np, torch
        from dogma_bench.anchors import default_anchors
        from dogma_bench.grid import GridSpec
        from dogma_bench.models.decode import DecodeParams, decode_frame
        torch.set_num_threads(1)
        torch.nn.functional.conv2d(torch.ones(1, 2, 32, 32), torch.ones(3, 2, 3, 3))
        rng = np.random.default_rng(0)
        frame = {"static": np.zeros((64, 64), np.float32), "iou": rng.uniform(0, 1, (120, 64, 64)).astype(np.float32),
                 "dw": np.zeros((10, 64, 64), np.float32), "dl": np.zeros((10, 64, 64), np.float32),
                 "dori": np.zeros((12, 64, 64), np.float32)}
        decode_frame(frame, GridSpec(64, 64, 0.3), default_anchors(), DecodeParams())
        print(torch.get_num_threads())
    """)
    env = {k: v for k, v in __import__("os").environ.items() if k != "NUMBA_THREADING_LAYER"}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split()[-1] == "1"


def test_decode_params_validated():
    with pytest.raises(ValueError, match="nms_iou"):
        DecodeParams(nms_iou=0.0)


def test_model_is_a_grid_model():
    assert issubclass(model_class("cnn"), GridModel)
    model = create_model("convlstm", "tiny", dropout=0.2)
    assert model.config() == {"preset": "tiny", "in_channels": 7,
                              "options": {"dropout": 0.2, "lstm_channels": 48, "lstm_kernel": 3}}


def test_box_voting_moves_the_centre_between_cells():
    grid = GridSpec(64, 64, 0.3)
    anchors = default_anchors()
    box = np.array([[1.07, -2.31, 1.8, 4.3, math.radians(5.0)]])  # off the cell centres
    t = encode(box, grid, anchors)
    frame = {"static": np.zeros((64, 64), np.float32), **{k: t[k] for k in ("iou", "dw", "dl", "dori")}}
    errors = {}
    for vote in (False, True):
        boxes, _ = decode_frame(frame, grid, anchors, DecodeParams(score_threshold=0.5, vote=vote))
        errors[vote] = math.hypot(boxes[0, 0] - 1.07, boxes[0, 1] + 2.31)
    assert errors[True] < 0.5 * errors[False] and errors[True] < 0.06


def _perfect(grid, anchors, boxes):
    """Outputs equal to the targets of ``boxes`` (one frame), with the targets as a batch."""
    t = encode(boxes, grid, anchors)
    tg = {k: torch.from_numpy(v)[None, None] for k, v in t.items()}
    tg["static"] = torch.zeros(1, 1, grid.rows, grid.cols)
    tg["dynamic"] = (tg["a_max"] > 0).float()
    out = ModelOutput(static=torch.full((1, 1, 1, grid.rows, grid.cols), 0.5), iou=tg["iou"].clone(), dw=tg["dw"].clone(),
                      dl=tg["dl"].clone(), dori=tg["dori"].clone(), centre=tg["centre"].clone())
    return out, tg


def test_balanced_loss_is_zero_for_perfect_offsets_and_each_term_a_mean():
    from dogma_bench.models.loss import BalancedLoss, balanced_loss

    anchors = default_anchors()
    box = np.array([[1.0, 0.5, 0.6, 0.5, 0.3], [-2.0, -1.0, 1.8, 4.4, -1.2]])
    out, tg = _perfect(GridSpec(48, 48, 0.2), anchors, box)
    _, parts = balanced_loss(out, tg)
    assert parts["size"] == 0.0 and parts["heading"] == pytest.approx(0.0, abs=1e-6) and parts["centre"] == 0.0
    # a wrong size offset on an anchor shape that overlaps no object and is no cell's best is not trained
    far = int(np.argmin(anchors.shapes.prod(axis=1)))  # the smallest shape: no IoU >= 0.3 with the car
    car_cells = torch.from_numpy(encode(box[1:], GridSpec(48, 48, 0.2), anchors)["a_max"] > 0)
    assert bool(car_cells.any())
    out.dw[0, 0, far][car_cells] += 5.0
    best_shapes = set((tg["iou"][0, 0][:, car_cells].argmax(dim=0) // len(anchors.orientations)).tolist())
    if far not in best_shapes:
        _, moved = balanced_loss(out, tg)
        assert moved["size"] == 0.0
    # a grid four times larger, the same objects: the object terms do not change (means, not sums)
    out2, tg2 = _perfect(GridSpec(96, 96, 0.2), anchors, box)
    out2.centre += 0.1
    out.centre += 0.1
    out.dw[0, 0, far][car_cells] -= 5.0
    assert balanced_loss(out, tg)[1]["centre"] == pytest.approx(balanced_loss(out2, tg2)[1]["centre"], rel=1e-5)


def test_balanced_loss_of_a_batch_is_the_mean_of_its_windows():
    from dogma_bench.models.loss import balanced_loss

    anchors = default_anchors()
    grid = GridSpec(32, 32, 0.2)
    a_out, a_tg = _perfect(grid, anchors, np.array([[0.5, 0.5, 0.6, 0.5, 0.3]]))
    b_out, b_tg = _perfect(grid, anchors, np.array([[-1.0, 1.0, 0.7, 1.8, 1.0], [1.5, -1.5, 0.5, 0.5, 0.0]]))
    a_out.centre += 0.05
    b_out.iou *= 0.5
    both = ModelOutput(**{k: torch.cat([getattr(a_out, k), getattr(b_out, k)]) for k in a_out.heads()})
    tg = {k: torch.cat([a_tg[k], b_tg[k]]) for k in a_tg}
    total = balanced_loss(both, tg)[0]
    assert float(total) == pytest.approx((float(balanced_loss(a_out, a_tg)[0]) + float(balanced_loss(b_out, b_tg)[0])) / 2, rel=1e-6)


def test_balanced_loss_needs_its_targets():
    from dogma_bench.models.loss import BalancedLoss, balanced_loss

    with pytest.raises(ValueError, match="missing dynamic, centre, care"):
        balanced_loss(_output(1, 1, 2, 2, 0.5), _targets(1, 1, 2, 2))
    with pytest.raises(ValueError, match="loss weight hard_ratio"):
        BalancedLoss(hard_ratio=-1.0)


def test_optional_centre_head_shape_is_checked():
    x = torch.rand(1, 2, 7, 16, 16)
    out = _output(1, 2, 16, 16, 0.5)
    out.centre = torch.zeros(1, 2, 3, 16, 16)
    with pytest.raises(ModelError, match=r"optional head 'centre' is \(1, 2, 3, 16, 16\)"):
        check_output(out, x)
    out.centre = torch.zeros(1, 2, 2, 16, 16)
    assert check_output(out, x) is out and "centre" in out.heads()
    assert "centre" not in _output(1, 2, 16, 16, 0.5).heads()


def test_log_size_heads_give_relative_offsets():
    model = create_model("cnn", "tiny", dropout=0.0, log_sizes=True, centre_offsets=True)
    out, _ = run_model(model, torch.rand(1, 1, 7, 32, 32))
    assert out.centre.shape == (1, 1, 2, 32, 32) and float(out.dw.min()) > -1.0
    assert model.config()["options"] == {"dropout": 0.0, "centre_offsets": True, "log_sizes": True}
    assert create_model("cnn", "tiny").config()["options"] == {"dropout": 0.1}  # the paper's network as it was
