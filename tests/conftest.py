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


def refused_in_one_line(capsys, argv: list[str], *needles: str) -> str:
    """Run the CLI on ``argv`` and require a refusal: exit code 2, one ``error:`` line on stderr
    holding every one of ``needles``, no traceback. Returns the line."""
    from dogma_bench.cli import main

    code = main(argv)
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert code == 2, captured.err + captured.out
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    assert "Traceback" not in captured.err + captured.out
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]
