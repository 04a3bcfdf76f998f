"""The scoring harness: prediction sets, validation, metrics per model, reports."""

from dogma_bench.evaluate.predictions import PredictionError, PredictionSet, read_predictions, validate_predictions, write_predictions
from dogma_bench.evaluate.run import evaluate, score_prediction_set

__all__ = ["PredictionError", "PredictionSet", "evaluate", "read_predictions", "score_prediction_set", "validate_predictions", "write_predictions"]
