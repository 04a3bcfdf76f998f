"""nuScenes LIDAR_TOP sweeps to a store, through the nuScenes devkit (docs/recorded.md).

``import_nuscenes(DATAROOT, OUT, scene=NAME)`` reads one scene with ``nuscenes.NuScenes``: every
LIDAR_TOP sample_data from the scene's first key frame on, following ``next`` (the sweeps at
~20 Hz, key frames at 2 Hz among them). Per sweep the points (``LidarPointCloud``) go from the
sensor frame to the ego frame with the calibrated sensor, and are kept at the sensor's position
with the ego's axes (x forward, y left, z up): a level frame as the scan expects. The scanner's
world pose is the ego pose composed with the sensor's mounting (the map frame: x east, y north).

Truth: the annotated boxes of each key frame (``sample_annotation``: global centre, size
``w, l, h``, rotation) in the grid frame, with one track id per ``instance``. Classes:
``vehicle.car`` and ``vehicle.emergency.police`` -> car, ``human.pedestrian.adult``, ``.child``,
``.construction_worker``, ``.police_officer`` -> pedestrian, ``vehicle.bicycle`` with a rider ->
cyclist; every other annotated category (trucks, buses, motorcycles, parked bicycles, barriers,
cones, ...) is an ignore region. Visibility: the middle of nuScenes' camera-visibility bin
(``v0-40`` 0.2, ``v40-60`` 0.5, ``v60-80`` 0.7, ``v80-100`` 0.9), 0 for a box without lidar
points. Only key frames are annotated, so ``truth/care`` is 0 everywhere on the sweeps between
them and outside the ignore regions' footprints on key frames; velocities from the devkit's
``box_velocity`` (0 where it has none).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from dogma_bench.grid import GridSpec
from dogma_bench.recorded.recording import ImportResult, Recording, sequence_name, write_recordings
from dogma_bench.recorded.scan import ScanConfig
from dogma_bench.geometry import rasterize_box
from dogma_bench.store.format import TRUTH_BOX_COLUMNS
from dogma_bench.store.format import StoreError

__all__ = ["import_nuscenes", "nuscenes_scene", "NUSCENES_CLASSES", "TABLES"]

TABLES = ("category", "attribute", "visibility", "instance", "sensor", "calibrated_sensor", "ego_pose", "log", "scene",
          "sample", "sample_data", "sample_annotation", "map")
NUSCENES_CLASSES = {"vehicle.car": "car", "vehicle.emergency.police": "car", "human.pedestrian.adult": "pedestrian",
                    "human.pedestrian.child": "pedestrian", "human.pedestrian.construction_worker": "pedestrian",
                    "human.pedestrian.police_officer": "pedestrian", "vehicle.bicycle": "cyclist"}
VISIBILITY = {"v0-40": 0.2, "v40-60": 0.5, "v60-80": 0.7, "v80-100": 0.9}
CHANNEL = "LIDAR_TOP"


def _version(dataroot: Path, version: str | None) -> str:
    if version is not None:
        if not (dataroot / version).is_dir():
            raise StoreError(f"{dataroot / version}: no such table folder (--version names a folder of DATAROOT such as v1.0-mini)")
        return version
    found = sorted(p.name for p in dataroot.iterdir() if p.is_dir() and p.name.startswith("v1.0"))
    if len(found) != 1:
        raise StoreError(f"{dataroot}: {'no' if not found else 'several'} table folders v1.0-* ({', '.join(found) or 'none'}); "
                         "name one with --version")
    return found[0]


def _check_tables(root: Path) -> None:
    """Every table the devkit loads is a JSON list of records with a token: named if not."""
    for name in TABLES:
        path = root / f"{name}.json"
        if not path.is_file():
            raise StoreError(f"{path}: missing (the devkit loads every nuScenes table)")
        try:
            records = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise StoreError(f"{path}: not readable JSON ({err})") from None
        if not isinstance(records, list) or any(not isinstance(r, dict) or "token" not in r for r in records):
            raise StoreError(f"{path}: must be a list of records, each with the field token")


def _field(record: dict, table: str, name: str, size: int | None = None):
    if name not in record:
        raise StoreError(f"{table}.json: record {record.get('token', '?')}: field {name} is missing")
    value = record[name]
    if size is not None:
        arr = np.asarray(value, dtype=np.float64) if isinstance(value, list) and all(isinstance(v, (int, float)) for v in value) else None
        if arr is None or arr.shape != (size,) or not np.isfinite(arr).all():
            raise StoreError(f"{table}.json: record {record.get('token', '?')}: field {name} must be {size} finite numbers, got {value!r}")
        return arr
    return value


def _rotation(q: np.ndarray) -> np.ndarray:
    from pyquaternion import Quaternion

    if np.linalg.norm(q) < 1e-9:
        raise ValueError("zero quaternion")
    return Quaternion(q).rotation_matrix


def _yaw(rotation: np.ndarray) -> float:
    return float(np.arctan2(rotation[1, 0], rotation[0, 0]))


def nuscenes_scene(dataroot: str | Path, scene: str, version: str | None = None) -> tuple[Recording, float]:
    """One scene's LIDAR_TOP sweeps as a recording; and the sensor's height above the ground (m)."""
    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.data_classes import LidarPointCloud

    dataroot = Path(dataroot)
    if not dataroot.is_dir():
        raise StoreError(f"nuScenes DATAROOT {str(dataroot)!r} does not exist")
    version = _version(dataroot, version)
    _check_tables(dataroot / version)
    try:
        nusc = NuScenes(version=version, dataroot=str(dataroot), verbose=False)
    except (AssertionError, KeyError, IndexError, TypeError) as err:
        raise StoreError(f"{dataroot / version}: the nuScenes devkit cannot index these tables ({type(err).__name__}: {err})") from None
    names = [s["name"] for s in nusc.scene]
    if scene not in names:
        raise StoreError(f"scene.json: no scene named {scene!r}; there are {', '.join(names) or 'none'}")
    record = nusc.scene[names.index(scene)]
    first = nusc.get("sample", _field(record, "scene", "first_sample_token"))
    if CHANNEL not in first["data"]:
        raise StoreError(f"sample_data.json: the first sample of scene {scene} has no {CHANNEL} key frame")
    sweeps, token = [], first["data"][CHANNEL]
    while token:
        sd = nusc.get("sample_data", token)
        sweeps.append(sd)
        token = sd["next"]
    poses, files, stamps, keys, mounts = [], [], [], [], []
    for sd in sweeps:
        cs = nusc.get("calibrated_sensor", _field(sd, "sample_data", "calibrated_sensor_token"))
        ep = nusc.get("ego_pose", _field(sd, "sample_data", "ego_pose_token"))
        try:
            r_cs = _rotation(_field(cs, "calibrated_sensor", "rotation", 4))
            r_ep = _rotation(_field(ep, "ego_pose", "rotation", 4))
        except ValueError:
            raise StoreError(f"calibrated_sensor.json / ego_pose.json: sample_data {sd['token']}: a zero rotation quaternion") from None
        t_cs = _field(cs, "calibrated_sensor", "translation", 3)
        t_ep = _field(ep, "ego_pose", "translation", 3)
        pos = r_ep @ t_cs + t_ep
        poses.append([pos[0], pos[1], _yaw(r_ep)])
        path = dataroot / _field(sd, "sample_data", "filename")
        if not path.is_file():
            raise StoreError(f"{path}: missing (sample_data {sd['token']}, field filename)")
        if path.stat().st_size % 20:
            raise StoreError(f"{path}: {path.stat().st_size} bytes is not a whole number of (x, y, z, intensity, ring) float32 rows")
        files.append(path)
        stamps.append(float(_field(sd, "sample_data", "timestamp")) * 1e-6)
        keys.append(bool(sd["is_key_frame"]))
        mounts.append((r_cs, t_cs))
    stamps = np.asarray(stamps)
    if len(stamps) < 2 or (np.diff(stamps) <= 0).any():
        raise StoreError(f"sample_data.json: scene {scene}'s {CHANNEL} sweeps need at least 2 increasing timestamps")
    dt = float(np.median(np.diff(stamps)))
    height = float(mounts[0][1][2])

    def sweep(path: Path, r_cs: np.ndarray, t_cs: np.ndarray):
        def read() -> np.ndarray:
            pts = LidarPointCloud.from_file(str(path)).points[:3].T.astype(np.float64)
            level = pts @ r_cs.T  # ego axes at the sensor's position: z is height above the sensor
            level[:, 2] += t_cs[2] - height  # one sensor height for the whole scene
            return level
        return read

    poses = np.asarray(poses)
    truth, ignored = _annotations(nusc, sweeps, keys, poses)
    key_frames = [t for t, k in enumerate(keys) if k]

    def care(t: int, grid: GridSpec) -> np.ndarray:
        mask = np.zeros(grid.shape, dtype=bool)
        if not keys[t]:
            return mask  # nobody annotated the sweeps between key frames
        other = np.zeros(grid.shape, dtype=bool)
        for row in ignored[ignored["frame"] == t].itertuples(index=False):
            rasterize_box(other, grid, row.x, row.y, row.width + grid.resolution, row.length + grid.resolution, row.yaw)
        return ~other

    attrs = {"layout": "nuscenes", "version": version, "scene": scene, "channel": CHANNEL, "sweeps": len(sweeps),
             "key_frames": key_frames, "sensor_height": height,
             "truth": {"boxes": int(len(truth)), "ignored_boxes": int(len(ignored)), "annotated": "key frames only"}}
    rec = Recording(sequence_name("nuscenes", scene), [sweep(f, *m) for f, m in zip(files, mounts)], poses, dt, truth=truth,
                    care=care, attrs=attrs)
    return rec, height


def _annotations(nusc, sweeps: list[dict], keys: list[bool], poses: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Key-frame boxes in the grid frame: ``(truth, ignored)``."""
    rows, track_ids = [], {}
    for t, (sd, key) in enumerate(zip(sweeps, keys)):
        if not key:
            continue
        sample = nusc.get("sample", sd["sample_token"])
        for token in sample["anns"]:
            ann = nusc.get("sample_annotation", token)
            centre = _field(ann, "sample_annotation", "translation", 3)
            w, l, _ = _field(ann, "sample_annotation", "size", 3)
            try:
                yaw = _yaw(_rotation(_field(ann, "sample_annotation", "rotation", 4)))
            except ValueError:
                raise StoreError(f"sample_annotation.json: record {token}: field rotation is a zero quaternion") from None
            category = ann["category_name"]
            attributes = {nusc.get("attribute", a)["name"] for a in ann.get("attribute_tokens", [])}
            cls = NUSCENES_CLASSES.get(category)
            if category == "vehicle.bicycle" and "cycle.with_rider" not in attributes:
                cls = None  # a parked bicycle is not a cyclist
            level = nusc.get("visibility", ann["visibility_token"])["level"] if ann.get("visibility_token") else "v80-100"
            vis = 0.0 if ann.get("num_lidar_pts", 1) == 0 else VISIBILITY.get(level, 0.9)
            v = nusc.box_velocity(token)
            tid = track_ids.setdefault(ann["instance_token"], len(track_ids))
            rows.append({"frame": t, "track_id": tid, "cls": cls, "x": centre[0] - poses[t, 0], "y": centre[1] - poses[t, 1],
                         "width": float(w), "length": float(l), "yaw": yaw, "vx": float(np.nan_to_num(v[0])),
                         "vy": float(np.nan_to_num(v[1])), "visibility": vis})
    table = pd.DataFrame(rows, columns=list(TRUTH_BOX_COLUMNS))
    kept = table["cls"].notna()
    truth = table[kept].reset_index(drop=True)
    truth = truth.astype({"frame": "int64", "track_id": "int64"})
    return truth, table[~kept].reset_index(drop=True)


def import_nuscenes(dataroot: str | Path, out: str, scene: str, version: str | None = None, grid: str = "small",
                    fov: float | None = None, scan: ScanConfig | None = None, seed: int = 0) -> ImportResult:
    """Import one nuScenes scene's LIDAR_TOP sweeps, key-frame boxes as truth, as a store.

    Args:
        dataroot: the folder holding ``v1.0-*/`` tables, ``samples/`` and ``sweeps/``.
        out: the store to write.
        scene: the scene's name (``scene-0061``).
        version: the table folder (default: the only ``v1.0-*`` folder of ``dataroot``).
        grid: grid preset.
        fov: scan field of view in degrees (default 360: LIDAR_TOP sees all round).
        scan: height band and ranges (its ``sensor_height`` is replaced by the calibrated one).
    """
    from dataclasses import replace

    rec, height = nuscenes_scene(dataroot, scene, version)
    try:
        scan = replace(scan or ScanConfig(), sensor_height=height, fov_deg=360.0 if fov is None else float(fov))
    except ValueError as err:
        raise StoreError(str(err)) from None
    return write_recordings([rec], out, grid, scan, source="nuscenes", layout="nuscenes", seed=seed)
