import numpy as np
import pandas as pd
import pytest

from dogma_bench.grid import GridSpec
from dogma_bench.labels import BoxRule, TrackRule, frame_boxes, generate_labels, track_boxes
from dogma_bench.geometry import rasterize_box

GRID = GridSpec(100, 100, 0.1)


@pytest.mark.parametrize("yaw_deg", [0.0, 20.0, 45.0, 70.0, 135.0])
def test_rectangles_recover_known_rotated_boxes(yaw_deg):
    mask = np.zeros(GRID.shape, bool)
    x, y, w, l, yaw = 1.3, -0.7, 1.8, 4.4, np.deg2rad(yaw_deg)
    rasterize_box(mask, GRID, x, y, w, l, yaw)
    labels = np.where(mask, 2, 0).astype(np.uint8)
    boxes = frame_boxes(labels, np.where(mask, 0.95, 0.1), GRID, BoxRule(pad_cells=1.0))
    assert len(boxes) == 1
    bx, by, bw, bl, byaw, cells = boxes[0]
    assert abs(bx - x) < GRID.resolution and abs(by - y) < GRID.resolution
    assert abs(bw - w) < 2 * GRID.resolution and abs(bl - l) < 2 * GRID.resolution
    err = (byaw - yaw + np.pi / 2) % np.pi - np.pi / 2
    assert abs(np.rad2deg(err)) < 3.0
    assert cells == mask.sum()


def test_small_regions_and_low_occupancy_are_ignored():
    labels = np.zeros(GRID.shape, np.uint8)
    labels[10, 10] = 2  # one cell
    labels[50:53, 50:53] = 2
    p = np.full(GRID.shape, 0.95)
    p[50:53, 50:53] = 0.5  # the decaying trail of a mover
    assert len(frame_boxes(labels, p, GRID)) == 0


def _moving_detections(frames=30, speed=4.0, dt=0.1, noise=0.0, seed=0):
    rng = np.random.default_rng(seed)
    dets = []
    for t in range(frames):
        x = -6.0 + speed * dt * t
        w = 1.6 + rng.uniform(-0.3, 0.2)  # partly seen: the extent wobbles
        length = 3.8 + rng.uniform(-0.8, 0.4)
        dets.append(np.array([[x + rng.normal(0, noise), 2.0 + rng.normal(0, noise), w, length, 0.0, 40]]))
    return dets


def test_track_refinement_keeps_size_constant_and_follows_the_motion():
    boxes = track_boxes(_moving_detections(noise=0.03), dt=0.1)
    assert boxes["track_id"].nunique() == 1 and len(boxes) == 30
    assert boxes["width"].nunique() == 1 and boxes["length"].nunique() == 1
    mid = boxes[(boxes["frame"] > 5) & (boxes["frame"] < 25)]
    assert mid["vx"].mean() == pytest.approx(4.0, abs=0.3) and abs(mid["vy"].mean()) < 0.3
    assert np.abs(mid["yaw"]).max() < 0.2


def test_a_short_gap_is_joined_and_filled():
    dets = _moving_detections()
    for t in (12, 13, 14):  # hidden behind a parked car
        dets[t] = np.zeros((0, 6))
    boxes = track_boxes(dets, dt=0.1)
    assert boxes["track_id"].nunique() == 1 and set(boxes["frame"]) == set(range(30))


def test_implausible_tracks_are_dropped():
    rng = np.random.default_rng(1)
    jumping = [np.array([[rng.uniform(-9, 9), rng.uniform(-9, 9), 0.5, 0.5, 0.0, 4]]) for _ in range(30)]
    assert len(track_boxes(jumping, dt=0.1)) == 0  # no consistent track
    short = _moving_detections(frames=3)
    assert len(track_boxes(short, dt=0.1)) == 0
    still = [np.array([[1.0, 1.0, 0.5, 0.5, 0.0, 4]]) for _ in range(30)]
    assert len(track_boxes(still, dt=0.1, rule=TrackRule(min_travel=0.8))) == 0
    too_fast = _moving_detections(speed=30.0)
    assert len(track_boxes(too_fast, dt=0.1)) == 0


def test_generate_labels_on_a_synthetic_sequence():
    T = 30
    dogma = np.zeros((T, 7, GRID.rows, GRID.cols), np.float32)
    dogma[:, 1] = 0.8  # free everywhere
    for t in range(T):
        mask = np.zeros(GRID.shape, bool)
        rasterize_box(mask, GRID, -3.0 + 0.2 * t, 1.0, 0.6, 1.8, 0.0)
        dogma[t, 0][mask] = 0.95
        dogma[t, 1][mask] = 0.0
    dogma[:, 0, 80:82, 10:60] = 0.95  # a wall seen throughout
    dogma[:, 1, 80:82, 10:60] = 0.0
    cells, boxes = generate_labels(dogma, GRID, 0.1)
    assert cells.dtype == np.uint8 and cells.shape == (T, GRID.rows, GRID.cols)
    assert (cells[:, 80:82, 10:60] == 1).all()
    assert boxes["track_id"].nunique() == 1
    assert list(boxes.columns) == ["frame", "track_id", "x", "y", "width", "length", "yaw", "vx", "vy"]
    assert boxes["vx"].median() == pytest.approx(2.0, abs=0.3)
    with pytest.raises(ValueError, match="moving ego"):
        generate_labels(dogma, GRID, 0.1, ego_poses=np.column_stack([np.arange(T) * 0.3, np.zeros(T), np.zeros(T)]))
    with pytest.raises(ValueError, match="dogma must be"):
        generate_labels(dogma[:, :3], GRID, 0.1)


def test_track_scores_count_switches_and_fragments():
    from dogma_bench.labels.quality import track_scores

    frames = np.arange(10)
    truth = pd.DataFrame({"sequence": "s", "frame": frames, "track_id": 7, "x": 1.0 + 0.1 * frames, "y": 0.0,
                          "width": 1.0, "length": 2.0, "yaw": 0.0, "visibility": 1.0})
    labels = truth.drop(columns=["visibility"]).assign(track_id=np.where(frames < 5, 1, 2))
    labels = labels[labels["frame"] != 7]  # lost for a frame: a fragmentation
    s = track_scores(labels, truth, 20.0)
    assert (s["truth_tracks"], s["id_switches"], s["fragmentations"]) == (1, 1, 1)
    assert s["mostly_tracked"] == 1.0
