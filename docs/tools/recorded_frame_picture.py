"""An imported frame beside its raw points, from a synthetic KITTI tracking sequence (makes docs/recorded-frame.png).

    .venv/bin/python docs/tools/recorded_frame_picture.py --out docs/recorded-frame.png

The sequence is the one the tests write (``tests/kitti_layouts.py``: a wall, a car, a
pedestrian and a truck, the ground, a drive at 5 m/s heading 30°), in the tracking layout with
oxts, calib and label_02; it is imported at the small grid like a real one. Left: the last
sweep's points seen from above (grey: ground returns, black: the height band), image 2's field
of view. Right: P_O of that frame, the label_02 boxes (truth) in green, where nothing was
annotated (outside the camera's view, the don't-care wedge, the truck) hatched.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from dogma_bench.recorded.kitti import KITTI_SCAN, import_kitti  # noqa: E402
from dogma_bench.recorded.kitti_files import read_velodyne  # noqa: E402
from dogma_bench.sim.geometry import box_corners  # noqa: E402
from dogma_bench.store import open_store  # noqa: E402
from tests.kitti_layouts import write_tracking  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="docs/recorded-frame.png")
    parser.add_argument("--frames", type=int, default=15)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        training, drive = write_tracking(Path(tmp), frames=args.frames)
        out = Path(tmp) / "t.zarr"
        import_kitti(training, str(out), grid="small")
        store = open_store(out)
        seq = store.sequences[0]
        t = args.frames - 1
        dogma = store.dogma(seq, slice(t, t + 1))[0]
        care = store.truth_care(seq)[t]
        truth = store.truth_boxes(seq)
        truth = truth[truth["frame"] == t]
        fov = store.group(seq).attrs["recorded"]["field_of_view"]["degrees"]
        pts = read_velodyne(training / "velodyne" / "0000" / f"{t:06d}.bin")
        yaw = float(store.ego_pose(seq)[t, 2])
    g = store.grid
    half = g.width / 2
    c, s = np.cos(yaw), np.sin(yaw)
    gx, gy = c * pts[:, 0] - s * pts[:, 1], s * pts[:, 0] + c * pts[:, 1]  # the sweep turned into the grid's axes
    h = pts[:, 2] + KITTI_SCAN.sensor_height
    band = (h >= KITTI_SCAN.band_low) & (h <= KITTI_SCAN.band_high)
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 5.6), constrained_layout=True)
    a.scatter(gx[~band], gy[~band], s=0.3, c="0.7", label="ground returns")
    a.scatter(gx[band], gy[band], s=0.6, c="k", label="height band (0.43-2.73 m)")
    for side in (-1, 1):
        ang = yaw + side * np.deg2rad(fov / 2)
        a.plot([0, 30 * np.cos(ang)], [0, 30 * np.sin(ang)], color="tab:blue", lw=1)
    a.set_title(f"raw sweep {t} seen from above (synthetic drive), image 2's {fov:.0f}° view in blue", fontsize=9)
    a.legend(loc="lower left", fontsize=8, markerscale=10)
    p_o = 0.5 * dogma[0] + 0.5 * (1.0 - dogma[1])
    b.imshow(p_o, origin="lower", cmap="gray_r", vmin=0, vmax=1, extent=(-half, half, -half, half))
    b.contourf(*g.cell_centers(), (~care).astype(float), levels=[0.5, 1.5], colors="none", hatches=["////"])
    for row in truth.itertuples():
        corners = box_corners(row.x, row.y, row.width, row.length, row.yaw)
        b.fill(corners[:, 0], corners[:, 1], fill=False, edgecolor="tab:green", lw=1.5)
        b.text(row.x, row.y + 1.2, f"{row.cls} {row.track_id}", color="tab:green", fontsize=8, ha="center")
    b.set_title(f"imported frame {t}: P_O, label_02 truth (green), not annotated (hatched)", fontsize=9)
    for ax in (a, b):
        ax.set_xlim(-half, half)
        ax.set_ylim(-half, half)
        ax.set_aspect("equal")
        ax.annotate("", xy=(3 * c, 3 * s), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 2})
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
    fig.savefig(args.out, dpi=80)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
