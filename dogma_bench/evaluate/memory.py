"""The memory gain of a recurrent model: its scores online minus its scores with no memory.

Two prediction sets of one checkpoint on one data set and split: the *online* set (the state
carried through each whole sequence, ``meta.reset_state_every`` absent) and its *ablated* twin
(``dogma-bench predict --reset-state-every 1``: the state reset to zero before every frame).
:func:`check_ablated_pair` refuses any other pair; :func:`memory_gain` compares their scores
(as :func:`dogma_bench.evaluate.run.score_prediction_set` gives them) on the same bootstrap
resamples of the split's sequences: per metric the gain ``online - reset`` with the paired
interval of that difference and the share of resamples in which online is higher
(:func:`dogma_bench.metrics.bootstrap.paired_difference`). Meaning and use: ``docs/scoring.md``.
"""

from __future__ import annotations

from dogma_bench.errors import DogmaBenchError
from dogma_bench.evaluate.columns import read_path
from dogma_bench.metrics.bootstrap import paired_difference
from dogma_bench.numbers import is_number

__all__ = ["AblationError", "ABLATED_RESET", "GAIN_METRICS", "check_ablated_pair", "is_ablated", "memory_gain"]

#: the ablated twin's ``reset_state_every``: the state reset before every frame
ABLATED_RESET = 1

#: per metric of the gain: where its value and its bootstrap replicates sit in a set's scores
GAIN_METRICS: dict[str, tuple[tuple, tuple]] = {
    "ap": (("detection", "ap"), ("detection", "bootstrap", "ap_replicates")),
    "occluded_recall": (("detection", "occluded_recall"), ("detection", "bootstrap", "occluded_recall_replicates")),
    "occlusion_survival": (("tracking", "occlusion", "survival"), ("tracking", "occlusion", "survival_replicates")),
    "auc": (("segmentation", "auc"), ("segmentation", "bootstrap", "auc_replicates")),
}
_RESAMPLES = ("unit", "sequences", "resamples", "seed", "level")


class AblationError(DogmaBenchError):
    """Two prediction sets that are not a model online and the same model reset every frame."""


def is_ablated(meta: dict) -> bool:
    """The set was predicted with the state reset before every frame."""
    return meta.get("reset_state_every") == ABLATED_RESET


def _short(sha) -> str:
    return f"{str(sha)[:12]}…"


def check_ablated_pair(online: dict, ablated: dict, online_name: str, ablated_name: str) -> None:
    """Refuse (:class:`AblationError`, one line naming the sets and the fix) unless the meta
    blocks ``online`` and ``ablated`` are one checkpoint on one data set and split, ``online``
    with its state carried and ``ablated`` reset before every frame."""
    reset = ablated.get("reset_state_every")
    if reset != ABLATED_RESET:
        how = "without --reset-state-every (its state carried)" if reset is None else f"with --reset-state-every {reset}"
        raise AblationError(f"the ablated set {ablated_name!r} was predicted {how}; the memory ablation resets the state "
                            "before every frame: predict it with `dogma-bench predict ... --reset-state-every 1`")
    if online.get("reset_state_every") is not None:
        raise AblationError(f"the online set {online_name!r} was predicted with --reset-state-every "
                            f"{online['reset_state_every']}; the memory gain compares the state carried through whole "
                            "sequences with no state: predict it without --reset-state-every")
    for field, what in (("checkpoint_sha256", "checkpoint"), ("data_fingerprint", "data set"), ("split", "split")):
        a, b = online.get(field), ablated.get(field)
        if a != b:
            shown = (_short(a), _short(b)) if field != "split" else (repr(a), repr(b))
            raise AblationError(f"the ablated set {ablated_name!r} is of another {what} than {online_name!r} "
                                f"({field} {shown[1]} against {shown[0]}); both must be predictions of one checkpoint on "
                                "one data set and split, one of them with --reset-state-every 1")


def _same_resamples(online: dict, ablated: dict) -> int | None:
    """The number of resampled sequences where both sets were scored on the same resamples, else None."""
    a, b = read_path(online, ("detection", "bootstrap")), read_path(ablated, ("detection", "bootstrap"))
    if not isinstance(a, dict) or not isinstance(b, dict) or any(a.get(k) != b.get(k) for k in _RESAMPLES):
        return None
    units = a.get("sequences")
    return units if isinstance(units, int) and units >= 2 else None


def memory_gain(online: dict, ablated: dict) -> dict:
    """The memory gain from the scores of the online set and of its ablated twin.

    Returns ``{"reset_state_every": 1, "ap": {...}, "occluded_recall": {...},
    "occlusion_survival": {...}, "auc": {...}}`` (the keys of :data:`GAIN_METRICS`), each metric's block holding ``online`` and ``reset`` (the
    two scores), ``gain`` (online - reset; None where either is missing), ``gain_interval`` (the
    paired bootstrap interval of the difference over the split's sequences: the same resamples
    for both sets) and ``probability_positive`` (the share of resamples where online is higher,
    ties one half); the last two None without replicates (a split of one sequence).
    """
    units = _same_resamples(online, ablated)
    out: dict = {"reset_state_every": ABLATED_RESET}
    for key, (value_path, replicates_path) in GAIN_METRICS.items():
        a, b = read_path(online, value_path), read_path(ablated, value_path)
        block = {"online": a, "reset": b, "gain": float(a - b) if is_number(a) and is_number(b) else None,
                 "gain_interval": None, "probability_positive": None}
        ra, rb = read_path(online, replicates_path), read_path(ablated, replicates_path)
        if units is not None and block["gain"] is not None and isinstance(ra, list) and isinstance(rb, list) \
                and len(ra) == len(rb):
            paired = paired_difference(rb, ra, units=units)  # b - a of the helper: online - reset
            block["gain_interval"], block["probability_positive"] = paired["interval"], paired["probability_b_better"]
        out[key] = block
    return out
