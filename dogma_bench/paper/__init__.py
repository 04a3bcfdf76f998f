"""The paper's published ROC and precision–recall curves, shipped as package data (``SOURCE.md``).

Engel et al. (ITSC 2018), read off the paper's figures: real Ulm data, a reference to draw
beside ours, never a score of ours. Each curve is a float64 array ``[N, 2]``: ``(fpr, tpr)`` for
``roc_*``, ``(recall, precision)`` for ``precision_recall_*``.
"""

from __future__ import annotations

from importlib import resources

import numpy as np

__all__ = ["PAPER_CURVES", "paper_curves"]

#: the curves shipped in this package, by name (the CSV file's stem)
PAPER_CURVES = ("precision_recall_convlstm", "precision_recall_cnn", "roc_convlstm")


def paper_curves() -> dict[str, np.ndarray]:
    """Every curve of :data:`PAPER_CURVES`, read from the package's CSV files (one header row)."""
    folder = resources.files(__name__)
    out = {}
    for name in PAPER_CURVES:
        with resources.as_file(folder / f"{name}.csv") as path:
            out[name] = np.loadtxt(path, delimiter=",", skiprows=1)
    return out
