"""The one interface every model sits behind: :class:`GridModel`, :class:`ModelOutput`, the registry.

A model maps a window of DOGMa frames ``x`` ``[B, T, C, rows, cols]`` (channels in the store's
order, docs/conventions.md) to per-cell outputs for every frame, and carries a recurrent state across
calls so that running a sequence frame by frame gives the same output as one long window::

    out, state = model(x[:, :4])
    out2, state = model(x[:, 4:], state)   # == model(x)[0] sliced at frames 4..

Heads (docs/models.md), all ``[B, T, K, rows, cols]``:

- ``static`` (K = 1): probability that the cell is *static occupied* (the paper's occupancy
  probability of static regions), in [0, 1];
- ``iou`` (K = 120): expected IoU between the object at the cell and each anchor, in [0, 1];
- ``dw``, ``dl`` (K = 10): relative width / length offsets per anchor shape;
- ``dori`` (K = 12): heading offset per anchor orientation, radians.

Optional heads (:data:`OPTIONAL_HEADS`; ``None`` when a model has none, the decoder uses them
where present):

- ``centre`` (K = 2): the offset (east, north) in metres from the cell centre to the centre of
  the object at the cell, so that a box need not sit on a cell centre (beyond the paper).

Models are found by name in :mod:`dogma_bench.models.registry` (the built-ins, installed plugins
through the entry-point group ``dogma_bench.models``, and ``package.module:Class`` wherever a
model name is accepted); this module knows none of them.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import torch
from torch import nn

from dogma_bench.errors import DogmaBenchError

__all__ = ["CONTRACT_RULES", "HEADS", "OPTIONAL_HEADS", "ModelError", "ModelOutput", "GridModel", "check_output", "check_state",
           "contract_error", "run_model"]

#: head name -> channels, for 10 anchor shapes x 12 orientations
HEADS = {"static": 1, "iou": 120, "dw": 10, "dl": 10, "dori": 12}
#: optional head name -> channels (a model may leave them None)
OPTIONAL_HEADS = {"centre": 2}
#: heads that are probabilities (a sigmoid's output): the decoder reads them as scores in [0, 1]
PROBABILITY_HEADS = ("static", "iou")

#: the plugin contract, one line per rule (docs/models.md, "The plugin contract", states them in full)
CONTRACT_RULES = {
    "constructor": "cls(preset=..., in_channels=..., dropout=...) builds the model; any other argument has a default",
    "config": "config() returns {preset, in_channels, options} as JSON, and cls(preset=, in_channels=, **options) "
              "rebuilds the same weights' shapes",
    "forward": "forward(x, state=None) returns (ModelOutput, state)",
    "heads": "every head is a floating-point tensor [B, T, K, rows, cols] for any rows, cols; static and iou in [0, 1]; "
             "the optional centre head (K = 2) is None or such a tensor",
    "state": "state is None, a tensor, or a tuple / list / dict of them, given back unchanged on the next call",
}


class ModelError(DogmaBenchError, ValueError):
    """A model name, plugin, checkpoint or output is unusable; the message says what to change."""


def contract_error(model_name: str, rule: str, detail: str) -> ModelError:
    """The one message for a model that breaks rule ``rule`` of the plugin contract."""
    return ModelError(f"model {model_name!r} breaks the plugin contract, rule {rule!r} "
                      f"({CONTRACT_RULES[rule]}; docs/models.md): {detail}")


@dataclass
class ModelOutput:
    """Per-cell outputs of a window, each ``[B, T, K, rows, cols]`` (see the module docstring)."""

    static: torch.Tensor
    iou: torch.Tensor
    dw: torch.Tensor
    dl: torch.Tensor
    dori: torch.Tensor
    centre: torch.Tensor | None = None

    def heads(self) -> dict[str, torch.Tensor]:
        """The heads the model gives (optional ones left out where None)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}

    def frames(self, start: int, stop: int) -> "ModelOutput":
        """The outputs of frames ``start:stop`` of the window."""
        return ModelOutput(**{k: v[:, start:stop] for k, v in self.heads().items()})

    def frame(self, b: int, t: int) -> dict[str, Any]:
        """One frame as NumPy arrays ``[K, rows, cols]`` (``static`` as ``[rows, cols]``)."""
        out = {k: v[b, t].detach().float().cpu().numpy() for k, v in self.heads().items()}
        out["static"] = out["static"][0]
        return out


class GridModel(nn.Module):
    """Base class of every model. Subclasses implement :meth:`forward`.

    Constructor contract (what :func:`create_model` calls, :data:`CONTRACT_RULES`, docs/models.md):
    ``cls(preset=..., in_channels=..., dropout=..., **options)`` where ``preset`` is ``tiny``,
    ``small`` or ``paper``, ``in_channels`` the number of input channels (7, or 2 for the
    masses-only variant) and ``dropout`` the training run's rate. ``config()`` returns the
    arguments given to ``GridModel.__init__`` (JSON-serialisable), so that a checkpoint can
    rebuild the model.
    """

    name: str = "unnamed"

    def __init__(self, preset: str = "small", in_channels: int = 7, **options: Any):
        super().__init__()
        self.preset = preset
        self.in_channels = in_channels
        self.options = dict(options)

    def config(self) -> dict:
        return {"preset": self.preset, "in_channels": self.in_channels, "options": dict(self.options)}

    def forward(self, x: torch.Tensor, state: Any = None) -> tuple[ModelOutput, Any]:  # pragma: no cover
        raise NotImplementedError


def check_output(output: Any, x: torch.Tensor, model_name: str = "model") -> ModelOutput:
    """Check a model's output against its input ``[B, T, C, rows, cols]``; returns it.

    A wrong type or shape raises :class:`ModelError` naming the head, the expected and the actual
    shape.
    """
    if not isinstance(output, ModelOutput):
        raise contract_error(model_name, "forward", f"it returned {type(output).__name__} where a ModelOutput goes")
    B, T, _, rows, cols = x.shape
    for head, k in HEADS.items():
        value = getattr(output, head)
        expected = (B, T, k, rows, cols)
        if not isinstance(value, torch.Tensor):
            raise contract_error(model_name, "heads", f"head {head!r} is {type(value).__name__}, expected a tensor of "
                                 f"shape {expected}")
        if tuple(value.shape) != expected:
            raise contract_error(model_name, "heads", f"head {head!r} has shape {tuple(value.shape)}, expected {expected}")
        if not value.is_floating_point():
            raise contract_error(model_name, "heads", f"head {head!r} has dtype {value.dtype}, expected float32")
    for head, k in OPTIONAL_HEADS.items():
        value = getattr(output, head)
        expected = (B, T, k, rows, cols)
        if value is None:
            continue
        if not isinstance(value, torch.Tensor) or tuple(value.shape) != expected or not value.is_floating_point():
            got = tuple(value.shape) if isinstance(value, torch.Tensor) else type(value).__name__
            raise contract_error(model_name, "heads", f"optional head {head!r} is {got}, expected None or a floating-point "
                                 f"tensor of shape {expected}")
    for head in PROBABILITY_HEADS:
        value = getattr(output, head).detach()
        low, high = float(value.min()), float(value.max())
        if not (0.0 <= low and high <= 1.0):  # NaN fails too
            raise contract_error(model_name, "heads", f"head {head!r} has values in [{low:.3g}, {high:.3g}], outside "
                                 "[0, 1]: end it with a sigmoid")
    return output


def check_state(state: Any, model_name: str = "model") -> Any:
    """Check the state a model returns (rule ``state`` of the contract); returns it."""
    if state is None or isinstance(state, torch.Tensor):
        return state
    if isinstance(state, (tuple, list)):
        for item in state:
            check_state(item, model_name)
        return state
    if isinstance(state, dict):
        for item in state.values():
            check_state(item, model_name)
        return state
    raise contract_error(model_name, "state", f"forward returned a state of type {type(state).__name__}")


def run_model(model: GridModel, x: torch.Tensor, state: Any = None) -> tuple[ModelOutput, Any]:
    """Call a model and check its output (what the trainer and the predictor use)."""
    name = getattr(getattr(model, "module", model), "name", type(model).__name__)  # DDP wraps the model
    result = model(x, state)
    if not (isinstance(result, tuple) and len(result) == 2):
        raise contract_error(name, "forward", f"it returned {type(result).__name__}")
    return check_output(result[0], x, name), check_state(result[1], name)
