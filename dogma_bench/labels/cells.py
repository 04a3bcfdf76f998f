"""Static / dynamic cell labels from the whole occupancy sequence: the rise-and-fall rule.

The paper's observation (docs/labels.md): instead of trusting the filter's velocities, look at
each cell's occupancy probability over the whole sequence. A moving object makes it *rise and
then fall* (free, occupied, free again); static structure that is merely uncovered rises from
*unknown* and stays. So, per cell:

1. each frame is occupied (``P_O > occupied``), free (``P_O < free``) or unknown;
2. free stretches shorter than ``min_free_frames`` are ignored (a wall flickers to free for a
   frame under dropout or noise: that is not an object leaving);
3. an occupied stretch (unknown frames inside it are bridged) is dynamic when a kept free
   stretch borders it on either side: something arrived where the rig saw free ground, or
   left ground it then saw free. One without free ground on either side (seen since the start,
   or since it was uncovered, and until the end) is static;
4. a cell that is occupied in at least ``static_share`` of the frames it is observed in is
   static whatever the stretches say (the long-lived structure of the scene).

Labels per frame: 2 dynamic, 1 static (occupied, not dynamic), 0 free or unknown.
Written with numba because the rule is a scan along each cell's time series with look-back
and look-ahead, 36 864 cells × 100 frames at the small preset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from dogma_bench.conventions import occupancy_probability  # one home; re-exported for the label stages

__all__ = ["CellRule", "occupancy_probability", "label_cells", "naive_cells"]

FREE_OR_UNKNOWN, STATIC, DYNAMIC = 0, 1, 2


@dataclass(frozen=True)
class CellRule:
    """Thresholds of the rise-and-fall rule (``P_O`` is dimensionless, counts are frames).

    Attributes:
        occupied: ``P_O`` above which a cell is occupied in a frame (0.8: the filter leaves a
            decaying trail behind movers, which 0.7 still counts).
        free: ``P_O`` below which it is free (0.35).
        min_free_frames: shortest free stretch that counts as the object's absence (3 frames,
            0.3 s at 10 Hz: longer than a dropout flicker, shorter than a pedestrian's pass).
        static_share: occupied share of the observed frames that makes a cell static (0.8).
    """

    occupied: float = 0.8
    free: float = 0.35
    min_free_frames: int = 3
    static_share: float = 0.8

    def __post_init__(self) -> None:
        if not 0.0 < self.free < self.occupied < 1.0:
            raise ValueError(f"CellRule needs 0 < free < occupied < 1, got free={self.free}, occupied={self.occupied}")
        if not isinstance(self.min_free_frames, int) or self.min_free_frames < 1:
            raise ValueError(f"CellRule.min_free_frames must be a positive integer, got {self.min_free_frames!r}")
        if not 0.0 < self.static_share <= 1.0:
            raise ValueError(f"CellRule.static_share must lie in (0, 1], got {self.static_share}")


@numba.njit(cache=True, parallel=True)
def _rise_and_fall(states, min_free, static_share, out):
    """states int8 [T, N]: 1 occupied, -1 free, 0 unknown; out uint8 [T, N]."""
    T, N = states.shape
    for c in numba.prange(N):
        n_occ = 0
        n_obs = 0
        for t in range(T):
            s = states[t, c]
            if s != 0:
                n_obs += 1
            if s == 1:
                n_occ += 1
        if n_occ == 0:
            continue
        if n_occ >= static_share * n_obs:
            for t in range(T):
                if states[t, c] == 1:
                    out[t, c] = 1
            continue
        # kept free frames: inside a free stretch of at least min_free frames
        kept = np.zeros(T, np.bool_)
        t = 0
        while t < T:
            if states[t, c] == -1:
                u = t
                while u < T and states[u, c] == -1:
                    u += 1
                if u - t >= min_free:
                    for k in range(t, u):
                        kept[k] = True
                t = u
            else:
                t += 1
        # occupied stretches between kept free frames; unknown and short-free frames bridge them
        t = 0
        while t < T:
            if states[t, c] != 1:
                t += 1
                continue
            start = t
            end = t  # last occupied frame of the stretch
            u = t + 1
            while u < T and not kept[u]:
                if states[u, c] == 1:
                    end = u
                u += 1
            before = start > 0 and kept[start - 1]
            # the frames just before the stretch: free (kept) before any other occupied frame?
            if not before:
                k = start - 1
                while k >= 0 and not kept[k] and states[k, c] != 1:
                    k -= 1
                before = k >= 0 and kept[k]
            after = u < T and kept[u]
            label = 2 if (before or after) else 1
            for k in range(start, end + 1):
                if states[k, c] == 1:
                    out[k, c] = label
            t = u


def label_cells(p_occ: np.ndarray, rule: CellRule | None = None) -> np.ndarray:
    """Cell labels ``uint8 [T, rows, cols]`` (0 free/unknown, 1 static, 2 dynamic) from the whole
    sequence of occupancy probabilities ``p_occ`` ``[T, rows, cols]`` (ego-motion compensated)."""
    rule = rule or CellRule()
    p = np.asarray(p_occ, dtype=np.float32)
    if p.ndim != 3:
        raise ValueError(f"p_occ must be [T, rows, cols], got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"p_occ has {int((~np.isfinite(p)).sum())} NaN or inf values")
    T, rows, cols = p.shape
    states = np.zeros((T, rows * cols), np.int8)
    flat = p.reshape(T, -1)
    states[flat > rule.occupied] = 1
    states[flat < rule.free] = -1
    out = np.zeros((T, rows * cols), np.uint8)
    _rise_and_fall(states, rule.min_free_frames, rule.static_share, out)
    return out.reshape(T, rows, cols)


def naive_cells(dogma: np.ndarray, speed_threshold: float = 1.0, occupied: float = 0.8) -> np.ndarray:
    """The alternative the paper argues against: an occupied cell is dynamic when the filter's
    speed exceeds ``speed_threshold`` m/s, static otherwise."""
    p = occupancy_probability(dogma)
    speed = np.hypot(dogma[:, 2].astype(np.float32), dogma[:, 3].astype(np.float32))
    out = np.zeros(p.shape, np.uint8)
    occ = p > occupied
    out[occ] = STATIC
    out[occ & (speed > speed_threshold)] = DYNAMIC
    return out
