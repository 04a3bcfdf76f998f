"""Shared fixtures: small simulated sequences, made once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from dogma_bench.sim import Recipe, load_recipe, simulate

ROOT = Path(__file__).resolve().parents[1]
DATASETS = ROOT / "datasets"


@pytest.fixture(scope="session")
def small_recipe() -> Recipe:
    return load_recipe(DATASETS / "small.toml")


@pytest.fixture(scope="session")
def small_sequence(small_recipe):
    """60 frames (6 s) of the default recipe."""
    return simulate(small_recipe, seed=3, frames=60)
