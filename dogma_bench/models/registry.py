"""Model names: the built-in models, registered plugins, entry points and ``package.module:Class``.

A ``package.module:Class`` path imports (runs) that module, so it is resolved only for a name the
user typed (``train --model``, ``predict --model``); a name read from a file must be
:func:`is_installed_model` (see :func:`dogma_bench.models.checkpoint.load_checkpoint`).

The registry sits above the models it names (it imports the built-ins; they do not import it), so
that importing a model never runs the registry and the registry never waits on a half-imported
model.
"""

from __future__ import annotations

import importlib
import inspect
import json
from importlib import metadata
from typing import Any, Callable

from dogma_bench.models.cnn import CnnModel
from dogma_bench.models.convlstm import ConvLstmModel
from dogma_bench.models.interface import GridModel, ModelError, contract_error

__all__ = ["ENTRY_POINT_GROUP", "register_model", "model_class", "available_models", "is_installed_model", "create_model",
           "build_model", "check_model_config", "accepts"]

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


def is_installed_model(name: object) -> bool:
    """Whether ``name`` is a built-in, registered or installed (entry point) model: one that can be
    named without importing a module the name itself points to. A name read from a file (a
    checkpoint) is resolved only when this holds, or when the user typed the same name."""
    return isinstance(name, str) and (name in _REGISTRY or name in _entry_points())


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
    """The class behind a model name: a registered one, an entry point, or ``package.module:Class``
    (imported: only for names the user typed, see :func:`is_installed_model`)."""
    if not isinstance(name, str) or not name.strip():
        raise ModelError("a model name must be a non-empty string such as 'convlstm' or 'package.module:Class'")
    if name in _REGISTRY:
        cls = _REGISTRY[name]
    elif name in _entry_points():
        try:
            cls = _entry_points()[name].load()
        except Exception as err:  # a broken plugin must not take the CLI down with a traceback
            raise ModelError(f"model {name!r}: its entry point failed to load ({type(err).__name__}: {err})") from None
    elif ":" in name:
        cls = _import_class(name)
    else:
        raise ModelError(f"unknown model {name!r}; available: {', '.join(available_models())}, "
                         "or give package.module:Class")
    if not (isinstance(cls, type) and issubclass(cls, GridModel)):
        raise ModelError(f"model {name!r} is {cls!r}, not a dogma_bench.models.GridModel subclass")
    return cls


def create_model(name: str, preset: str = "small", in_channels: int = 7, **options: Any) -> GridModel:
    """Build an (untrained) model by name for a grid preset."""
    return build_model(model_class(name), name, preset, in_channels, options)


def build_model(cls: type, name: str, preset: str, in_channels: int, options: dict) -> GridModel:
    """``cls(preset=, in_channels=, **options)``, checked against the constructor rule of the
    plugin contract; ``name`` is the model's name for messages and for ``model.name``."""
    arguments = {"preset": preset, "in_channels": in_channels, **options}
    try:
        signature = inspect.signature(cls.__init__)
    except (TypeError, ValueError):  # a constructor written in C: nothing to check up front
        signature = None
    if signature is not None and not any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values()):
        refused = [k for k in arguments if k not in signature.parameters]
        if refused:
            raise contract_error(name, "constructor", f"{cls.__name__}.__init__ does not take "
                                 f"{', '.join(map(repr, refused))}")
    try:
        model = cls(**arguments)
    except TypeError as err:
        raise contract_error(name, "constructor", f"{cls.__name__}({', '.join(f'{k}={v!r}' for k, v in arguments.items())}) "
                             f"failed: {err}") from None
    except ValueError as err:
        raise ModelError(f"model {name!r} cannot be built with preset={preset!r}, in_channels={in_channels}, "
                         f"options={options}: {err}") from None
    if not isinstance(getattr(model, "options", None), dict):
        raise contract_error(name, "config", f"{cls.__name__}.__init__ does not call GridModel.__init__ "
                             "(super().__init__(preset=preset, in_channels=in_channels, ...))")
    if not getattr(model, "name", None) or model.name == "unnamed":
        model.name = name
    return model


def accepts(name: str, options: dict) -> bool:
    """Whether model ``name``'s constructor names every one of ``options`` (a ``**kwargs`` one does not count)."""
    try:
        parameters = inspect.signature(model_class(name).__init__).parameters
    except (TypeError, ValueError):
        return False
    return all(k in parameters for k in options)


def check_model_config(model: GridModel, name: str) -> dict:
    """Check that ``model.config()`` can rebuild ``model`` (rule ``config`` of the contract): a
    JSON-serialisable ``{preset, in_channels, options}`` from which :func:`create_model` makes a
    model whose weights have the same names and shapes. Returns the config."""
    config = model.config()
    if not (isinstance(config, dict) and {"preset", "in_channels", "options"} <= set(config)
            and isinstance(config["options"], dict)):
        raise contract_error(name, "config", f"config() returned {config!r}")
    try:
        json.dumps(config)
    except (TypeError, ValueError) as err:
        raise contract_error(name, "config", f"config() is not JSON-serialisable ({err})") from None
    import torch

    with torch.random.fork_rng(devices=[]):  # the rebuild must not shift the run's random numbers
        rebuilt = create_model(name, preset=config["preset"], in_channels=config["in_channels"], **config["options"])
    ours = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    theirs = {k: tuple(v.shape) for k, v in rebuilt.state_dict().items()}
    if ours != theirs:
        differ = sorted(k for k in set(ours) | set(theirs) if ours.get(k) != theirs.get(k))
        raise contract_error(name, "config", f"the model rebuilt from config() {config} differs in "
                             f"{', '.join(differ[:3])}: pass every architecture argument to GridModel.__init__")
    return config
