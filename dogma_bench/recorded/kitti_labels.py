"""KITTI tracking labels (``label_02``) as truth in the grid frame, and where truth was annotated.

A ``label_02/NNNN.txt`` line holds ``frame track_id type truncated occluded alpha left top right
bottom h w l x y z rotation_y``: a 3D box (``x y z`` its bottom centre in rectified camera
coordinates, x right, y down, z forward; ``rotation_y`` about the camera's y axis) and its 2D
box in image 2. With the sequence's calibration (``R_rect``, ``Tr_velo_cam``) the box goes to the
velodyne frame, and with the scanner's pose to the grid frame (axes east and north).

Classes: ``Car`` and ``Van`` -> car, ``Pedestrian`` -> pedestrian, ``Cyclist`` -> cyclist. The
other labelled types (``Truck``, ``Tram``, ``Person_sitting``, ``Misc``) are not the benchmark's
classes, and ``DontCare`` marks image regions with objects nobody boxed: neither may count
against a model, so they become **ignore regions** (docs/recorded.md). The labels exist only in
the camera's view, so the care mask (``truth/care``) is 1 inside image 2's horizontal field of
view and 0 outside it, in the other types' footprints and in the don't-care regions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from dogma_bench.grid import GridSpec
from dogma_bench.recorded.kitti_files import calib_matrix
from dogma_bench.geometry import rasterize_box
from dogma_bench.store.format import TRUTH_BOX_COLUMNS
from dogma_bench.store.format import StoreError

__all__ = ["LABEL_FIELDS", "CLASS_MAP", "OCCLUSION_VISIBILITY", "CameraView", "read_labels", "labels_to_truth", "care_mask"]

LABEL_FIELDS = ("frame", "track_id", "type", "truncated", "occluded", "alpha", "left", "top", "right", "bottom",
                "height", "width", "length", "x", "y", "z", "rotation_y")
CLASS_MAP = {"Car": "car", "Van": "car", "Pedestrian": "pedestrian", "Cyclist": "cyclist"}
KNOWN_TYPES = set(CLASS_MAP) | {"Truck", "Tram", "Person_sitting", "Misc", "DontCare"}
# KITTI's occlusion levels (0 fully visible, 1 partly, 2 largely occluded, 3 unknown) as the
# truth table's visibility: 2 stays scored (>= 0.3, as KITTI's "hard" keeps it), 3 is taken as 2
OCCLUSION_VISIBILITY = {0: 1.0, 1: 0.6, 2: 0.3, 3: 0.3}
FAR_IGNORE = 40.0  # m: where a don't-care region starts when its bottom edge is at or above the horizon


@dataclass(frozen=True)
class CameraView:
    """Image 2's geometry in the velodyne frame (metres, radians).

    Attributes:
        rect_to_velo: 4 x 4, rectified camera coordinates to velodyne coordinates.
        P2: the 3 x 4 projection of image 2 (rectified coordinates to pixels).
        image_width: pixels.
        sensor_height: the velodyne's height above a flat ground (for don't-care regions).
    """

    rect_to_velo: np.ndarray
    P2: np.ndarray
    image_width: int
    sensor_height: float

    @classmethod
    def from_calib(cls, calib: dict, path: Path, image_width: int, sensor_height: float) -> "CameraView":
        rect = calib_matrix(calib, path, ("R_rect", "R0_rect", "R_rect_00"), (3, 3))
        velo_to_cam = calib_matrix(calib, path, ("Tr_velo_cam", "Tr_velo_to_cam"), (3, 4))
        P2 = calib_matrix(calib, path, ("P2", "P_rect_02"), (3, 4))
        if abs(P2[0, 0]) < 1e-9:
            raise StoreError(f"{path}: field P2 has a zero focal length")
        return cls(np.linalg.inv(rect @ velo_to_cam), P2, int(image_width), float(sensor_height))

    @property
    def centre(self) -> np.ndarray:
        """Image 2's optical centre in the velodyne frame, ``[3]``."""
        fx = self.P2[0, 0]
        c_rect = np.array([-self.P2[0, 3] / fx, -self.P2[1, 3] / self.P2[1, 1], -self.P2[2, 3], 1.0])
        return (self.rect_to_velo @ c_rect)[:3]

    def ray(self, u: float, v: float | None = None) -> np.ndarray:
        """Direction ``[3]`` (velodyne frame) of pixel column ``u`` (row ``v``; None: the horizon)."""
        fx, fy, cx, cy = self.P2[0, 0], self.P2[1, 1], self.P2[0, 2], self.P2[1, 2]
        d = np.array([(u - cx) / fx, 0.0 if v is None else (v - cy) / fy, 1.0])
        return self.rect_to_velo[:3, :3] @ d

    def bearings(self, u_left: float, u_right: float) -> tuple[float, float]:
        """Velodyne-frame azimuths of two pixel columns (left one larger: y points left)."""
        a = [float(np.arctan2(r[1], r[0])) for r in (self.ray(u_left), self.ray(u_right))]
        return a[0], a[1]

    @property
    def fov_deg(self) -> float:
        left, right = self.bearings(0.0, float(self.image_width))
        return float(np.rad2deg(left - right))

    def ground_range(self, u: float, v: float) -> float:
        """Horizontal distance from the camera to where pixel ``(u, v)`` meets a flat ground."""
        d, c = self.ray(u, v), self.centre
        if d[2] >= -1e-9:
            return FAR_IGNORE
        t = (-self.sensor_height - c[2]) / d[2]
        return float(np.hypot(t * d[0], t * d[1]))


def read_labels(path: Path) -> pd.DataFrame:
    """A ``label_02`` file as a table of :data:`LABEL_FIELDS` (``type`` a string)."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as err:
        raise StoreError(f"{path}: cannot be read ({err.strerror})") from None
    rows = []
    for i, line in enumerate(lines):
        parts = line.split()
        if not parts:
            continue
        if len(parts) < len(LABEL_FIELDS):
            raise StoreError(f"{path}: line {i + 1} has {len(parts)} values; expected {len(LABEL_FIELDS)} "
                             f"({LABEL_FIELDS[len(parts)]} is missing)")
        row = {}
        for name, value in zip(LABEL_FIELDS, parts):
            if name == "type":
                if value not in KNOWN_TYPES:
                    raise StoreError(f"{path}: line {i + 1}, field type: {value!r} is not a KITTI type ({', '.join(sorted(KNOWN_TYPES))})")
                row[name] = value
                continue
            try:
                row[name] = float(value)
            except ValueError:
                raise StoreError(f"{path}: line {i + 1}, field {name}: {value!r} is not a number") from None
        if row["frame"] < 0 or row["frame"] != int(row["frame"]):
            raise StoreError(f"{path}: line {i + 1}, field frame: {parts[0]!r} is not a frame number")
        if row["type"] != "DontCare" and min(row["height"], row["width"], row["length"]) <= 0:
            raise StoreError(f"{path}: line {i + 1}, fields height/width/length: a {row['type']} needs positive dimensions")
        row["line"] = i + 1
        rows.append(row)
    table = pd.DataFrame(rows, columns=[*LABEL_FIELDS, "line"])
    return table.astype({"frame": "int64", "track_id": "int64", "occluded": "int64"}) if len(table) else table


def _to_velo(labels: pd.DataFrame, view: CameraView) -> tuple[np.ndarray, np.ndarray]:
    """Box centres ``[n, 2]`` and headings ``[n]`` in the velodyne frame."""
    n = len(labels)
    bottom = np.c_[labels[["x", "y", "z"]].to_numpy(np.float64), np.ones(n)]
    centre = (view.rect_to_velo @ bottom.T).T[:, :2]
    ry = labels["rotation_y"].to_numpy(np.float64)
    heading_rect = np.stack([np.cos(ry), np.zeros(n), -np.sin(ry)], axis=1)  # the box's length axis
    heading = (view.rect_to_velo[:3, :3] @ heading_rect.T).T
    return centre, np.arctan2(heading[:, 1], heading[:, 0])


def _to_grid(xy: np.ndarray, yaw: np.ndarray, poses: np.ndarray, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Velodyne-frame boxes to the grid frame of their frame (centred on the scanner, axes east/north)."""
    heading = poses[frames, 2]
    c, s = np.cos(heading), np.sin(heading)
    gx = c * xy[:, 0] - s * xy[:, 1]
    gy = s * xy[:, 0] + c * xy[:, 1]
    return np.stack([gx, gy], axis=1), np.mod(yaw + heading + np.pi, 2 * np.pi) - np.pi


def labels_to_truth(labels: pd.DataFrame, view: CameraView, poses: np.ndarray, dt: float, path: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(truth, ignored)``: the benchmark classes as a truth table in the grid frame (velocity
    over ground from the track's world positions), and the other types' boxes (grid frame)."""
    frames_n = len(poses)
    if len(labels) and labels["frame"].max() >= frames_n:
        bad = labels.loc[labels["frame"].idxmax()]
        raise StoreError(f"{path}: line {int(bad['line'])}, field frame: {int(bad['frame'])} but the sequence has {frames_n} frames")
    boxes = labels[labels["type"] != "DontCare"]
    dup = boxes.duplicated(["frame", "track_id"])
    if dup.any():
        bad = boxes[dup].iloc[0]
        raise StoreError(f"{path}: line {int(bad['line'])}, field track_id: track {int(bad['track_id'])} twice in frame {int(bad['frame'])}")
    frames = boxes["frame"].to_numpy(np.int64)
    xy, yaw = _to_velo(boxes, view) if len(boxes) else (np.zeros((0, 2)), np.zeros(0))
    gxy, gyaw = _to_grid(xy, yaw, poses, frames)
    table = pd.DataFrame({"frame": frames, "track_id": boxes["track_id"].to_numpy(np.int64), "type": boxes["type"].to_numpy(),
                          "x": gxy[:, 0], "y": gxy[:, 1], "width": boxes["width"].to_numpy(np.float64),
                          "length": boxes["length"].to_numpy(np.float64), "yaw": gyaw,
                          "visibility": boxes["occluded"].map(OCCLUSION_VISIBILITY).fillna(0.3).to_numpy(np.float64)})
    world_x, world_y = table["x"] + poses[frames, 0], table["y"] + poses[frames, 1]
    table["vx"], table["vy"] = _track_velocity(table, world_x.to_numpy(), world_y.to_numpy(), dt)
    kept = table["type"].isin(list(CLASS_MAP))
    truth = table[kept].assign(cls=lambda d: d["type"].map(CLASS_MAP))
    truth = truth.sort_values(["frame", "track_id"], kind="stable")[list(TRUTH_BOX_COLUMNS)].reset_index(drop=True)
    return truth, table[~kept].reset_index(drop=True)


def _track_velocity(table: pd.DataFrame, wx: np.ndarray, wy: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Per row, the track's velocity over ground (m/s): central differences over its frames."""
    vx, vy = np.zeros(len(table)), np.zeros(len(table))
    for _, idx in table.groupby("track_id").indices.items():
        if len(idx) < 2:
            continue
        order = idx[np.argsort(table["frame"].to_numpy()[idx], kind="stable")]
        t = table["frame"].to_numpy()[order] * dt
        vx[order] = np.gradient(wx[order], t)
        vy[order] = np.gradient(wy[order], t)
    return vx, vy


def care_mask(frame: int, grid: GridSpec, view: CameraView, heading: float, labels: pd.DataFrame, ignored: pd.DataFrame) -> np.ndarray:
    """bool ``[rows, cols]``: cells of ``frame`` where truth was annotated.

    Inside image 2's horizontal field of view (from its optical centre), outside every
    don't-care region (the wedge between its left and right image columns, from 1 m before the
    point where its bottom edge meets a flat ground, outward) and outside the footprints of the
    labelled types that are not the benchmark's classes.
    """
    xs, ys = grid.cell_centers()
    c, s = np.cos(-heading), np.sin(-heading)
    vx, vy = c * xs - s * ys, s * xs + c * ys  # cell centres in the velodyne frame
    cam = view.centre
    dx, dy = vx - cam[0], vy - cam[1]
    az, rng = np.arctan2(dy, dx), np.hypot(dx, dy)
    care = _between(az, *view.bearings(0.0, float(view.image_width)))
    for row in labels[(labels["frame"] == frame) & (labels["type"] == "DontCare")].itertuples(index=False):
        left, right = view.bearings(float(row.left), float(row.right))
        start = view.ground_range(0.5 * (row.left + row.right), float(row.bottom)) - 1.0
        care &= ~(_between(az, left, right) & (rng >= start))
    other = np.zeros(grid.shape, dtype=bool)
    for row in ignored[ignored["frame"] == frame].itertuples(index=False):
        rasterize_box(other, grid, row.x, row.y, row.width + grid.resolution, row.length + grid.resolution, row.yaw)
    return care & ~other


def _between(az: np.ndarray, left: float, right: float) -> np.ndarray:
    """Azimuths inside the wedge from ``right`` counter-clockwise to ``left`` (radians)."""
    width = np.mod(left - right, 2 * np.pi)
    return np.mod(az - right, 2 * np.pi) <= width

