"""Rerun recordings of one store sequence: DOGMa, labels, truth, scans and predictions.

Everything spatial is logged in the **pixel coordinates of the north-up P_O image** under
``grid/``: ``u = x / resolution + cols / 2`` (column, grows east) and
``v = rows / 2 - y / resolution`` (image row, grows south). Cell ``(r, c)`` has its centre at
``(c + 0.5, rows - r - 0.5)``, which is the centre of image pixel ``(rows - 1 - r, c)``, so boxes,
arrows, points and images line up in one 2D view. A direction ``(dx, dy)`` in metres becomes
``(dx, -dy) / resolution`` pixels. The full list of entity paths is in ``docs/viewer.md``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from dogma_bench.atomic import replacing
from dogma_bench.conventions import occupancy_probability
from dogma_bench.errors import DogmaBenchError
from dogma_bench.grid import GridSpec
from dogma_bench.store.format import CLASS_NAMES

__all__ = [
    "ViewError", "LogSummary", "log_sequence", "write_recording", "write_recording_with_summary", "spawn_recording", "parse_frames",
    "to_pixels", "box_strips", "blueprint", "ARROW_STRIDE", "ARROW_SECONDS", "SCAN_LAYER",
    "log_static", "log_occupancy", "log_channels", "log_segmentation", "log_velocity", "log_ego", "log_truth", "log_labels",
    "log_predictions", "log_predicted_dynamic", "log_scans",
]

ARROW_STRIDE = 2  # velocity arrows at every k-th row and column of the grid
ARROW_SECONDS = 0.5  # an arrow is the distance travelled in this many seconds
SCAN_LAYER = 0  # the one layer of each scanner that is logged (2D ray casting: layers differ by noise only)
NAIVE_SPEED = 1.0  # without labels, arrows where speed > this (m/s) and m_occ > 0.5

CLASS_COLORS = {"pedestrian": (214, 39, 40), "cyclist": (255, 127, 14), "car": (31, 119, 180)}
LABEL_COLOR = (44, 160, 44)
OCCLUDED_LABEL_COLOR = (44, 160, 44, 110)  # label boxes carried through an occlusion: faded (Rerun draws no dashes)
PREDICTION_COLOR = (227, 119, 194)
EGO_COLOR = (230, 230, 230)
SENSOR_COLORS = [(148, 103, 189), (23, 190, 207), (188, 189, 34), (227, 119, 194), (140, 86, 75), (44, 160, 44), (127, 127, 127)]
SEGMENTATION = [(0, "free/unknown", (0, 0, 0, 0)), (1, "static", (120, 120, 255, 255)), (2, "dynamic", (255, 60, 0, 255))]
DYNAMIC_RGB = (255, 0, 160)  # predicted dynamic overlay: this colour, alpha = 220 * probability


class ViewError(DogmaBenchError):
    """Bad input to ``dogma-bench view``: store, sequence, predictions, frames or output path."""


@dataclass
class LogSummary:
    """What :func:`log_sequence` logged."""

    sequence: str
    frames: range
    entities: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    seconds: float = 0.0


# ----------------------------------------------------------------------------- geometry

def to_pixels(xy, grid: GridSpec) -> np.ndarray:
    """Grid-frame metres ``[..., 2]`` (east, north) to north-up image pixels ``[..., 2]`` (u, v)."""
    xy = np.asarray(xy, dtype=np.float64)
    u = xy[..., 0] / grid.resolution + grid.cols / 2.0
    v = grid.rows / 2.0 - xy[..., 1] / grid.resolution
    return np.stack([u, v], axis=-1)


def box_strips(boxes, grid: GridSpec) -> np.ndarray:
    """Closed outlines ``[n, 5, 2]`` in image pixels of boxes ``[n, 5]`` = ``(x, y, width, length, yaw)``.

    Corners in the order front-right, front-left, rear-left, rear-right (counter-clockwise in
    metres, as :func:`dogma_bench.geometry.box_corners`), then the first again.
    """
    from dogma_bench.geometry import box_corners

    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    corners = box_corners(b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4])  # [n, 4, 2] metres
    closed = np.concatenate([corners, corners[:, :1]], axis=1)
    return to_pixels(closed, grid)


def _speed_colors(speed: np.ndarray) -> np.ndarray:
    from matplotlib import colormaps

    return (colormaps["plasma"](np.clip(speed / 8.0, 0, 1))[:, :3] * 255).astype(np.uint8)


# ----------------------------------------------------------------------------- inputs

def parse_frames(frames, total: int) -> range:
    """``None``, ``"A:B"`` (either end may be left out; B exclusive), a slice, ``(a, b)`` or a range."""
    if frames is None:
        return range(total)
    if isinstance(frames, range):
        start, stop = frames.start, frames.stop
    elif isinstance(frames, slice):
        start, stop = frames.start, frames.stop
    elif isinstance(frames, str):
        text = frames.strip()
        if text.count(":") != 1:
            raise ViewError(f"--frames {frames!r} is not A:B (first frame, one past the last; e.g. 0:50)")
        a, b = text.split(":")
        try:
            start = int(a) if a.strip() else None
            stop = int(b) if b.strip() else None
        except ValueError:
            raise ViewError(f"--frames {frames!r} is not A:B with whole numbers (e.g. 10:40)") from None
    else:
        start, stop = frames
    start = 0 if start is None else int(start)
    stop = total if stop is None else int(stop)
    if not (0 <= start < stop <= total):
        raise ViewError(f"frames {start}:{stop} are outside the sequence, which has frames 0:{total} (0..{total - 1})")
    return range(start, stop)


def _open_store(store):
    from dogma_bench.store import open_store
    from dogma_bench.store.read import Store

    return store if isinstance(store, Store) else open_store(store)


def _check_sequence(store, sequence: str) -> None:
    ids = store.sequences
    if sequence not in ids:
        shown = ", ".join(ids[:5]) + (f", ... ({len(ids)} in all)" if len(ids) > 5 else "")
        raise ViewError(f"sequence {sequence!r} is not in store {store.path!r}; it has {shown or 'no sequences'}")
    if not store.is_complete(sequence):
        raise ViewError(f"sequence {sequence!r} of {store.path!r} is half-written (no completion marker); finish the build first")


def _open_predictions(predictions, store, sequence: str):
    from dogma_bench.evaluate.predictions import PredictionSet, read_predictions

    if predictions is None:
        return None
    pred = predictions if isinstance(predictions, PredictionSet) else read_predictions(predictions)
    theirs, ours = pred.meta["data_fingerprint"], store.fingerprint
    if ours is None or theirs != ours:
        raise ViewError(
            f"predictions {pred.path!r} were made on another data set (data_fingerprint {theirs[:12]}…, "
            f"store {store.path!r} has {(ours or 'none')[:12]}…); refusing to draw them over it"
        )
    if sequence not in pred.sequences:
        shown = ", ".join(pred.sequences[:5]) + (", ..." if len(pred.sequences) > 5 else "")
        raise ViewError(f"predictions {pred.path!r} ({pred.meta['split']} split) hold no sequence {sequence!r}; they cover {shown or 'none'}")
    shape = tuple(pred.group["dynamic"][sequence].shape)
    if shape != (store.frames(sequence), *store.grid.shape):
        raise ViewError(f"predictions dynamic/{sequence} has shape {shape}; the store's sequence is {(store.frames(sequence), *store.grid.shape)}")
    return pred


def _table(read, seq):
    try:
        return read(seq)
    except KeyError:
        return None


def _resimulated_scans(store, sequence: str, truth: pd.DataFrame | None, summary: LogSummary):
    """The store holds no scans; a simulated store is rebuilt bit for bit from its recipe and the
    sequence seed. Returns the SimSequence, or None (with a note) where that is not possible."""
    if store.attrs.get("source", "simulation") != "simulation":
        summary.notes.append(f"no scans: the store holds none and its source is {store.attrs.get('source')!r}")
        return None
    try:
        from dogma_bench.sim import simulate
        from dogma_bench.sim.recipe import Recipe

        seed = int(store.group(sequence).attrs["seed"])
        sim = simulate(Recipe.from_dict(store.attrs["recipe"]), seed)
    except Exception as err:  # noqa: BLE001 - scans are optional; say why they are missing
        summary.notes.append(f"no scans: re-simulating the sequence failed ({type(err).__name__}: {err})")
        return None
    ok = sim.frames == store.frames(sequence)
    if ok and truth is not None:
        ours = sim.truth[["frame", "x", "y"]].to_numpy()
        ok = ours.shape == (len(truth), 3) and np.allclose(ours, truth[["frame", "x", "y"]].to_numpy())
    if not ok:
        summary.notes.append("no scans: re-simulating the sequence did not reproduce its stored truth (another toolkit version?)")
        return None
    summary.notes.append(f"scans re-simulated from the store's recipe and sequence seed (layer {SCAN_LAYER} of each sensor)")
    return sim


# ----------------------------------------------------------------------------- logging

def blueprint():
    """The default layout: the grid (north up), the scalars, one DOGMa channel tensor."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(origin="/grid", name="grid (north up)"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/stats", name="per-frame counts"),
                rrb.TensorView(origin="/dogma/channels/v_east", name="v_east [m/s]"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


class _Log:
    """A recording stream that keeps every entity path logged, in order (``LogSummary.entities``)."""

    def __init__(self, rec) -> None:
        self.rec = rec
        self.paths: dict[str, None] = {}

    def __call__(self, path: str, value, static: bool = False) -> None:
        self.rec.log(path, value, static=static)
        self.paths.setdefault(path)


@dataclass
class _Arrows:
    """Where velocity arrows start: every ``stride``-th row and column, as image pixels."""

    rows: np.ndarray
    cols: np.ndarray
    origins: np.ndarray
    pixels_per_mps: float

    @classmethod
    def on(cls, grid: GridSpec, stride: int) -> "_Arrows":
        rows, cols = np.meshgrid(np.arange(0, grid.rows, stride), np.arange(0, grid.cols, stride), indexing="ij")
        rows, cols = rows.ravel(), cols.ravel()
        origins = np.stack([cols + 0.5, grid.rows - rows - 0.5], axis=-1).astype(np.float32)
        return cls(rows, cols, origins, ARROW_SECONDS / grid.resolution)


# ----------------------------------------------------------------------------- one log_* per entity

def log_static(log: _Log, grid: GridSpec) -> None:
    """The class and segmentation legends and the grid's outline (timeless)."""
    import rerun as rr

    log("grid/truth", rr.AnnotationContext(
        [rr.AnnotationInfo(id=i, label=name, color=CLASS_COLORS[name]) for i, name in enumerate(CLASS_NAMES)]), static=True)
    log("grid/segmentation", rr.AnnotationContext(
        [rr.AnnotationInfo(id=i, label=label, color=color) for i, label, color in SEGMENTATION]), static=True)
    log("grid/extent", rr.LineStrips2D([[[0, 0], [grid.cols, 0], [grid.cols, grid.rows], [0, grid.rows], [0, 0]]],
                                       colors=[(80, 80, 80)], radii=rr.Radius.ui_points(1.0), draw_order=0.5), static=True)


def log_occupancy(log: _Log, up: np.ndarray) -> None:
    """``P_O`` of the north-up state ``up`` ``[7, rows, cols]`` as a grey image."""
    import rerun as rr

    p_o = occupancy_probability(up)
    log("grid/p_o", rr.Image(np.round(p_o * 255).astype(np.uint8), color_model="L", draw_order=0.0))


def log_channels(log: _Log, up: np.ndarray, names: list[str]) -> None:
    """Every DOGMa channel of the north-up state as a tensor."""
    import rerun as rr

    for k, name in enumerate(names):
        log(f"dogma/channels/{name}", rr.Tensor(up[k].astype(np.float16), dim_names=("row (north up)", "col")))


def log_segmentation(log: _Log, cells: np.ndarray) -> None:
    """The label cells (free/unknown, static, dynamic), north up."""
    import rerun as rr

    log("grid/segmentation", rr.SegmentationImage(np.ascontiguousarray(cells[::-1, :]).astype(np.uint8), opacity=0.45,
                                                  draw_order=1.0))


def log_velocity(log: _Log, state: np.ndarray, cells: np.ndarray | None, arrows: _Arrows) -> None:
    """Velocity arrows on dynamic label cells (without labels: on fast occupied cells)."""
    import rerun as rr

    r, c = arrows.rows, arrows.cols
    if cells is not None:
        moving = cells[r, c] == 2
    else:
        moving = (np.hypot(state[2], state[3]) > NAIVE_SPEED)[r, c] & (state[0][r, c] > 0.5)
    ve, vn = state[2][r, c][moving], state[3][r, c][moving]
    pix = arrows.pixels_per_mps
    log("grid/velocity", rr.Arrows2D(origins=arrows.origins[moving], vectors=np.stack([ve * pix, -vn * pix], axis=-1),
                                     colors=_speed_colors(np.hypot(ve, vn)), radii=0.15, draw_order=3.0))


def log_ego(log: _Log, grid: GridSpec, width: float, length: float, yaw: float) -> None:
    """The ego vehicle's outline at the grid centre."""
    import rerun as rr

    log("grid/ego", rr.LineStrips2D(box_strips([[0.0, 0.0, width, length, yaw]], grid), colors=[EGO_COLOR],
                                    radii=rr.Radius.ui_points(1.5), labels=["ego"], draw_order=4.0))


def log_truth(log: _Log, rows: pd.DataFrame, grid: GridSpec) -> None:
    """The truth boxes of a frame, coloured by class, labelled with class and track id; their count."""
    import rerun as rr

    codes = rows["cls"].cat.codes.to_numpy() if hasattr(rows["cls"], "cat") else rows["cls"].to_numpy()
    names = [f"{CLASS_NAMES[c][:3]} {i}" for c, i in zip(codes, rows["track_id"])]
    log("grid/truth", rr.LineStrips2D(_strips(rows, grid), class_ids=codes.astype(np.uint16), labels=names,
                                      radii=rr.Radius.ui_points(1.5), draw_order=5.0))
    log("stats/boxes/truth", rr.Scalars(float(len(rows))))


def log_labels(log: _Log, rows: pd.DataFrame, grid: GridSpec, matched: int | None) -> None:
    """The label boxes of a frame with their track ids (those carried through an occlusion faded,
    thinner and named ``hidden``); their count and how many match the truth."""
    import rerun as rr

    hidden = rows["occluded"].to_numpy(bool) if "occluded" in rows.columns else np.zeros(len(rows), bool)
    colors = [OCCLUDED_LABEL_COLOR if h else (*LABEL_COLOR, 255) for h in hidden]
    radii = [rr.Radius.ui_points(0.75 if h else 1.5) for h in hidden]
    names = [f"L{i} hidden" if h else f"L{i}" for i, h in zip(rows["track_id"], hidden)]
    log("grid/labels", rr.LineStrips2D(_strips(rows, grid), colors=colors, labels=names, radii=radii, draw_order=6.0))
    log("stats/boxes/labels", rr.Scalars(float(len(rows))))
    if matched is not None:
        log("stats/matched/labels_iou50", rr.Scalars(float(matched)))


def log_predictions(log: _Log, rows: pd.DataFrame, grid: GridSpec, matched: int | None) -> None:
    """The predicted boxes of a frame with their scores (and track ids); their count and matches."""
    import rerun as rr

    tid = rows["track_id"].to_numpy() if "track_id" in rows else None
    names = [(f"P{tid[j]} " if tid is not None else "") + f"{sc:.2f}" for j, sc in enumerate(rows["score"])]
    log("grid/predictions", rr.LineStrips2D(_strips(rows, grid), colors=[PREDICTION_COLOR], labels=names,
                                            radii=rr.Radius.ui_points(1.5), draw_order=7.0))
    log("stats/boxes/predictions", rr.Scalars(float(len(rows))))
    if matched is not None:
        log("stats/matched/predictions_iou50", rr.Scalars(float(matched)))


def log_predicted_dynamic(log: _Log, dyn: np.ndarray) -> None:
    """The predicted dynamic probability (north up) as an overlay, a tensor and its mean."""
    import rerun as rr

    rgba = np.empty((*dyn.shape, 4), dtype=np.uint8)
    rgba[..., :3] = DYNAMIC_RGB
    rgba[..., 3] = np.round(np.clip(dyn, 0, 1) * 220).astype(np.uint8)
    log("grid/predicted_dynamic", rr.Image(rgba, color_model="RGBA", draw_order=2.0))
    log("dogma/predicted_dynamic", rr.Tensor(dyn.astype(np.float16), dim_names=("row (north up)", "col")))
    log("stats/predicted_dynamic_mean", rr.Scalars(float(dyn.mean())))


def log_scans(log: _Log, sim, t: int, grid: GridSpec) -> None:
    """Each scanner's returns of frame ``t`` (one layer) inside the grid, one colour per sensor."""
    import rerun as rr

    for k, sensor in enumerate(sim.rig.sensors):
        pose = sim.sensor_poses[sensor.name][t]
        ranges = sim.ranges[sensor.name][t, min(SCAN_LAYER, sim.ranges[sensor.name].shape[1] - 1)]
        hit = np.isfinite(ranges)
        a = pose[2] + sensor.beam_angles()[hit]
        r = ranges[hit].astype(np.float64)
        xy = np.stack([pose[0] + r * np.cos(a), pose[1] + r * np.sin(a)], axis=-1) - sim.ego_poses[t, :2]
        half = np.array([grid.cols, grid.rows]) * grid.resolution / 2
        inside = (np.abs(xy) < half).all(axis=1)
        log(f"grid/scans/{sensor.name}", rr.Points2D(to_pixels(xy[inside], grid).astype(np.float32),
                                                     colors=[SENSOR_COLORS[k % len(SENSOR_COLORS)]], radii=0.35, draw_order=8.0))


def _strips(rows: pd.DataFrame, grid: GridSpec) -> np.ndarray:
    return box_strips(rows[["x", "y", "width", "length", "yaw"]].to_numpy(), grid)


# ----------------------------------------------------------------------------- a whole sequence

def _matched_per_frame(truth, labels, pboxes, rng: range) -> dict[str, pd.Series]:
    """Per frame, how many predictions (and labels) match the reference at IoU 0.5 (truth, else labels)."""
    matched = {}
    reference = truth if truth is not None else labels
    if reference is None:
        return matched
    from dogma_bench.metrics import match

    ref = reference[reference["frame"].isin(rng)].reset_index(drop=True)
    if pboxes is not None:
        m = match(pboxes[pboxes["frame"].isin(rng)].reset_index(drop=True), ref, 0.5)
        matched["predictions"] = m[m["matched"]].groupby("frame").size()
    if labels is not None and truth is not None:
        lab = labels[labels["frame"].isin(rng)].reset_index(drop=True).assign(score=1.0)
        m = match(lab, ref, 0.5)
        matched["labels"] = m[m["matched"]].groupby("frame").size()
    return matched


class _FrameBlocks:
    """A sequence's DOGMa and label cells read a chunk row at a time (the store keeps several frames
    per chunk: reading frame by frame would decode each chunk once per frame), handed out per frame."""

    def __init__(self, store, sequence: str):
        self.store, self.sequence = store, sequence
        self.step = max(1, int(store.group(sequence)["dogma"].chunks[0]))
        self._dogma: tuple[int, np.ndarray] | None = None
        self._cells: tuple[int, np.ndarray] | None = None

    def _block(self, held, t: int, read):
        start = t - t % self.step
        if held is None or held[0] != start:
            held = (start, read(slice(start, min(start + self.step, self.store.frames(self.sequence)))))
        return held

    def dogma(self, t: int) -> np.ndarray:
        """``[7, rows, cols]`` float32 of frame ``t``."""
        self._dogma = self._block(self._dogma, t, lambda sl: self.store.dogma(self.sequence, sl, dtype=np.float16))
        return self._dogma[1][t - self._dogma[0]].astype(np.float32)

    def label_cells(self, t: int) -> np.ndarray:
        self._cells = self._block(self._cells, t, lambda sl: self.store.label_cells(self.sequence, sl))
        return self._cells[1][t - self._cells[0]]


def log_sequence(store, sequence: str, predictions=None, frames=None, recording=None, *, arrow_stride: int = ARROW_STRIDE,
                 scans: bool = True, channels: bool = True, min_score: float = 0.0) -> LogSummary:
    """Log one sequence of ``store`` (a Store or a path) to ``recording`` (a RecordingStream; the
    global one if None). ``predictions``: a PredictionSet or a path (its fingerprint must be the
    store's); ``frames``: see :func:`parse_frames`. Returns what was logged."""
    import rerun as rr

    t0 = time.perf_counter()
    store = _open_store(store)
    _check_sequence(store, sequence)
    rng = parse_frames(frames, store.frames(sequence))
    pred = _open_predictions(predictions, store, sequence)
    if arrow_stride < 1:
        raise ViewError(f"arrow stride must be at least 1, got {arrow_stride}")
    rec = recording if recording is not None else rr.get_global_data_recording()
    if rec is None:
        raise ViewError("no Rerun recording to log to: pass recording= or call rr.init first")
    grid, dt = store.grid, store.dt
    summary = LogSummary(sequence, rng)

    truth = _table(store.truth_boxes, sequence)
    labelled = store.is_labelled(sequence)
    labels = _table(store.label_boxes, sequence) if labelled else None
    pboxes = None
    if pred is not None:
        pboxes = pred.boxes[(pred.boxes["sequence"] == sequence) & (pred.boxes["score"] >= min_score)].reset_index(drop=True)
    sim = _resimulated_scans(store, sequence, truth, summary) if scans else None
    if not labelled:
        summary.notes.append(f"labels {store.labels_status(sequence)!r}: arrows where speed > {NAIVE_SPEED} m/s and m_occ > 0.5")
    matched = _matched_per_frame(truth, labels, pboxes, rng)

    log = _Log(rec)
    log_static(log, grid)
    ego = store.attrs.get("recipe", {}).get("ego", {})
    ego_len, ego_wid = float(ego.get("length", 4.6)), float(ego.get("width", 1.9))
    poses = store.ego_pose(sequence)
    arrows = _Arrows.on(grid, arrow_stride)
    tables = {"truth": truth, "labels": labels, "predictions": pboxes}
    by_frame = {name: (df.groupby("frame").indices if df is not None else {}) for name, df in tables.items()}

    def rows_at(name: str, t: int) -> pd.DataFrame:
        return tables[name].iloc[by_frame[name].get(t, [])]

    def matched_at(name: str, t: int) -> int | None:
        return int(matched[name].get(t, 0)) if name in matched else None

    blocks = _FrameBlocks(store, sequence)
    for t in rng:
        rec.set_time("frame", sequence=t)
        rec.set_time("time", duration=t * dt)
        state = blocks.dogma(t)  # [7, rows, cols] float32
        up = state[:, ::-1, :]  # north up
        log_occupancy(log, up)
        if channels:
            log_channels(log, up, store.channels)
        cells = blocks.label_cells(t) if labelled else None
        if cells is not None:
            log_segmentation(log, cells)
        log_velocity(log, state, cells, arrows)
        log_ego(log, grid, ego_wid, ego_len, float(poses[t, 2]) if poses.shape[0] > t else 0.0)
        if truth is not None:
            log_truth(log, rows_at("truth", t), grid)
        if labels is not None:
            log_labels(log, rows_at("labels", t), grid, matched_at("labels", t))
        if pred is not None:
            log_predictions(log, rows_at("predictions", t), grid, matched_at("predictions", t))
            log_predicted_dynamic(log, pred.dynamic(sequence, t)[::-1, :])
        if sim is not None:
            log_scans(log, sim, t, grid)

    summary.entities = list(log.paths)
    summary.seconds = time.perf_counter() - t0
    return summary


def _new_recording(sequence: str):
    import rerun as rr

    return rr.RecordingStream("dogma-bench", recording_id=f"dogma-bench-{sequence}")


def _check_out(out) -> Path:
    out = Path(out)
    if out.suffix != ".rrd":
        raise ViewError(f"--out {str(out)!r} must end in .rrd")
    if out.is_dir():
        raise ViewError(f"--out {str(out)!r} is a folder; name a file such as {out / 'view.rrd'}")
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise ViewError(f"the folder of --out {str(out)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ViewError(f"the folder {str(parent)!r} of --out is not writable")
    return out


def write_recording(store_path, sequence: str, out, predictions=None, frames=None, **options) -> Path:
    """Write the recording of ``sequence`` to ``out`` (.rrd) and return its path. Every input is
    checked before anything is written; the file appears only when complete (temp file + rename).
    ``options`` go to :func:`log_sequence` (arrow_stride, scans, channels, min_score)."""
    return write_recording_with_summary(store_path, sequence, out, predictions, frames, **options)[0]


def write_recording_with_summary(store_path, sequence: str, out, predictions=None, frames=None, **options) -> tuple[Path, LogSummary]:
    """:func:`write_recording`, also returning the :class:`LogSummary`."""
    store = _open_store(store_path)
    _check_sequence(store, sequence)
    parse_frames(frames, store.frames(sequence))
    pred = _open_predictions(predictions, store, sequence)
    out = _check_out(out)
    with replacing(out) as tmp:  # the .rrd appears complete or not at all
        try:  # a probe: root passes os.access everywhere, /proc and read-only mounts still refuse
            tmp.open("xb").close()
        except OSError as err:
            raise ViewError(f"cannot write in the folder of --out {str(out)!r}: {err.strerror or err}") from None
        rec = _new_recording(sequence)
        try:
            try:
                rec.save(tmp, default_blueprint=blueprint())
            except RuntimeError as err:
                raise ViewError(f"cannot write {str(out)!r}: {err}") from None
            summary = log_sequence(store, sequence, pred, frames, rec, **options)
            rec.flush()
        finally:
            rec.disconnect()
    return out, summary


def spawn_recording(store_path, sequence: str, predictions=None, frames=None, **options) -> LogSummary:
    """Open a Rerun viewer and stream the recording of ``sequence`` to it."""
    store = _open_store(store_path)
    _check_sequence(store, sequence)
    parse_frames(frames, store.frames(sequence))
    pred = _open_predictions(predictions, store, sequence)
    rec = _new_recording(sequence)
    rec.spawn(default_blueprint=blueprint())
    summary = log_sequence(store, sequence, pred, frames, rec, **options)
    rec.flush()
    return summary
