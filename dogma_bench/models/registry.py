"""Model names: the built-in models, registered plugins, entry points and ``package.module:Class``.

The registry sits above the models it names (it imports the built-ins; they do not import it), so
that importing a model never runs the registry and the registry never waits on a half-imported
model.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from typing import Any, Callable

from dogma_bench.models.cnn import CnnModel
from dogma_bench.models.convlstm import ConvLstmModel
from dogma_bench.models.interface import GridModel, ModelError

__all__ = ["ENTRY_POINT_GROUP", "register_model", "model_class", "available_models", "create_model"]

ENTRY_POINT_GROUP = "dogma_bench.models"
#: name -> class: the built-ins, then whatever :func:`register_model` adds
_REGISTRY: dict[str, type] = {CnnModel.name: CnnModel, ConvLstmModel.name: ConvLstmModel}


def register_model(name: str) -> Callable[[type], type]:
    """Class decorator: make a :class:`GridModel` subclass available as ``name``."""

    def wrap(cls: type) -> type:
        if not (isinstance(cls, type) and issubclass(cls, GridModel)):
            raise TypeError(f"@register_model({name!r}) needs a GridModel subclass, got {cls!r}")
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"model name {name!r} is already registered by {_REGISTRY[name].__module__}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return wrap


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def available_models() -> list[str]:
    """Registered and installed (entry point) model names."""
    return sorted(set(_REGISTRY) | set(_entry_points()))


def _import_class(spec: str) -> type:
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ModelError(f"model {spec!r}: cannot import module {module_name!r} ({err}); "
                         "check the spelling and that the package is installed") from None
    try:
        obj = module
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ModelError(f"model {spec!r}: module {module_name!r} has no attribute {attr!r}") from None
    return obj


def model_class(name: str) -> type:
    """The class behind a model name, an entry point, or ``package.module:Class``."""
    if not isinstance(name, str) or not name.strip():
        raise ModelError("a model name must be a non-empty string such as 'convlstm' or 'package.module:Class'")
    if ":" in name:
        cls = _import_class(name)
    elif name in _REGISTRY:
        cls = _REGISTRY[name]
    elif name in _entry_points():
        try:
            cls = _entry_points()[name].load()
        except Exception as err:  # a broken plugin must not take the CLI down with a traceback
            raise ModelError(f"model {name!r}: its entry point failed to load ({type(err).__name__}: {err})") from None
    else:
        raise ModelError(f"unknown model {name!r}; available: {', '.join(available_models())}, "
                         "or give package.module:Class")
    if not (isinstance(cls, type) and issubclass(cls, GridModel)):
        raise ModelError(f"model {name!r} is {cls!r}, not a dogma_bench.models.GridModel subclass")
    return cls


def create_model(name: str, preset: str = "small", in_channels: int = 7, **options: Any) -> GridModel:
    """Build an (untrained) model by name for a grid preset."""
    cls = model_class(name)
    try:
        model = cls(preset=preset, in_channels=in_channels, **options)
    except (TypeError, ValueError) as err:
        raise ModelError(f"model {name!r} cannot be built with preset={preset!r}, in_channels={in_channels}, "
                         f"options={options}: {err}") from None
    if not getattr(model, "name", None) or model.name == "unnamed":
        model.name = name
    return model
