"""Building blocks: the input scaling, encoder and decoder stages, the heads, a stateful ConvLSTM.

The ConvLSTM is our own: the common public implementations run a whole sequence per call and
drop the state, and online use (one frame per call, state carried) is what the benchmark needs.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

from dogma_bench.choices import MEMORY_LAYOUTS
from dogma_bench.models.interface import HEADS, OPTIONAL_HEADS, ModelOutput

__all__ = ["ARCHITECTURES", "MEMORY_LAYOUTS", "scale_input", "EncoderStage", "DecoderStage", "Heads", "ConvLSTMCell", "architecture"]

#: per preset: stem width (full resolution), per-stage downsampling factors and widths, ConvLSTM
#: channels and kernel. ``paper`` is the paper's network (docs/models.md): 901 -> 301 -> 101 -> 51 -> 26 with a 5x5
#: ConvLSTM of 512 channels at 26 x 26.
ARCHITECTURES = {
    "tiny": {"stem": 8, "strides": (2, 2, 2, 2), "widths": (16, 24, 32, 48), "lstm_kernel": 3},
    "small": {"stem": 16, "strides": (2, 2, 2, 2), "widths": (24, 32, 48, 64), "lstm_kernel": 3},
    "paper": {"stem": 32, "strides": (3, 3, 2, 2), "widths": (64, 128, 256, 512), "lstm_kernel": 5},
}


#: skip connections (counted from the coarsest) that ``multiscale`` runs through a ConvLSTM
MULTISCALE_SKIPS = 2


def architecture(preset: str) -> dict:
    if preset not in ARCHITECTURES:
        raise ValueError(f"unknown preset {preset!r}; choose one of {', '.join(ARCHITECTURES)}")
    return ARCHITECTURES[preset]


def scale_input(x: torch.Tensor) -> torch.Tensor:
    """Bring the seven DOGMa channels to comparable ranges (fixed, not learned).

    Masses stay in [0, 1]; velocities (m/s) are divided by 5; variances and the covariance
    (m²/s², up to hundreds in unknown cells) go through ``sign · log1p(|·|)``. Inputs with another
    number of channels (the masses-only variant) are passed through.
    """
    if x.shape[-3] != 7:
        return x
    masses, vel, var = x[..., 0:2, :, :], x[..., 2:4, :, :], x[..., 4:7, :, :]
    return torch.cat([masses, vel / 5.0, torch.sign(var) * torch.log1p(var.abs())], dim=-3)


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Conv2d:
    # kernel 3, padding 1: a stride-s stage maps n cells to ceil(n / s) (901 -> 301 -> 101 -> 51 -> 26)
    return nn.Conv2d(cin, cout, 3, stride=stride, padding=1)


class EncoderStage(nn.Sequential):
    """Strided convolution then a 3x3 convolution, each with ReLU."""

    def __init__(self, cin: int, cout: int, stride: int):
        super().__init__(_conv(cin, cout, stride), nn.ReLU(inplace=True), _conv(cout, cout), nn.ReLU(inplace=True))


class DecoderStage(nn.Module):
    """Deconvolution mirroring an encoder stage, cropped to the skip's size, joined with it, conv."""

    def __init__(self, cin: int, cskip: int, cout: int, stride: int):
        super().__init__()
        self.up = nn.ConvTranspose2d(cin, cout, kernel_size=stride, stride=stride)
        self.fuse = nn.Sequential(_conv(cout + cskip, cout), nn.ReLU(inplace=True))

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        up = F.relu(self.up(x))
        up = up[..., : skip.shape[-2], : skip.shape[-1]]  # ceil-mode strides leave at most s-1 extra cells
        return self.fuse(torch.cat([up, skip], dim=1))


class Heads(nn.Module):
    """1x1 convolutions to the five heads; sigmoid on ``static`` and ``iou``.

    ``log_sizes``: the size heads regress ``log(w / w_s)`` and give ``dw = exp(·) − 1`` (the
    relative offset the interface defines; the log is clamped to ±4, a factor of 55), which keeps
    a car's offset from a pedestrian anchor on the scale of the others. ``centre``: a sixth head
    of two channels, the object's centre offset in metres (:data:`~dogma_bench.models.interface.OPTIONAL_HEADS`).
    """

    def __init__(self, cin: int, dropout: float, centre: bool = False, log_sizes: bool = False):
        super().__init__()
        self.drop = nn.Dropout2d(dropout)
        self.names = dict(HEADS, **({"centre": OPTIONAL_HEADS["centre"]} if centre else {}))
        self.log_sizes = log_sizes
        self.out = nn.Conv2d(cin, sum(self.names.values()), 1)

    def forward(self, x: torch.Tensor, batch: int, frames: int) -> ModelOutput:
        y = self.out(self.drop(x))
        y = y.reshape(batch, frames, *y.shape[1:])
        parts = dict(zip(self.names, torch.split(y, list(self.names.values()), dim=2)))
        parts["static"] = torch.sigmoid(parts["static"])
        parts["iou"] = torch.sigmoid(parts["iou"])
        if self.log_sizes:
            parts["dw"] = torch.expm1(parts["dw"].clamp(-4.0, 4.0))
            parts["dl"] = torch.expm1(parts["dl"].clamp(-4.0, 4.0))
        return ModelOutput(**parts)


class ConvLSTMCell(nn.Module):
    """Convolutional LSTM cell (Shi et al. 2015) with the state ``(h, c)`` passed in and out.

    ``forward(x [B, C, H, W], state) -> (h, (h, c))``; a ``None`` state is zeros. The forget
    gate's bias starts at ``forget_bias`` (1: memory is kept early in training; 3 keeps about 95 %
    of the cell per frame). ``norm``: the input is group-normalised first (groups of
    ``C / gcd(8, C)`` channels, learned scale and shift), so that features of any scale leave the
    gates out of saturation.
    """

    def __init__(self, cin: int, hidden: int, kernel: int = 3, forget_bias: float = 1.0, norm: bool = False):
        super().__init__()
        self.hidden = hidden
        if norm:
            self.norm = nn.GroupNorm(math.gcd(8, cin), cin)
        self.gates = nn.Conv2d(cin + hidden, 4 * hidden, kernel, padding=kernel // 2)
        with torch.no_grad():
            bound = 1.0 / math.sqrt((cin + hidden) * kernel * kernel)
            self.gates.weight.uniform_(-bound, bound)
            self.gates.bias.zero_()
            self.gates.bias[hidden : 2 * hidden] = forget_bias  # gate order: input, forget, output, cell

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor] | None = None):
        if state is None:
            zeros = x.new_zeros(x.shape[0], self.hidden, *x.shape[-2:])
            state = (zeros, zeros)
        h, c = state
        if hasattr(self, "norm"):
            x = self.norm(x)
        i, f, o, g = torch.chunk(self.gates(torch.cat([x, h], dim=1)), 4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, (h, c)
