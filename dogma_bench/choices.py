"""The named choices of the training and model options, in one torch-free place.

The library checks its configs against these tuples and the command line offers exactly them
(``dogma_bench.cli.options.choices``), without importing torch to list them.
"""

from __future__ import annotations

__all__ = ["BPTT_MODES", "CHANNEL_SETS", "LOSSES", "LR_SCHEDULES", "MEMORY_LAYOUTS", "OCCLUDED_LABELS", "SCORE_FORMS",
           "SUPERVISIONS", "WITHHOLD_REGIONS"]

#: the DOGMa channels a model reads, by name (``--channels``)
CHANNEL_SETS = {
    "all": ("m_occ", "m_free", "v_east", "v_north", "var_v_east", "var_v_north", "cov_v_en"),
    "masses": ("m_occ", "m_free"),
}
#: what label boxes marked ``occluded`` (carried through a gap, unseen) become in a window
OCCLUDED_LABELS = ("ignore", "positive")
#: what the targets can come from (``dogma-bench train --supervision``)
SUPERVISIONS = ("labels", "truth")
LOSSES = ("balanced", "paper")
#: the balanced loss's score term: the paper's weighted squared error, or cross-entropy
SCORE_FORMS = ("paper", "bce")
LR_SCHEDULES = ("constant", "cosine")
BPTT_MODES = ("windows", "stateful")
WITHHOLD_REGIONS = ("frame", "square")
#: the recurrent path's layouts (``memory`` option, docs/models.md): ``paper``, one ConvLSTM at the
#: coarsest resolution fed the raw encoder features; ``normed``, the same with its input
#: group-normalised and the forget gate's bias at 3; ``multiscale``, normed ConvLSTMs also on the
#: two coarsest skip connections, which the decoder then reads through them (no skip of those
#: scales bypasses the memory)
MEMORY_LAYOUTS = ("paper", "normed", "multiscale")
