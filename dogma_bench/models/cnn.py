"""``cnn``: the single-frame CNN baseline (Hoermann et al. 2018, the paper's "old" approach)."""

from __future__ import annotations

from dogma_bench.models.network import EncoderDecoder

__all__ = ["CnnModel"]


class CnnModel(EncoderDecoder):
    """Encoder–decoder without memory: every frame is processed alone; the state stays ``None``."""

    name = "cnn"
    recurrent = False
