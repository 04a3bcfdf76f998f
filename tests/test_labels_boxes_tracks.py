import numpy as np
import pandas as pd
import pytest

from dogma_bench.grid import GridSpec
from dogma_bench.geometry import rasterize_box
from dogma_bench.labels import BoxRule, TrackRule, frame_boxes, generate_labels, label_tracks

GRID = GridSpec(100, 100, 0.1)


@pytest.mark.parametrize("yaw_deg", [0.0, 20.0, 45.0, 70.0, 135.0])
def test_rectangles_recover_known_rotated_boxes(yaw_deg):
    mask = np.zeros(GRID.shape, bool)
    x, y, w, l, yaw = 1.3, -0.7, 1.8, 4.4, np.deg2rad(yaw_deg)
    rasterize_box(mask, GRID, x, y, w, l, yaw)
    labels = np.where(mask, 2, 0).astype(np.uint8)
    boxes = frame_boxes(labels, np.where(mask, 0.95, 0.1), GRID, BoxRule(blur=0.0))  # an ideal raster: no DOGMa blur
    assert len(boxes) == 1
    bx, by, bw, bl, byaw, cells = boxes[0]
    assert abs(bx - x) < GRID.resolution and abs(by - y) < GRID.resolution
    assert abs(bw - w) < 0.75 * GRID.resolution and abs(bl - l) < 0.75 * GRID.resolution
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
    boxes = label_tracks(_moving_detections(noise=0.03), dt=0.1)
    assert boxes["track_id"].nunique() == 1 and len(boxes) == 30
    assert boxes["width"].nunique() == 1 and boxes["length"].nunique() == 1
    mid = boxes[(boxes["frame"] > 5) & (boxes["frame"] < 25)]
    assert mid["vx"].mean() == pytest.approx(4.0, abs=0.3) and abs(mid["vy"].mean()) < 0.3
    assert np.abs(mid["yaw"]).max() < 0.2


def test_a_short_gap_is_joined_and_filled():
    dets = _moving_detections()
    for t in (12, 13, 14):  # hidden behind a parked car
        dets[t] = np.zeros((0, 6))
    boxes = label_tracks(dets, dt=0.1)
    assert boxes["track_id"].nunique() == 1 and set(boxes["frame"]) == set(range(30))


def test_implausible_tracks_are_dropped():
    rng = np.random.default_rng(1)
    jumping = [np.array([[rng.uniform(-9, 9), rng.uniform(-9, 9), 0.5, 0.5, 0.0, 4]]) for _ in range(30)]
    assert len(label_tracks(jumping, dt=0.1)) == 0  # no consistent track
    short = _moving_detections(frames=3)
    assert len(label_tracks(short, dt=0.1)) == 0
    still = [np.array([[1.0, 1.0, 0.5, 0.5, 0.0, 4]]) for _ in range(30)]
    assert len(label_tracks(still, dt=0.1, rule=TrackRule(min_travel=0.8))) == 0
    too_fast = _moving_detections(speed=30.0)
    assert len(label_tracks(too_fast, dt=0.1)) == 0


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
    assert list(boxes.columns) == ["frame", "track_id", "x", "y", "width", "length", "yaw", "vx", "vy", "occluded"]
    assert boxes["vx"].median() == pytest.approx(2.0, abs=0.3)
    with pytest.raises(ValueError, match="ego_poses must be"):
        generate_labels(dogma, GRID, 0.1, ego_poses=np.zeros((T - 1, 3)))
    with pytest.raises(ValueError, match="dogma must be"):
        generate_labels(dogma[:, :3], GRID, 0.1)


def _passing_scene(T: int, ego_speed: float, dt: float = 0.1):
    """A 0.6 x 1.8 m object crossing at 2 m/s past a wall, seen from an ego driving east at
    ``ego_speed``: the DOGMa in the ego's grid (centred on it, axes east/north) and the poses."""
    dogma = np.zeros((T, 7, GRID.rows, GRID.cols), np.float32)
    dogma[:, 1] = 0.8  # free everywhere
    poses = np.zeros((T, 3))
    for t in range(T):
        ex = ego_speed * dt * t
        poses[t, 0] = 100.0 + ex  # world poses: only the displacement matters
        mask = np.zeros(GRID.shape, bool)
        rasterize_box(mask, GRID, -3.0 + 0.2 * t - ex, 1.0, 0.6, 1.8, 0.0)
        rasterize_box(mask, GRID, 1.03 - ex, -2.53, 0.2, 6.0, 0.0)  # the wall, fixed in the world (off the cell edges)
        dogma[t, 0][mask] = 0.95
        dogma[t, 1][mask] = 0.0
    return dogma, poses


@pytest.mark.parametrize("ego_speed", [1.0, 1.55])
def test_a_moving_ego_labels_a_passing_object_as_a_parked_one(ego_speed):
    T = 30
    still_dogma, still_poses = _passing_scene(T, 0.0)
    moving_dogma, moving_poses = _passing_scene(T, ego_speed)
    from dogma_bench.labels import LabelParams

    ideal = LabelParams(boxes=BoxRule(blur=0.0, near_blur=0.0, far_blur=0.0))  # a raster has no DOGMa blur
    still_cells, still = generate_labels(still_dogma, GRID, 0.1, ego_poses=still_poses, params=ideal)
    cells, moving = generate_labels(moving_dogma, GRID, 0.1, ego_poses=moving_poses, params=ideal)
    assert still["track_id"].nunique() == 1 and moving["track_id"].nunique() == 1
    both = still.merge(moving, on="frame", suffixes=("_s", "_m"))
    assert len(both) >= T - 4
    ex = ego_speed * 0.1 * both["frame"].to_numpy()  # grid frame of the moving ego = world - displacement
    assert np.abs(both["x_m"] + ex - both["x_s"]).max() < GRID.resolution
    assert np.abs(both["y_m"] - both["y_s"]).max() < GRID.resolution
    assert both["width_m"].iloc[0] == pytest.approx(both["width_s"].iloc[0], abs=0.05)
    assert both["length_m"].iloc[0] == pytest.approx(both["length_s"].iloc[0], abs=0.05)
    assert np.abs(both["vx_m"] - both["vx_s"]).median() < 0.1  # over ground, not relative to the ego
    south = slice(0, GRID.rows // 2 - 15)  # the wall lies 2.5 m south, the object 1 m north
    for lab, dogma in ((cells, moving_dogma), (still_cells, still_dogma)):
        wall = dogma[:, 0, south] > 0.9
        # the wall stays static as the ego passes it; frames are placed in the world grid at whole
        # cells, so at 1.55 cells per frame a wall end hops by a cell now and then (16 of 3446 cells)
        assert (lab[:, south][wall] == 1).mean() >= 0.99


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
    assert "motmetrics" in s["library"]


def test_box_quality_per_class_with_bias_and_false_boxes():
    from dogma_bench.labels.quality import box_quality

    def rows(items):
        return pd.DataFrame([dict(zip(("frame", "x", "y", "width", "length", "yaw"), r[:6]), **r[6]) for r in items]).assign(sequence="s")

    truth = rows([(0, 0.0, 0.0, 0.5, 0.5, 0.0, {"cls": "pedestrian", "visibility": 1.0}),
                  (0, 5.0, 0.0, 1.8, 4.4, 0.0, {"cls": "car", "visibility": 1.0}),
                  (0, -5.0, 0.0, 0.5, 0.5, 0.0, {"cls": "pedestrian", "visibility": 0.1}),  # hardly visible
                  (1, 0.5, 0.0, 0.5, 0.5, 0.0, {"cls": "pedestrian", "visibility": 1.0})])
    labels = rows([(0, 0.0, 0.0, 0.6, 0.6, 0.0, {}),  # a pedestrian 0.1 m too large: IoU 0.69
                   (0, 5.0, 0.6, 1.8, 4.4, 0.0, {}),  # a car 0.6 m off across: IoU 0.50
                   (0, -5.0, 0.0, 0.5, 0.5, 0.0, {}),  # on the hidden one: not counted
                   (0, 0.0, 9.0, 0.5, 0.5, 0.0, {}),  # nothing there: a false box
                   (1, 0.5, 0.45, 0.5, 0.5, 0.0, {})])  # beside the pedestrian: IoU 0.05, 0.45 m off
    q = box_quality(labels, truth, 20.0)
    ped, car, o = q["classes"]["pedestrian"], q["classes"]["car"], q["overall"]
    assert (ped["truth_boxes"], car["truth_boxes"], o["truth_boxes"]) == (2, 1, 3)
    assert ped["share"] == pytest.approx(2 / 3)
    assert ped["recall@0.5"] == 0.5 and ped["precision@0.5"] == 0.5  # the box beside it counts as a pedestrian miss
    assert car["recall@0.3"] == 1.0 and car["recall@0.5"] == 1.0 and car["precision@0.5"] == 1.0
    assert o["label_boxes"] == 4 and o["precision@0.5"] == pytest.approx(2 / 4) and o["recall@0.5"] == pytest.approx(2 / 3)
    assert ped["width"]["median"] == pytest.approx(0.1) and ped["pairs"] == 1  # IoU 0.05 is below the association
    assert car["centre_across"]["median"] == pytest.approx(0.6) and car["centre_along"]["median"] == pytest.approx(0.0)
    assert q["false"]["boxes"] == 1 and q["false"]["flicker"] == 1 and o["false_share"] == pytest.approx(1 / 4)


def _rasterised_track(rng, width, length, grid, frames=20, speed=1.5, dt=0.1, noise=0.03):
    """A box moving along its heading, rasterised at the grid's cells each frame, its outline
    jittered by ``noise`` m (the scan's range noise): per frame the rectangle and its cells."""
    from dogma_bench.labels.boxes import region_box

    yaw = rng.uniform(-np.pi, np.pi)
    x0, y0 = rng.uniform(-1.0, 1.0, 2)
    xs, ys = grid.cell_centers()
    dets, regions = [], []
    for t in range(frames):
        mask = np.zeros(grid.shape, bool)
        x, y = x0 + speed * dt * t * np.cos(yaw), y0 + speed * dt * t * np.sin(yaw)
        rasterize_box(mask, grid, x, y, width + rng.normal(0, noise), length + rng.normal(0, noise), yaw)
        pts = np.column_stack([xs[mask], ys[mask]])
        regions.append([pts])
        dets.append(np.array([[*region_box(pts, grid.resolution), len(pts)]]))
    return yaw, dets, regions


@pytest.mark.parametrize("width, length", [(0.44, 0.53), (0.6, 1.7), (1.8, 4.4)], ids=["pedestrian", "cyclist", "car"])
def test_rasterised_boxes_come_back_without_size_bias(width, length):
    grid = GridSpec(80, 80, 0.2)
    rng = np.random.default_rng(7)
    errors = []
    for _ in range(60):
        yaw, dets, regions = _rasterised_track(rng, width, length, grid)
        out = label_tracks(dets, 0.1, regions=regions, resolution=grid.resolution)
        assert out["track_id"].nunique() == 1
        heading = float(np.median((out["yaw"] - yaw + np.pi) % (2 * np.pi) - np.pi))
        assert abs(heading) < 0.1
        errors.append((out["width"].iloc[0] - width, out["length"].iloc[0] - length))
    bias = np.mean(errors, axis=0)
    assert np.abs(bias).max() <= 0.02, f"width / length bias {bias}"


def _face_cells(grid, corners_a, corners_b, xs, ys, half=0.11):
    """Cells whose centre lies within ``half`` m of the segment a-b (one visible face)."""
    d = corners_b - corners_a
    t = np.clip(((xs - corners_a[0]) * d[0] + (ys - corners_a[1]) * d[1]) / (d @ d), 0.0, 1.0)
    return np.hypot(xs - corners_a[0] - t * d[0], ys - corners_a[1] - t * d[1]) <= half


def test_an_l_shaped_car_track_yields_the_full_car_box():
    """A car driving past the rig shows its near side and one end (an L), or only its side (an I):
    the track's box is the whole car, placed so that the visible faces coincide."""
    from dogma_bench.labels.boxes import region_box
    from dogma_bench.metrics import rotated_iou

    grid = GridSpec(120, 120, 0.2)
    xs, ys = grid.cell_centers()
    width, length, y, speed, dt = 1.8, 4.4, 4.0, 5.0, 0.1
    dets, regions, truth = [], [], []
    for t in range(30):
        x = -7.5 + speed * dt * t
        near = np.array([[x - length / 2, y - width / 2], [x + length / 2, y - width / 2]])  # the side facing the rig
        mask = _face_cells(grid, near[0], near[1], xs, ys)
        end_x = x + length / 2 if x < -length / 2 else (x - length / 2 if x > length / 2 else None)
        if end_x is not None:  # the end facing the rig, unless the car is right in front of it
            mask |= _face_cells(grid, np.array([end_x, y - width / 2]), np.array([end_x, y + width / 2]), xs, ys)
        pts = np.column_stack([xs[mask], ys[mask]])
        regions.append([pts])
        dets.append(np.array([[*region_box(pts, grid.resolution), len(pts)]]))
        truth.append((x, y, width, length, 0.0))
    rule = BoxRule()  # faces drawn a cell thick overshoot the outline as the DOGMa's hits do
    out = label_tracks(dets, dt, regions=regions, resolution=grid.resolution, blur=rule.blur, near_blur=rule.near_blur,
                       far_blur=rule.far_blur)
    assert out["track_id"].nunique() == 1 and len(out) == 30
    assert out["width"].iloc[0] == pytest.approx(width, abs=0.25)  # not the one cell of a face
    assert out["length"].iloc[0] == pytest.approx(length, abs=0.25)
    iou = np.diag(rotated_iou(out[["x", "y", "width", "length", "yaw"]].to_numpy(), np.asarray(truth)))
    assert np.median(iou) >= 0.8 and (iou >= 0.6).mean() >= 0.9
    seen_as_i = [d[0, 2] for d, (x, *_) in zip(dets, truth) if abs(x) < length / 2]
    assert max(seen_as_i) < 0.5  # those frames alone give a sliver


def _car_in_pieces(grid, yaw_deg=12.0, frames=40, speed=3.0, dt=0.1, y0=4.0, seed=0):
    """A car (1.8 x 4.4 m) driving at ``yaw_deg`` toward and past a rig at the origin, seen as its
    near side and front end with the corner between them missing (two regions per frame), and
    every third frame only the front end (the side flickers): the pieces a car's cells come in."""
    from dogma_bench.labels.boxes import region_box

    xs, ys = grid.cell_centers()
    width, length, yaw = 1.8, 4.4, np.deg2rad(yaw_deg)
    u, v = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    rng = np.random.default_rng(seed)
    dets, regions, truth = [], [], []
    for t in range(frames):
        c = np.array([-14.0, y0]) + u * speed * dt * t + rng.normal(0.0, 0.02, 2)
        rear_near = c - u * length / 2 - v * width / 2
        front_near, front_far = c + u * length / 2 - v * width / 2, c + u * length / 2 + v * width / 2
        side = _face_cells(grid, rear_near, front_near - u * 0.6, xs, ys)  # the corner's cells missing
        front = _face_cells(grid, front_near + v * 0.1, front_far, xs, ys)
        pieces = [front] if t % 3 == 2 else [side, front]
        pts = [np.column_stack([xs[m], ys[m]]) for m in pieces]
        regions.append(pts)
        dets.append(np.array([[*region_box(p, grid.resolution), len(p)] for p in pts]))
        truth.append((*c, width, length, yaw))
    return dets, regions, truth


def test_the_pieces_of_one_car_make_one_track_with_the_car_box():
    """Tracks that follow pieces of one car (its side and its end, apart by a few cells) are
    joined into one track; its heading comes from the faces, not from the pieces' jumping centres."""
    from dogma_bench.metrics import orientation_error, rotated_iou

    grid = GridSpec(200, 200, 0.2)
    dets, regions, truth = _car_in_pieces(grid)
    rule = BoxRule()
    out = label_tracks(dets, 0.1, regions=regions, resolution=grid.resolution, blur=rule.blur, near_blur=rule.near_blur,
                       far_blur=rule.far_blur)
    assert out["track_id"].nunique() == 1 and len(out) == len(truth)
    assert out["width"].iloc[0] == pytest.approx(1.8, abs=0.25) and out["length"].iloc[0] == pytest.approx(4.4, abs=0.35)
    heading = np.degrees(np.abs(orientation_error(out["yaw"].to_numpy(), np.asarray(truth)[:, 4])))
    assert np.median(heading) < 2.0 and heading.max() < 6.0
    iou = np.diag(rotated_iou(out[["x", "y", "width", "length", "yaw"]].to_numpy(), np.asarray(truth)))
    assert np.median(iou) >= 0.75
    apart = label_tracks(dets, 0.1, TrackRule(piece_distance=0.1), regions=regions, resolution=grid.resolution,
                         blur=rule.blur, near_blur=rule.near_blur, far_blur=rule.far_blur)
    assert apart["track_id"].nunique() == 2  # what the association alone makes of them


def test_pedestrians_walking_side_by_side_stay_two_tracks():
    """Pieces are joined only where one of them spans a car's size: two pedestrians 0.3 m apart
    walking together are two objects."""
    grid = GridSpec(200, 200, 0.2)
    xs, ys = grid.cell_centers()
    dets, regions = [], []
    from dogma_bench.labels.boxes import region_box

    for t in range(30):
        x = -3.0 + 1.4 * 0.1 * t
        pts = []
        for y in (1.0, 1.75):  # 0.45 m bodies, a 0.3 m gap
            m = (np.abs(xs - x) <= 0.2) & (np.abs(ys - y) <= 0.22)
            pts.append(np.column_stack([xs[m], ys[m]]))
        regions.append(pts)
        dets.append(np.array([[*region_box(p, grid.resolution), len(p)] for p in pts]))
    out = label_tracks(dets, 0.1, regions=regions, resolution=grid.resolution)
    assert out["track_id"].nunique() == 2


def test_a_track_whose_filter_velocity_never_settles_is_dropped():
    """With the regions' filter velocity variances given (a moving ego), a track whose median
    exceeds TrackRule.max_velocity_variance is dropped, the others are kept."""
    dets = _moving_detections()
    other = _moving_detections(seed=1)
    both = [np.vstack([a, b + [0.0, 5.0, 0, 0, 0, 0]]) for a, b in zip(dets, other)]
    regions = [[np.array([[r[0] + dx, r[1] + dy] for dx in (-0.2, 0, 0.2) for dy in (-0.1, 0.1)]) for r in f] for f in both]
    settled, unsettled = 0.2, TrackRule().max_velocity_variance + 1.0
    variance = [np.array([settled, unsettled]) for _ in both]
    kept = label_tracks(both, 0.1, regions=regions, variance=variance)
    assert kept["track_id"].nunique() == 1 and kept["y"].median() < 2.5
    assert label_tracks(both, 0.1, regions=regions)["track_id"].nunique() == 2


def test_a_cars_heading_turns_onto_the_sides_of_its_l():
    """An L of faces (a car's side and end) at 12 degrees, started from a heading 15 degrees off:
    the closeness search lands on the L's sides, where a minimum-area rectangle around a thin L
    can lie along its diagonal."""
    from dogma_bench.labels.tracks import _face_heading

    grid = GridSpec(200, 200, 0.2)
    xs, ys = grid.cell_centers()
    yaw = np.deg2rad(12.0)
    u, v = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
    corner = np.array([1.0, 2.0])
    mask = _face_cells(grid, corner, corner + 4.4 * u, xs, ys) | _face_cells(grid, corner, corner + 1.8 * v, xs, ys)
    pts = np.column_stack([xs[mask], ys[mask]])
    for start in (-3.0, 27.0):
        found = np.rad2deg(_face_heading(pts, np.deg2rad(start), TrackRule()))
        assert abs((found - 12.0 + 45.0) % 90.0 - 45.0) < 1.5
