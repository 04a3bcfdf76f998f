"""Models behind one interface: the CNN-only baseline, the CNN + ConvLSTM, and plugins."""

from dogma_bench.models.interface import HEADS, GridModel, ModelError, ModelOutput, check_output, run_model
from dogma_bench.models.registry import ENTRY_POINT_GROUP, available_models, create_model, model_class, register_model

__all__ = ["ENTRY_POINT_GROUP", "HEADS", "GridModel", "ModelError", "ModelOutput", "available_models", "check_output",
           "create_model", "model_class", "register_model", "run_model", "load_checkpoint", "save_checkpoint"]


def __getattr__(name):
    if name in ("load_checkpoint", "save_checkpoint"):
        from dogma_bench.models import checkpoint

        return getattr(checkpoint, name)
    raise AttributeError(name)
