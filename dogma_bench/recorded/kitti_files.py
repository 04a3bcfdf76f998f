"""Reading KITTI's files: velodyne sweeps, oxts packets, calibration, timestamps, odometry poses.

Formats as the KITTI devkits document them (docs/recorded.md). Every reader refuses a malformed
file with a :class:`~dogma_bench.store.format.StoreError` that names the file, the line and the
field, so the CLI can answer with one ``error:`` line.
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import numpy as np

from dogma_bench.store.format import StoreError

__all__ = ["OXTS_FIELDS", "read_velodyne", "read_oxts", "read_calib", "calib_matrix", "read_timestamps", "read_odometry_poses",
           "png_width"]

# the 30 values of one oxts packet, in file order (the devkit's dataformat.txt)
OXTS_FIELDS = ("lat", "lon", "alt", "roll", "pitch", "yaw", "vn", "ve", "vf", "vl", "vu", "ax", "ay", "az", "af", "al", "au",
               "wx", "wy", "wz", "wf", "wl", "wu", "pos_accuracy", "vel_accuracy", "navstat", "numsats", "posmode", "velmode",
               "orimode")


def read_velodyne(path: Path, columns: int = 4) -> np.ndarray:
    """Points ``[N, columns]`` float32 of one ``.bin`` sweep (KITTI: ``x, y, z, reflectance``)."""
    try:
        data = np.fromfile(path, dtype=np.float32)
    except OSError as err:
        raise StoreError(f"{path}: cannot be read ({err.strerror})") from None
    if data.size % columns:
        names = "(x, y, z, intensity)" if columns == 4 else f"({columns} values)"
        raise StoreError(f"{path}: {data.size * 4} bytes is not a whole number of {names} float32 rows")
    points = data.reshape(-1, columns)
    bad = ~np.isfinite(points[:, :3])
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise StoreError(f"{path}: point {row} has a NaN or inf {'xyz'[col]} coordinate")
    return points


def _numbers(path: Path, line_no: int, text: str, names: tuple[str, ...]) -> list[float]:
    parts = text.split()
    if len(parts) < len(names):
        raise StoreError(f"{path}: line {line_no} has {len(parts)} values; expected {len(names)} ({names[len(parts)]} is missing)")
    out = []
    for name, value in zip(names, parts):
        try:
            out.append(float(value))
        except ValueError:
            raise StoreError(f"{path}: line {line_no}, field {name}: {value!r} is not a number") from None
    return out


def read_oxts(path: Path) -> np.ndarray:
    """The oxts packets of a file, float64 ``[lines, 30]`` (:data:`OXTS_FIELDS`)."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as err:
        raise StoreError(f"{path}: cannot be read ({err.strerror})") from None
    rows = [_numbers(path, i + 1, line, OXTS_FIELDS) for i, line in enumerate(lines) if line.strip()]
    if not rows:
        raise StoreError(f"{path}: no oxts packet in it")
    packets = np.asarray(rows, dtype=np.float64)
    for field in ("lat", "lon", "yaw"):
        k = OXTS_FIELDS.index(field)
        col = packets[:, k]
        if not np.isfinite(col).all():
            raise StoreError(f"{path}: line {int(np.flatnonzero(~np.isfinite(col))[0]) + 1}, field {field}: not finite")
    lat = packets[:, 0]
    if (np.abs(lat) >= 90).any():
        raise StoreError(f"{path}: line {int(np.flatnonzero(np.abs(lat) >= 90)[0]) + 1}, field lat: outside (-90, 90) degrees")
    return packets


def read_calib(path: Path) -> dict[str, np.ndarray]:
    """A calibration file as ``{name: numbers}``; both ``name: v ...`` and ``name v ...`` lines
    (the tracking benchmark writes ``R_rect`` and ``Tr_velo_cam`` without a colon). Lines that
    are not numbers (``calib_time``) are skipped."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as err:
        raise StoreError(f"{path}: cannot be read ({err.strerror})") from None
    out = {}
    for line in lines:
        head, sep, rest = line.partition(":")
        if not sep or " " in head.strip():
            head, _, rest = line.strip().partition(" ")
        try:
            out[head.strip()] = np.array([float(v) for v in rest.split()], dtype=np.float64)
        except ValueError:
            continue
    return out


def calib_matrix(calib: dict, path: Path, names: tuple[str, ...], shape: tuple[int, int]) -> np.ndarray:
    """The matrix stored under the first of ``names`` found, as a 4 x 4 homogeneous transform
    (3 x 3 and 3 x 4 matrices padded) or, for ``(3, 4)`` projections, as it is."""
    for name in names:
        if name in calib:
            values = calib[name]
            if values.size != shape[0] * shape[1]:
                raise StoreError(f"{path}: field {name} has {values.size} numbers; expected {shape[0] * shape[1]} ({shape[0]} x {shape[1]})")
            m = values.reshape(shape)
            if shape == (3, 4) and name.startswith("P"):
                return m
            out = np.eye(4)
            out[: shape[0], : shape[1]] = m
            return out
    raise StoreError(f"{path}: field {' or '.join(names)} is missing")


def read_timestamps(path: Path) -> np.ndarray:
    """Seconds since the first stamp, float64 ``[lines]``, from ``YYYY-MM-DD HH:MM:SS.fffffffff`` lines."""
    try:
        lines = [l.strip() for l in Path(path).read_text().splitlines() if l.strip()]
    except OSError as err:
        raise StoreError(f"{path}: cannot be read ({err.strerror})") from None
    stamps = []
    for i, line in enumerate(lines):
        day, _, frac = line.partition(".")
        try:
            base = datetime.strptime(day, "%Y-%m-%d %H:%M:%S")
            sub = float("0." + frac) if frac else 0.0
            if frac and not frac.isdigit():
                raise ValueError
        except ValueError:
            raise StoreError(f"{path}: line {i + 1}, field timestamp: {line!r} is not 'YYYY-MM-DD HH:MM:SS.fraction'") from None
        stamps.append(base.timestamp() + sub)
    if not stamps:
        raise StoreError(f"{path}: no timestamps in it")
    t = np.asarray(stamps, dtype=np.float64)
    t -= t[0]
    back = np.flatnonzero(np.diff(t) <= 0)
    if back.size:
        raise StoreError(f"{path}: line {int(back[0]) + 2}, field timestamp: not later than the line before it")
    return t


def read_odometry_poses(path: Path, frames: int) -> np.ndarray:
    """Ego world poses ``[frames, 3]`` from a KITTI odometry ``poses.txt`` (the 3 x 4 pose of
    camera 0 per line): ``x = t_z``, ``y = -t_x`` (forward and left of the first frame),
    ``yaw = atan2(-r_02, r_22)``; the camera-to-velodyne offset (~0.3 m) is ignored."""
    try:
        rows = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except ValueError as err:
        raise StoreError(f"{path}: not a poses file of numbers ({err})") from None
    except OSError as err:
        raise StoreError(f"{path}: cannot be read ({err})") from None
    if rows.shape[1] != 12:
        raise StoreError(f"{path}: each line must hold 12 numbers (a 3 x 4 pose), found {rows.shape[1]}")
    if len(rows) < frames:
        raise StoreError(f"{path}: {len(rows)} poses for {frames} frames; give one pose per frame")
    rows = rows[:frames]
    return np.stack([rows[:, 11], -rows[:, 3], np.arctan2(-rows[:, 2], rows[:, 10])], axis=1)


def png_width(path: Path) -> int | None:
    """Width in pixels from a PNG's header (None if the file is not a PNG)."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n":
        return None
    return int.from_bytes(head[16:20], "big")
