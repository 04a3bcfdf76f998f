"""Anchors: 10 box shapes fitted to the data set's label boxes × 12 orientations = 120 anchors.

The paper's "optimized anchors" (docs/models.md): k-means over the label boxes' (width, length)
with the distance ``1 − IoU`` of the two shapes centred and aligned (so big and small boxes weigh
alike, unlike Euclidean distance on sizes), orientations every 15° over [0°, 180°) (a box is
symmetric under a half turn). Anchor ``a`` is shape ``a // 12`` at orientation ``a % 12``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Anchors", "ORIENTATIONS", "ANCHORS_ATTR", "shape_iou", "fit_anchor_shapes", "default_anchors", "fit_store_anchors",
           "save_anchor_picture", "store_anchors"]

ORIENTATIONS = np.deg2rad(np.arange(12) * 15.0)
#: the store's root attribute that holds the fitted anchors (``Anchors.to_dict`` + ``fitted_on``, ``boxes``)
ANCHORS_ATTR = "anchors"


def shape_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU ``[N, K]`` of shapes ``a`` ``[N, 2]`` and ``b`` ``[K, 2]`` (width, length), centred and aligned."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 2)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 2)
    inter = np.minimum(a[:, None, 0], b[None, :, 0]) * np.minimum(a[:, None, 1], b[None, :, 1])
    union = (a[:, 0] * a[:, 1])[:, None] + (b[:, 0] * b[:, 1])[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def fit_anchor_shapes(sizes: np.ndarray, k: int = 10, seed: int = 0, iterations: int = 100) -> np.ndarray:
    """k-means with the ``1 − IoU`` distance; returns ``[k, 2]`` (width, length), by area.

    Seeded k-means++ initialisation; each centre moves to the median of its members (robust to
    the odd huge box); stops when no assignment changes.
    """
    sizes = np.asarray(sizes, dtype=np.float64).reshape(-1, 2)
    if len(sizes) < k:
        raise ValueError(f"fitting {k} anchor shapes needs at least {k} boxes, got {len(sizes)}")
    if not np.isfinite(sizes).all() or (sizes <= 0).any():
        raise ValueError("box sizes must be finite and positive")
    rng = np.random.default_rng(seed)
    centres = [sizes[rng.integers(len(sizes))]]
    for _ in range(1, k):
        d = 1.0 - shape_iou(sizes, np.asarray(centres)).max(axis=1)
        p = d**2
        centres.append(sizes[rng.choice(len(sizes), p=p / p.sum()) if p.sum() > 0 else rng.integers(len(sizes))])
    centres = np.asarray(centres)
    assign = np.full(len(sizes), -1)
    for _ in range(iterations):
        new = np.argmax(shape_iou(sizes, centres), axis=1)
        if np.array_equal(new, assign):
            break
        assign = new
        for j in range(k):
            members = sizes[assign == j]
            if len(members):
                centres[j] = np.median(members, axis=0)
    return centres[np.argsort(centres[:, 0] * centres[:, 1], kind="stable")]


@dataclass(frozen=True)
class Anchors:
    """``shapes`` ``[S, 2]`` (width, length in metres) × ``orientations`` ``[O]`` (radians)."""

    shapes: np.ndarray
    orientations: np.ndarray = field(default_factory=lambda: ORIENTATIONS.copy())

    @property
    def count(self) -> int:
        return len(self.shapes) * len(self.orientations)

    def table(self) -> np.ndarray:
        """``[S*O, 3]`` rows (width, length, yaw) in anchor order (shape-major)."""
        s = np.repeat(self.shapes, len(self.orientations), axis=0)
        o = np.tile(self.orientations, len(self.shapes))
        return np.column_stack([s, o])

    def to_dict(self) -> dict:
        return {"shapes": np.asarray(self.shapes).round(6).tolist(), "orientations_deg": np.rad2deg(self.orientations).round(6).tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> "Anchors":
        return cls(np.asarray(d["shapes"], dtype=np.float64), np.deg2rad(np.asarray(d["orientations_deg"], dtype=np.float64)))


def default_anchors() -> Anchors:
    """Hand-set shapes spanning pedestrians, cyclists and cars, for data without label boxes yet."""
    shapes = np.array([[0.45, 0.35], [0.55, 0.45], [0.6, 0.6], [0.6, 1.2], [0.65, 1.75],
                       [0.8, 2.0], [1.6, 3.6], [1.8, 4.2], [1.9, 4.8], [2.1, 5.5]])
    return Anchors(shapes)


def store_anchors(store) -> Anchors:
    """The anchors fitted to a data set (``dogma-bench anchors``), or the default shapes."""
    fitted = store.attrs.get(ANCHORS_ATTR) if hasattr(store, "attrs") else None
    return Anchors.from_dict(fitted) if fitted else default_anchors()


def fit_store_anchors(path: str, split: str = "train", k: int = 10) -> tuple[Anchors, np.ndarray]:
    """Fit ``k`` shapes to the label boxes of ``split`` of the store at ``path`` and store them with it.

    Returns the anchors and the fitted box sizes ``[N, 2]`` (width, length, metres).
    """
    import pandas as pd

    from dogma_bench.errors import DogmaBenchError
    from dogma_bench.store import open_store
    from dogma_bench.store.write import update_root_attrs

    store = open_store(path)
    seqs = store.split(split)
    boxes = pd.concat([store.label_boxes(s) for s in seqs], ignore_index=True) if seqs else pd.DataFrame()
    if len(boxes) < k:
        raise DogmaBenchError(f"the {split} split of {path!r} has {len(boxes)} label boxes; fitting {k} shapes needs more "
                              "(run dogma-bench label?)")
    sizes = boxes[["width", "length"]].to_numpy()
    anchors = Anchors(fit_anchor_shapes(sizes, k=k))
    update_root_attrs(path, {ANCHORS_ATTR: {**anchors.to_dict(), "fitted_on": split, "boxes": int(len(boxes))}})
    return anchors, sizes


def save_anchor_picture(anchors: Anchors, sizes: np.ndarray, path: str, label: str = "label boxes") -> None:
    """Draw the anchor shapes over the box sizes they were fitted to (width against length), as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 5))
    ax.scatter(sizes[:, 0], sizes[:, 1], s=2, alpha=0.2, color="gray", label=f"{len(sizes)} {label}")
    ax.scatter(anchors.shapes[:, 0], anchors.shapes[:, 1], s=60, color="#d62728", marker="x", label="anchor shapes")
    ax.set(xlabel="width [m]", ylabel="length [m]", title="Anchor shapes: k-means with 1 - IoU")
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=140, bbox_inches="tight")
    plt.close(fig)
