"""The encoder–decoder both baselines share (Hoermann et al. 2018; Engel et al. 2018).

Full-resolution stem, four strided encoder stages (factors and widths per preset, see
:data:`~dogma_bench.models.blocks.ARCHITECTURES`), an optional ConvLSTM at the coarsest
resolution, deconvolutions mirroring the encoder with skip connections, dropout, five heads.
Frames of a window go through the convolutions together (``B * T`` images); only the ConvLSTMs
step through time, so a CNN-only model treats every frame alone. The recurrent path's layout is
the ``memory`` option (:data:`~dogma_bench.models.blocks.MEMORY_LAYOUTS`; ``paper`` by default).
"""

from __future__ import annotations

from typing import Any

import torch
from torch import nn

from dogma_bench.models.blocks import (MEMORY_LAYOUTS, MULTISCALE_SKIPS, ConvLSTMCell, DecoderStage, EncoderStage, Heads,
                                       architecture, scale_input)
from dogma_bench.models.interface import GridModel, ModelOutput

__all__ = ["EncoderDecoder"]


class EncoderDecoder(GridModel):
    """``recurrent=False``: the CNN-only baseline; ``True``: CNN + ConvLSTM.

    Options: ``dropout`` (0.1, the paper's rate), ``lstm_channels`` (default: the deepest encoder
    width, 512 at paper scale), ``lstm_kernel`` (per preset; 5 at paper scale); beyond the paper
    (both off by default, the paper's network): ``centre_offsets`` adds the optional ``centre``
    head, ``log_sizes`` regresses the size offsets in log space (:class:`~dogma_bench.models.blocks.Heads`);
    ``memory`` (recurrent models) the layout of the recurrent path. The state is ``(h, c)`` of
    the one ConvLSTM, or with ``multiscale`` a tuple of one ``(h, c)`` per ConvLSTM, coarsest first.
    """

    recurrent = False

    def __init__(self, preset: str = "small", in_channels: int = 7, dropout: float = 0.1,
                 lstm_channels: int | None = None, lstm_kernel: int | None = None, centre_offsets: bool = False,
                 log_sizes: bool = False, memory: str = "paper"):
        arch = architecture(preset)
        if isinstance(in_channels, bool) or not isinstance(in_channels, int) or in_channels < 1:
            raise ValueError(f"in_channels must be a positive integer, got {in_channels!r}")
        if not 0.0 <= float(dropout) < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {dropout!r}")
        options: dict[str, Any] = {"dropout": float(dropout)}
        if centre_offsets or log_sizes:  # only then: the paper's network keeps the config it always had
            options.update(centre_offsets=bool(centre_offsets), log_sizes=bool(log_sizes))
        if memory not in MEMORY_LAYOUTS:
            raise ValueError(f"memory must be one of {', '.join(MEMORY_LAYOUTS)}, got {memory!r}")
        if self.recurrent:
            lstm_channels = int(lstm_channels or arch["widths"][-1])
            lstm_kernel = int(lstm_kernel or arch["lstm_kernel"])
            options.update(lstm_channels=lstm_channels, lstm_kernel=lstm_kernel)
            if memory != "paper":  # only then: the paper's layout keeps the config it always had
                options["memory"] = memory
        self.memory = memory if self.recurrent else None
        super().__init__(preset=preset, in_channels=in_channels, **options)
        stem, widths, strides = arch["stem"], arch["widths"], arch["strides"]
        self.stem = nn.Sequential(nn.Conv2d(in_channels, stem, 3, padding=1), nn.ReLU(inplace=True))
        chans = [stem, *widths]
        self.encoder = nn.ModuleList(EncoderStage(chans[i], chans[i + 1], strides[i]) for i in range(len(widths)))
        deepest = widths[-1]
        if self.recurrent:
            normed = memory != "paper"
            forget = 3.0 if normed else 1.0
            self.lstm = ConvLSTMCell(deepest, lstm_channels, lstm_kernel, forget_bias=forget, norm=normed)
            deepest = lstm_channels
            if memory == "multiscale":
                # the skips of encoder stages -2, -3 (the next-coarsest scales), read through a ConvLSTM of their width
                self.skip_lstms = nn.ModuleList(ConvLSTMCell(chans[-2 - k], chans[-2 - k], 3, forget_bias=forget, norm=True)
                                                for k in range(MULTISCALE_SKIPS))
        self.bottleneck_drop = nn.Dropout2d(dropout)
        dec_in = [deepest, *widths[::-1][1:]]
        self.decoder = nn.ModuleList(
            DecoderStage(dec_in[i], chans[len(widths) - 1 - i], chans[len(widths) - 1 - i], strides[len(widths) - 1 - i])
            for i in range(len(widths)))
        self.heads = Heads(stem, dropout, centre=bool(centre_offsets), log_sizes=bool(log_sizes))
        self._init_weights()

    def _init_weights(self) -> None:
        # He initialisation for the ReLU convolutions: PyTorch's default shrinks the signal layer
        # by layer, so that at the start the deep (and recurrent) path barely reaches the heads
        lstm_gates = [m.gates for m in self.modules() if isinstance(m, ConvLSTMCell)]
        for module in self.modules():
            if isinstance(module, (nn.Conv2d, nn.ConvTranspose2d)) and module is not self.heads.out \
                    and module not in lstm_gates:
                nn.init.kaiming_normal_(module.weight, nonlinearity="relu")
                nn.init.zeros_(module.bias)

    def forward(self, x: torch.Tensor, state: Any = None) -> tuple[ModelOutput, Any]:
        """``x`` ``[B, T, C, rows, cols]`` -> (outputs per frame, state after the last frame)."""
        if x.dim() != 5:
            raise ValueError(f"x must be [B, T, C, rows, cols], got shape {tuple(x.shape)}")
        B, T = x.shape[:2]
        h = self.stem(scale_input(x).flatten(0, 1))
        skips = [h]
        for stage in self.encoder:
            h = stage(h)
            skips.append(h)
        if self.recurrent:
            cells = [self.lstm, *getattr(self, "skip_lstms", [])]
            states = [state] if len(cells) == 1 else list(state or [None] * len(cells))
            h, states[0] = self._through_time(self.lstm, h, states[0], B, T)
            for k, cell in enumerate(cells[1:]):
                skips[-2 - k], states[1 + k] = self._through_time(cell, skips[-2 - k], states[1 + k], B, T)
            state = states[0] if len(cells) == 1 else tuple(states)
        h = self.bottleneck_drop(h)
        for stage, skip in zip(self.decoder, skips[-2::-1]):
            h = stage(h, skip)
        return self.heads(h, B, T), (state if self.recurrent else None)

    @staticmethod
    def _through_time(cell: ConvLSTMCell, h: torch.Tensor, state: Any, B: int, T: int) -> tuple[torch.Tensor, Any]:
        """Features ``[B * T, C, r, c]`` stepped through ``cell`` frame by frame from ``state``."""
        h = h.reshape(B, T, *h.shape[1:])
        steps = []
        for t in range(T):
            y, state = cell(h[:, t], state)
            steps.append(y)
        return torch.stack(steps, dim=1).flatten(0, 1), state
