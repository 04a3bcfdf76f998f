"""The fixed conventions every stage shares (docs/conventions.md), each with one home here.

Nothing in this module knows any stage: the simulator, the filter, the store, the labels, the
models and the scoring all import their constants from it.
"""

from __future__ import annotations

__all__ = ["BOX_COLUMNS", "CHANNELS", "CLASSES", "DEFAULT_CODE", "DEFAULT_TEAM", "MIN_VISIBILITY", "NAIVE_MODEL",
           "occupancy_probability"]

#: the DOGMa channels, in this order (masses in [0, 1]; velocities m/s; variances m^2/s^2)
CHANNELS = ("m_occ", "m_free", "v_east", "v_north", "var_v_east", "var_v_north", "cov_v_en")

#: the road-user classes, in this order (detection is class-agnostic; classes are breakdowns)
CLASSES = ("pedestrian", "cyclist", "car")

#: a box row: centre (m, grid frame), width across and length along the heading (m), yaw (rad CCW from east)
BOX_COLUMNS = ("x", "y", "width", "length", "yaw")

#: truth boxes less visible than this are hardly visible: ignored by scoring, not counted by label quality
MIN_VISIBILITY = 0.3

#: a prediction set's meta block when its maker names no team or code link (docs/predictions.md)
DEFAULT_TEAM = "dogma-bench"
DEFAULT_CODE = "https://pypi.org/project/dogma-bench/"
#: the reference predictor's model name (dogma_bench.naive) in prediction sets and on the leaderboard
NAIVE_MODEL = "naive-velocity"


def occupancy_probability(state):
    """``P_O = 0.5 · m_occ + 0.5 · (1 − m_free)`` of DOGMa states ``[..., C, rows, cols]`` (``m_occ``, ``m_free`` first).

    Computed in float32 (float64 input stays float64), so float16 states read from a store and
    float32 states from the filter give the same values as the filter's own float32 arithmetic.
    """
    import numpy as np  # here, not at the top: the command line reads these constants at start-up

    state = np.asarray(state)
    dtype = np.result_type(state.dtype, np.float32)
    m_occ = state[..., 0, :, :].astype(dtype, copy=False)
    m_free = state[..., 1, :, :].astype(dtype, copy=False)
    return 0.5 * m_occ + 0.5 * (1.0 - m_free)
