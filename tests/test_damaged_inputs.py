"""Damaged files (a corrupted chunk, a codec error, a file cut short) in prediction sets, stores and
checkpoints: one ``error:`` line naming the file, exit code 2, no traceback."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import pytest

from dogma_bench.cli import main
from dogma_bench.evaluate.reference import naive_prediction_set
from dogma_bench.pipeline import build_store
from dogma_bench.sim import load_recipe
from dogma_bench.store import open_store
from tests.conftest import DATASETS

BASELINES = Path(__file__).resolve().parents[1] / "baselines"


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    work = tmp_path_factory.mktemp("damage")
    store_path = work / "tiny.zarr"
    recipe = load_recipe(DATASETS / "tiny.toml")  # one sequence, in the test split
    recipe = dataclasses.replace(recipe, splits=dataclasses.replace(recipe.splits, val=0.0, test=1.0))
    build_store(recipe, store_path, sequences=1, workers=1, progress=False)
    store = open_store(store_path)
    pred = work / "naive.zarr"
    naive_prediction_set(store, "test", out=pred)
    return work, store_path, pred, store.split("test")[0]


def _damage(path: Path, how: str) -> None:
    data = path.read_bytes()
    if how == "garbage":  # the header kept, every byte after it flipped
        data = data[:8] + bytes(255 - b for b in data[8:])
    else:  # cut short
        data = data[: len(data) // 2]
    path.write_bytes(data)


def _copy(src: Path, dst: Path) -> Path:
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(src, dst)
    return dst


def _expect_error(capsys, argv, damaged: Path) -> None:
    code = main(argv)
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert code == 2, captured.err
    assert len(lines) == 1 and lines[0].startswith("error: "), captured.err
    assert str(damaged) in lines[0] and "Traceback" not in captured.err + captured.out


@pytest.mark.parametrize("how", ["garbage", "truncate"])
@pytest.mark.parametrize("part", ["dynamic chunk", "box column chunk", "column metadata"])
def test_damaged_prediction_set(clean, capsys, tmp_path, how, part):
    work, store_path, pred, seq = clean
    bad = _copy(pred, tmp_path / "bad.zarr")
    target = {"dynamic chunk": max((bad / "dynamic" / seq / "c").rglob("0")),  # the sequence's last chunk of frames
              "box column chunk": bad / "boxes" / "x" / "c" / "0",
              "column metadata": bad / "boxes" / "y" / "zarr.json"}[part]
    _damage(target, how)
    _expect_error(capsys, ["evaluate", str(bad), "--data", str(store_path), "--out", str(tmp_path / "r")], target)
    assert not (tmp_path / "r" / "metrics.json").exists()


@pytest.mark.parametrize("how", ["garbage", "truncate"])
@pytest.mark.parametrize("part", ["dogma chunk", "truth column", "label cells", "array metadata"])
def test_damaged_store(clean, capsys, tmp_path, how, part):
    work, store_path, pred, seq = clean
    bad = _copy(store_path, tmp_path / "bad.zarr")
    group = bad / "sequences" / seq
    target = {"dogma chunk": group / "dogma" / "c" / "1" / "0" / "0" / "0",
              "truth column": group / "truth" / "boxes" / "x" / "c" / "0",
              "label cells": group / "labels" / "cells" / "c" / "2" / "0" / "0",
              "array metadata": group / "truth" / "cells" / "zarr.json"}[part]
    _damage(target, how)
    against = "labels" if part == "label cells" else "truth"
    _expect_error(capsys, ["evaluate", str(pred), "--data", str(bad), "--against", against, "--out", str(tmp_path / "r")],
                  target)
    if part == "dogma chunk":  # the same for every reader of the store
        _expect_error(capsys, ["predict-naive", "--data", str(bad), "--out", str(tmp_path / "p.zarr")], target)
        assert not (tmp_path / "p.zarr").exists()


@pytest.mark.parametrize("how", ["garbage", "truncate"])
def test_damaged_checkpoint(clean, capsys, tmp_path, how):
    work, store_path, _, _ = clean
    bad = tmp_path / "model.pt"
    shutil.copyfile(BASELINES / "cnn" / "model.pt", bad)
    _damage(bad, how)
    _expect_error(capsys, ["predict", "--checkpoint", str(bad), "--data", str(store_path), "--out", str(tmp_path / "p.zarr")],
                  bad)
    assert not (tmp_path / "p.zarr").exists()
