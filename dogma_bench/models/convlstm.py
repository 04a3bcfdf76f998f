"""``convlstm``: the paper's CNN + ConvLSTM (Engel et al. 2018)."""

from __future__ import annotations

from dogma_bench.models.network import EncoderDecoder

__all__ = ["ConvLstmModel"]


class ConvLstmModel(EncoderDecoder):
    """Encoder–decoder with a stateful ConvLSTM at the coarsest resolution; the state is
    ``(h, c)``, each ``[B, lstm_channels, r', c']``, carried from call to call."""

    name = "convlstm"
    recurrent = True
