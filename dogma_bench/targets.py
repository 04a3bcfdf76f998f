"""Training targets from label boxes (``encode``) and boxes from network outputs (``decode``).

Per cell (docs/models.md): ``iou`` ``[120, rows, cols]``, the IoU between the label box whose
footprint contains the cell centre and each anchor placed at that cell centre; ``dw``, ``dl``
``[10, ...]``, the relative width and length offsets of that box from each anchor shape
(``w = w_s (1 + dw_s)``); ``dori`` ``[12, ...]``, its heading minus each anchor orientation, modulo
π in [−π/2, π/2); ``a_max`` ``[rows, cols]``, the largest of the ``iou`` values (``A(c)`` of the
loss); ``centre`` ``[2, ...]``, the box centre minus the cell centre (east, north; metres), the
target of the optional centre head; ``care`` ``[rows, cols]``, 0 on cells covered only by an
*ignored* box (truth too occluded to be scored, docs/scoring-protocol.md), 1 elsewhere. Cells
outside every box are all zeros (``care`` 1). ``decode`` takes the best anchor of each cell,
applies its offsets at the cell centre and merges by rotated-box NMS.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from dogma_bench.anchors import Anchors
from dogma_bench.grid import GridSpec
from dogma_bench.metrics import rotated_iou
from dogma_bench.geometry import rasterize_box

__all__ = ["DecodeParams", "encode", "decode", "wrap_half_turn"]


def wrap_half_turn(angle):
    """Radians modulo π, in [−π/2, π/2)."""
    return (np.asarray(angle) + np.pi / 2) % np.pi - np.pi / 2


def encode(boxes: np.ndarray, grid: GridSpec, anchors: Anchors, ignore: np.ndarray | None = None
           ) -> dict[str, np.ndarray]:
    """Targets of one frame from its boxes ``[K, 5]`` ``(x, y, width, length, yaw)``; ``ignore``
    ``[J, 5]``: boxes whose cells the loss leaves out (``care`` 0) unless a box of ``boxes`` covers them.

    A cell inside several boxes takes the one whose centre is nearest to the cell centre.
    """
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    S, O = len(anchors.shapes), len(anchors.orientations)
    shape = (grid.rows, grid.cols)
    out = {"iou": np.zeros((S * O, *shape), np.float32), "dw": np.zeros((S, *shape), np.float32),
           "dl": np.zeros((S, *shape), np.float32), "dori": np.zeros((O, *shape), np.float32),
           "a_max": np.zeros(shape, np.float32), "centre": np.zeros((2, *shape), np.float32),
           "care": np.ones(shape, np.float32)}
    if ignore is not None:
        for x, y, w, length, yaw in np.asarray(ignore, dtype=np.float64).reshape(-1, 5):
            mask = np.zeros(shape, bool)
            rasterize_box(mask, grid, x, y, w, length, yaw)
            out["care"][mask] = 0.0
    if len(boxes) == 0:
        return out
    xs, ys = grid.cell_centers()
    owner = np.full(shape, -1)
    best = np.full(shape, np.inf)
    for k, (x, y, w, length, yaw) in enumerate(boxes):
        mask = np.zeros(shape, bool)
        rasterize_box(mask, grid, x, y, w, length, yaw)
        d = np.hypot(xs - x, ys - y)
        take = mask & (d < best)
        owner[take] = k
        best[take] = d[take]
    table = anchors.table()  # [A, 3]: width, length, yaw
    for k in np.unique(owner[owner >= 0]):
        r, c = np.nonzero(owner == k)
        x, y, w, length, yaw = boxes[k]
        n = len(r)
        placed = np.column_stack([np.repeat(xs[r, c], len(table)), np.repeat(ys[r, c], len(table)),
                                  np.tile(table[:, 0], n), np.tile(table[:, 1], n), np.tile(table[:, 2], n)])
        iou = rotated_iou(placed, boxes[k : k + 1])[:, 0].reshape(n, len(table))
        out["iou"][:, r, c] = iou.T
        out["a_max"][r, c] = iou.max(axis=1)
        out["dw"][:, r, c] = ((w - anchors.shapes[:, 0]) / anchors.shapes[:, 0])[:, None]
        out["dl"][:, r, c] = ((length - anchors.shapes[:, 1]) / anchors.shapes[:, 1])[:, None]
        out["dori"][:, r, c] = wrap_half_turn(yaw - anchors.orientations)[:, None]
        out["centre"][0, r, c] = x - xs[r, c]
        out["centre"][1, r, c] = y - ys[r, c]
    out["care"][owner >= 0] = 1.0
    return out


def _nms(boxes: np.ndarray, scores: np.ndarray, iou_threshold: float, vote: bool = False
         ) -> tuple[np.ndarray, np.ndarray]:
    """Greedy rotated NMS: indices kept (best first) and their boxes.

    With ``vote`` a kept box's centre moves to the score²-weighted mean of the centres of the
    boxes it suppresses and its own ("box voting", Gidaris & Komodakis 2015). Every cell proposes
    a box at its own centre and scores it by its expected IoU with the object, so the cells
    around an object vote for its centre with sub-cell accuracy; size and heading stay the best
    cell's.
    """
    order = np.argsort(-scores, kind="stable")
    keep = []
    out = np.array(boxes, dtype=np.float64, copy=True)
    suppressed = np.zeros(len(boxes), bool)
    iou = rotated_iou(boxes, boxes) if len(boxes) else np.zeros((0, 0))
    for i in order:
        if suppressed[i]:
            continue
        keep.append(i)
        group = (iou[i] > iou_threshold) & ~suppressed
        group[i] = True
        if vote:
            w = scores[group] ** 2
            out[i, :2] = (boxes[group, :2] * w[:, None]).sum(axis=0) / w.sum()
        suppressed |= group
    keep = np.asarray(keep, dtype=np.int64)
    return keep, out[keep]


@dataclass
class DecodeParams:
    """How :func:`decode` turns outputs into boxes (the defaults are those every shipped number used).

    ``score_threshold``: lowest predicted IoU kept as a detection (low, so that the PR curve
    reaches high recall); ``nms_iou``: rotated IoU above which a lower-scored box is suppressed;
    ``max_candidates``: best cells per frame that enter the NMS (its cost grows with their square;
    ``None``: all); ``vote``: move each kept box's centre to the score-weighted centre of the cells
    it suppressed (box voting, see ``_nms``).
    """

    score_threshold: float = 0.1
    nms_iou: float = 0.1
    max_candidates: int | None = 400
    vote: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.score_threshold <= 1.0:
            raise ValueError(f"score_threshold must be in [0, 1], got {self.score_threshold!r}")
        if not 0.0 < self.nms_iou <= 1.0:
            raise ValueError(f"nms_iou must be in (0, 1], got {self.nms_iou!r}")
        if self.max_candidates is not None and self.max_candidates < 1:
            raise ValueError(f"max_candidates must be at least 1, got {self.max_candidates!r}")
        self.score_threshold, self.nms_iou = float(self.score_threshold), float(self.nms_iou)
        self.max_candidates = None if self.max_candidates is None else int(self.max_candidates)
        self.vote = bool(self.vote)

    def to_dict(self) -> dict:
        return asdict(self)


def decode(outputs: dict[str, np.ndarray], grid: GridSpec, anchors: Anchors, params: DecodeParams | None = None) -> np.ndarray:
    """Boxes ``[M, 6]`` ``(x, y, width, length, yaw, score)`` of one frame's outputs.

    ``outputs`` holds ``iou`` ``[A, rows, cols]``, ``dw``, ``dl`` ``[S, ...]``, ``dori`` ``[O, ...]``
    and, where the model has the optional head, ``centre`` ``[2, ...]`` (metres from the cell
    centre; without it a box sits on its cell's centre, as in the paper).
    The score of a cell is its best anchor's predicted IoU; ``params`` (default
    :class:`DecodeParams`) sets the threshold, the NMS and box voting.
    """
    params = params or DecodeParams()
    score_threshold, nms_iou, max_candidates, vote = params.score_threshold, params.nms_iou, params.max_candidates, params.vote
    iou = np.asarray(outputs["iou"])
    O = len(anchors.orientations)
    best = iou.argmax(axis=0)
    score = iou.max(axis=0)
    r, c = np.nonzero(score >= score_threshold)
    if max_candidates is not None and len(r) > max_candidates:
        top = np.argsort(-score[r, c], kind="stable")[:max_candidates]
        r, c = r[top], c[top]
    if len(r) == 0:
        return np.zeros((0, 6))
    a = best[r, c]
    s, o = a // O, a % O
    xs, ys = grid.cell_centers()
    w = anchors.shapes[s, 0] * (1.0 + np.asarray(outputs["dw"])[s, r, c])
    length = anchors.shapes[s, 1] * (1.0 + np.asarray(outputs["dl"])[s, r, c])
    yaw = wrap_half_turn(anchors.orientations[o] + np.asarray(outputs["dori"])[o, r, c])
    x, y = xs[r, c], ys[r, c]
    if outputs.get("centre") is not None:
        centre = np.asarray(outputs["centre"])
        x, y = x + centre[0, r, c], y + centre[1, r, c]
    boxes = np.column_stack([x, y, np.maximum(w, 0.0), np.maximum(length, 0.0), yaw])
    keep, kept = _nms(boxes, score[r, c], nms_iou, vote=vote)
    return np.column_stack([kept, score[r, c][keep]])
