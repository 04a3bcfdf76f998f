"""The two cases of "no return is not free space", drawn from synthetic sweeps (makes docs/no-return.png).

    .venv/bin/python docs/tools/no_return_picture.py --out docs/no-return.png

Left: a scan with a 90° field of view (a camera-view KITTI frame) of a wall all round: outside
the view nothing is known. Right: a 360° scan with a dark car 8 m ahead that returns nothing;
the ground in front of it returns up to 7.5 m. Top row: what the old rule (no return = free to
the maximum range) made of them; bottom row: the measurement grid now.
"""

from __future__ import annotations

import argparse

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Rectangle

from dogma_bench.dogma.sensor_model import measurement_grid
from dogma_bench.grid import GridSpec
from dogma_bench.recorded.scan import ScanConfig, points_to_scan
from dogma_bench.scan import ScanFrame

H = 1.73
GRID = GridSpec(120, 120, 0.25)


def _ground(r_max: float, n: int, rng) -> np.ndarray:
    r = np.sqrt(rng.uniform(2.6**2, r_max**2, n))
    a = rng.uniform(-np.pi, np.pi, n)
    return np.stack([r * np.cos(a), r * np.sin(a), np.full(n, -H)], axis=1)


def _cases(rng):
    a = np.linspace(-np.pi, np.pi, 7200, endpoint=False)
    wall = np.stack([12 * np.cos(a), 12 * np.sin(a), np.zeros_like(a)], axis=1)
    fov_pts = np.concatenate([wall, _ground(12.0, 40000, rng)])
    ground = _ground(20.0, 80000, rng)
    bearing = np.degrees(np.arctan2(ground[:, 1], ground[:, 0]))
    dark = ground[~((np.abs(bearing) < 10.0) & (np.hypot(ground[:, 0], ground[:, 1]) > 7.5))]
    return [("90° field of view, a wall all round", fov_pts, ScanConfig(sensor_height=H, fov_deg=90.0)),
            ("a dark car 8 m ahead returns nothing", dark, ScanConfig(sensor_height=H))]


def _p_occ(scan) -> np.ndarray:
    occ, free = measurement_grid(scan, GRID)
    return 0.5 * occ + 0.5 * (1.0 - free)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/no-return.png")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    fig, axes = plt.subplots(2, 2, figsize=(9, 9), constrained_layout=True)
    half = GRID.width / 2
    for col, (title, pts, cfg) in enumerate(_cases(rng)):
        scan = points_to_scan(pts, cfg, np.zeros(3))
        if cfg.fov_deg < 360:  # the old importer had no field of view: every other azimuth read "no return"
            old_cfg = ScanConfig(sensor_height=H)
            seen = np.abs(np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))) <= cfg.fov_deg / 2
            full = points_to_scan(pts[seen], old_cfg, np.zeros(3))
            old = ScanFrame(sensor=full.sensor, pose=full.pose, ranges=full.ranges)
        else:
            old = ScanFrame(sensor=scan.sensor, pose=scan.pose, ranges=scan.ranges)
        for row, (label, s) in enumerate((("before: no return = free to 100 m", old), ("now: unknown (grey) where nothing passed", scan))):
            ax = axes[row, col]
            ax.imshow(_p_occ(s), origin="lower", cmap="gray_r", vmin=0, vmax=1, extent=(-half, half, -half, half))
            ax.plot(0, 0, marker=">", color="tab:red", markersize=10)
            if col == 1:  # where the dark car stands
                ax.add_patch(Rectangle((8.0, -0.9), 4.5, 1.8, fill=False, edgecolor="tab:blue", linewidth=1.5))
            ax.set_title(f"{title}\n{label}", fontsize=9)
            ax.set_xlabel("x east (m)")
            ax.set_ylabel("y north (m)")
    fig.suptitle("P_O of one synthetic sweep (white free, black occupied, grey unknown)", fontsize=10)
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
