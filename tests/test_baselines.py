"""Regression: the shipped baselines on the first sequence of benchmark-small, to many digits.

The sequence is rebuilt bit for bit (its digest is pinned in test_benchmark_recipe.py); both
checkpoints run over its first 30 frames online. The pinned figures change whenever a
checkpoint, the network code, the decoding or torch's CPU kernels change; each change must be
explained here (and the model cards' scores remeasured).

History:
- first release of the shipped checkpoints (baselines/*/MODEL_CARD.md); NMS at IoU 0.1 with box
  voting; the dynamic score is the iou head's best value.
- benchmark-small v2 (issue 14): the sequence's labels changed (footprint extents, face placement),
  so the AP against them moved (cnn 0.0704 -> 0.0126, convlstm 0.2214 -> 0.0390: the checkpoints
  learned the v1 labels' larger, sensor-side boxes); boxes, scores and dynamic probabilities are
  unchanged (same DOGMa, same checkpoints).
- issue 15: both checkpoints retrained on v2 (balanced loss, tuned decoding stored in the
  checkpoint, the dynamic score is 1 - static); pinned on the AVX2 build of the sequence (AMD EPYC).
  The tolerances allow for the other CPU family's build, whose DOGMa differs in the last bits.
- issue 15, second runs: both checkpoints trained on from the first (lr 3e-4, fresh cosine; cnn
  3 600 steps, convlstm 3 200) and re-tuned (cnn NMS IoU 0.05 -> 0.2, convlstm 0.3 -> 0.05); the
  AP against this sequence's labels rose (cnn 0.031 -> 0.144, convlstm 0.024 -> 0.188; convlstm is
  the run's step of best val AP, 1 500 of 3 200).
- benchmark-small v3 (issue 26): the sequence itself changed (CPU-independent arithmetic, occluders,
  groups, 36 pedestrians and 9 cars, labels version 3), the checkpoints did not: more boxes
  (cnn 333 -> 395, convlstm 271 -> 308) and a lower AP against the new labels (cnn 0.144 -> 0.079,
  convlstm 0.188 -> 0.031) on a crowded, occluded first sequence.
- issue 27: all three retrained on v3 from those checkpoints (cnn 3 000 steps of windows; convlstm
  with the multiscale memory, stateful BPTT, input withholding and the occluded labels as
  positives, its best val step 1 500) and re-tuned (NMS IoU 0.3 for both): more, lower boxes
  (cnn 395 -> 599, convlstm 308 -> 631), AP against this sequence's labels cnn 0.079 -> 0.069,
  convlstm 0.031 -> 0.100.
- issue 27, the convlstm run finished (two more sittings, steps 4 180 -> 6 000; shipped its best val
  step, 5 500) and re-tuned (NMS IoU 0.3, no box voting, gate 0.407): fewer boxes (631 -> 542), AP
  against this sequence's labels 0.100 -> 0.066 (on the test split against the truth 0.181 -> 0.237).
"""

import pytest

from dogma_bench.baselines import BASELINES, SHIPPED, baseline_checkpoint
from dogma_bench.evaluate.scoring import score_detections
from dogma_bench.models import load_checkpoint
from dogma_bench.models.checkpoint import checkpoint_config, file_sha256
from dogma_bench.models.predict import predict_split
from dogma_bench.pipeline import build_store
from dogma_bench.store import open_store
from tests.conftest import DATASETS

FRAMES = 30
# per baseline: boxes, sum of scores, mean dynamic probability, AP against the labels
PINNED = {
    "cnn": (599, 261.46451937407255, 0.9575502872467041, 0.06926907682994053),
    "convlstm": (542, 246.13848098367453, 0.9514889121055603, 0.066451318505024),
}


@pytest.fixture(scope="module")
def first_sequence(tmp_path_factory):
    path = tmp_path_factory.mktemp("baselines") / "b.zarr"
    build_store(DATASETS / "benchmark-small.toml", path, sequences=1, workers=1, progress=False)
    return open_store(path)


def _run(store, name):
    model, config = load_checkpoint(baseline_checkpoint(name))
    seq = store.sequences[0]
    split = [s for s, members in store.splits.items() if seq in members][0]
    boxes, dynamic, _ = predict_split(model, config, store, split, frames=FRAMES)
    labels = store.label_boxes(seq)
    labels = labels[labels["frame"] < FRAMES].assign(sequence=seq)
    ap = score_detections(boxes, labels, grid_half_extent=store.grid.width / 2)["ap"]
    return len(boxes), float(boxes["score"].sum()), float(dynamic[seq].mean()), float(ap)


def test_every_baseline_is_pinned():
    assert set(PINNED) == set(BASELINES)  # a new baseline needs its pin above
    assert all(len(pin) == 4 and all(isinstance(v, (int, float)) for v in pin) for pin in PINNED.values())


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoint_is_complete(name):
    from dogma_bench.store.versions import find_version

    data = checkpoint_config(baseline_checkpoint(name))
    assert data["model"] == name.split("-")[0] and data["grid"] == {"rows": 192, "cols": 192, "resolution": 0.2}
    # trained on a published benchmark-small (v3 for cnn, convlstm and convlstm-truth; the paper-loss variant on
    # v2's AVX2 build), with the recipe its card gives
    trained_on = find_version(data["data_fingerprint"])
    assert trained_on is not None and trained_on.name == "benchmark-small"
    run = data["train"]["config"]
    assert run["supervision"] == ("truth" if name == "convlstm-truth" else "labels")
    assert run["loss"] == ("paper" if name == "convlstm-paper-loss" else "balanced")
    assert set(data["decode"]) == {"score_threshold", "nms_iou", "max_candidates", "vote"}  # tuned on val
    if name in ("convlstm", "convlstm-truth"):  # the v3 recipe: a memory the heads read, trained as it runs
        assert data["config"]["options"]["memory"] == "multiscale" and run["bptt"] == "stateful"
    assert len(file_sha256(baseline_checkpoint(name))) == 64


@pytest.mark.slow
@pytest.mark.parametrize("name", BASELINES)
def test_shipped_baseline_scores_are_reproduced(first_sequence, name):
    count, score_sum, dyn_mean, ap = _run(first_sequence, name)
    want = PINNED[name]
    # CPU float kernels may differ in the last bits across processors: tolerances, not equality
    assert count == pytest.approx(want[0], rel=0.03)
    assert score_sum == pytest.approx(want[1], rel=0.03)
    assert dyn_mean == pytest.approx(want[2], rel=1e-3)
    assert ap == pytest.approx(want[3], abs=0.01)
