"""A small nuScenes DATAROOT written in the devkit's layout: one scene, LIDAR_TOP sweeps at 20 Hz,
key frames among them, annotated boxes with instances, ego poses and the sensor calibration."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

HEADING = np.deg2rad(30.0)
SPEED = 5.0
START = np.array([600.0, 1600.0])
SENSOR_T = np.array([0.94, 0.0, 1.84])
SENSOR_YAW = -np.pi / 2  # LIDAR_TOP's x axis points to the ego's right
WALL_Y = 1594.0  # a wall running east, south of the road
DT = 0.05
KEY_EVERY = 3


def quat_z(a: float) -> list[float]:
    return [float(np.cos(a / 2)), 0.0, 0.0, float(np.sin(a / 2))]


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def ego_pose(t: int) -> np.ndarray:
    return np.array([*(START + SPEED * DT * t * np.array([np.cos(HEADING), np.sin(HEADING)])), 0.0])


def scanner_xy(t: int) -> np.ndarray:
    return ego_pose(t)[:2] + rot_z(HEADING)[:2, :2] @ SENSOR_T[:2]


def boxes(t: int) -> list[tuple[str, str, list[str], tuple]]:
    """(instance, category, attribute names, (x, y, w, l, yaw)) in the global frame at sweep t."""
    ahead = START + 9.0 * np.array([np.cos(HEADING), np.sin(HEADING)])
    return [
        ("inst-car", "vehicle.car", ["vehicle.moving"], (ahead[0] - 2.0, ahead[1] + 2.0 + 0.4 * t * DT / 0.1, 1.8, 4.5, np.pi / 2)),
        ("inst-ped", "human.pedestrian.adult", [], (ahead[0] + 1.0, ahead[1] - 3.0, 0.6, 0.7, 0.3)),
        ("inst-bike", "vehicle.bicycle", ["cycle.without_rider"], (ahead[0] - 6.0, ahead[1] - 3.0, 0.6, 1.7, 0.0)),
        ("inst-truck", "vehicle.truck", [], (START[0] - 6.0, START[1] + 5.0, 2.5, 7.0, HEADING)),
    ]


def _sweep(t: int, rng) -> np.ndarray:
    """Points ``[N, 5]`` in the LIDAR_TOP frame: wall, box outlines, ground."""
    wall_x = np.linspace(START[0] - 20, START[0] + 40, 3000)
    world = [np.stack([wall_x, np.full_like(wall_x, WALL_Y)], 1)]
    for _, _, _, (bx, by, w, l, a) in boxes(t):
        u = np.linspace(-0.5, 0.5, 50)
        local = np.concatenate([np.stack([u * l, np.full_like(u, s * w / 2)], 1) for s in (-1, 1)]
                               + [np.stack([np.full_like(u, s * l / 2), u * w], 1) for s in (-1, 1)])
        world.append(local @ rot_z(a)[:2, :2].T + [bx, by])
    world = np.concatenate(world)
    glob = np.c_[world, rng.uniform(0.6, 2.0, len(world))]  # heights above the ground
    r = np.sqrt(rng.uniform(3.0**2, 18.0**2, 20000))
    a = rng.uniform(-np.pi, np.pi, 20000)
    ep = ego_pose(t)
    ground_ego = np.stack([r * np.cos(a) + SENSOR_T[0], r * np.sin(a), np.zeros_like(r)], 1)
    ego = np.concatenate([(glob - ep) @ rot_z(HEADING), ground_ego])  # global -> ego (rows times R)
    sensor = (ego - SENSOR_T) @ rot_z(SENSOR_YAW)
    return np.c_[sensor, np.ones(len(sensor)), np.zeros(len(sensor))].astype(np.float32)


def write_nuscenes(root: Path, sweeps: int = 7, seed: int = 0, version: str = "v1.0-mini", scene: str = "scene-0061") -> Path:
    rng = np.random.default_rng(seed)
    tables = root / version
    for sub in (tables, root / "samples" / "LIDAR_TOP", root / "sweeps" / "LIDAR_TOP", root / "maps"):
        sub.mkdir(parents=True, exist_ok=True)
    from PIL import Image

    Image.new("L", (4, 4)).save(root / "maps" / "prior.png")
    t0 = 1_532_402_927_647_951
    stamps = [t0 + int(round(t * DT * 1e6)) for t in range(sweeps)]
    keys = [t for t in range(sweeps) if t % KEY_EVERY == 0]
    sample_of = {t: f"sample-{min(k for k in keys if k >= t) if any(k >= t for k in keys) else keys[-1]}" for t in range(sweeps)}
    categories = sorted({c for _, c, _, _ in boxes(0)})
    attributes = ["vehicle.moving", "cycle.with_rider", "cycle.without_rider"]
    t = {
        "category": [{"token": f"cat-{c}", "name": c, "description": c} for c in categories],
        "attribute": [{"token": f"attr-{a}", "name": a, "description": a} for a in attributes],
        "visibility": [{"token": str(i + 1), "level": lv, "description": lv} for i, lv in enumerate(["v0-40", "v40-60", "v60-80", "v80-100"])],
        "sensor": [{"token": "sensor-lidar", "channel": "LIDAR_TOP", "modality": "lidar"}],
        "calibrated_sensor": [{"token": "cs-lidar", "sensor_token": "sensor-lidar", "translation": SENSOR_T.tolist(),
                               "rotation": quat_z(SENSOR_YAW), "camera_intrinsic": []}],
        "log": [{"token": "log-0", "logfile": "n015-test", "vehicle": "n015", "date_captured": "2018-07-24", "location": "singapore-onenorth"}],
        "map": [{"token": "map-0", "log_tokens": ["log-0"], "category": "semantic_prior", "filename": "maps/prior.png"}],
        "scene": [{"token": "scene-tok", "log_token": "log-0", "nbr_samples": len(keys), "first_sample_token": f"sample-{keys[0]}",
                   "last_sample_token": f"sample-{keys[-1]}", "name": scene, "description": "a test drive"}],
        "ego_pose": [], "sample": [], "sample_data": [], "sample_annotation": [], "instance": [],
    }
    for i, k in enumerate(keys):
        t["sample"].append({"token": f"sample-{k}", "timestamp": stamps[k], "scene_token": "scene-tok",
                            "prev": f"sample-{keys[i - 1]}" if i else "", "next": f"sample-{keys[i + 1]}" if i + 1 < len(keys) else ""})
    for s in range(sweeps):
        key = s in keys
        name = f"n015-test__LIDAR_TOP__{stamps[s]}.pcd.bin"
        rel = f"{'samples' if key else 'sweeps'}/LIDAR_TOP/{name}"
        _sweep(s, rng).tofile(root / rel)
        ep = ego_pose(s)
        t["ego_pose"].append({"token": f"ep-{s}", "timestamp": stamps[s], "rotation": quat_z(HEADING), "translation": ep.tolist()})
        t["sample_data"].append({"token": f"sd-{s}", "sample_token": sample_of[s], "ego_pose_token": f"ep-{s}",
                                 "calibrated_sensor_token": "cs-lidar", "timestamp": stamps[s], "fileformat": "pcd",
                                 "is_key_frame": key, "height": 0, "width": 0, "filename": rel,
                                 "prev": f"sd-{s - 1}" if s else "", "next": f"sd-{s + 1}" if s + 1 < sweeps else ""})
    per_instance: dict[str, list[str]] = {}
    for k in keys:
        for inst, cat, attrs, (x, y, w, l, a) in boxes(k):
            token = f"ann-{inst}-{k}"
            per_instance.setdefault(inst, []).append(token)
            t["sample_annotation"].append({"token": token, "sample_token": f"sample-{k}", "instance_token": inst,
                                           "visibility_token": "4" if inst != "inst-ped" else "2",
                                           "attribute_tokens": [f"attr-{n}" for n in attrs], "translation": [x, y, 0.8],
                                           "size": [w, l, 1.6], "rotation": quat_z(a), "num_lidar_pts": 50, "num_radar_pts": 0})
    index = {r["token"]: r for r in t["sample_annotation"]}
    for inst, tokens in per_instance.items():
        for i, tok in enumerate(tokens):
            index[tok]["prev"] = tokens[i - 1] if i else ""
            index[tok]["next"] = tokens[i + 1] if i + 1 < len(tokens) else ""
        cat = next(c for n, c, _, _ in boxes(0) if n == inst)
        t["instance"].append({"token": inst, "category_token": f"cat-{cat}", "nbr_annotations": len(tokens),
                              "first_annotation_token": tokens[0], "last_annotation_token": tokens[-1]})
    for name, records in t.items():
        (tables / f"{name}.json").write_text(json.dumps(records))
    return root
