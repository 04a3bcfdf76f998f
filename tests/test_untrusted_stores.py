"""Hostile stores: malformed root attributes, resource bombs, names leaving the store and links
out of it, a crop beyond the grid; each one ``error:`` line naming the store, exit code 2, no
traceback, nothing written."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import pytest

from dogma_bench.pipeline import build_store
from dogma_bench.sim import load_recipe
from dogma_bench.store import open_store
from tests.conftest import DATASETS, refused_in_one_line


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> Path:
    """A real labelled tiny store: two sequences of 9 frames (train and test)."""
    path = tmp_path_factory.mktemp("untrusted-store") / "tiny.zarr"
    recipe = load_recipe(DATASETS / "tiny.toml")
    recipe = dataclasses.replace(recipe, frames=9, splits=dataclasses.replace(recipe.splits, val=0.0, test=0.5))
    build_store(recipe, path, sequences=2, workers=1, progress=False)
    return path


def _copy(clean: Path, tmp_path: Path) -> Path:
    bad = tmp_path / "bad.zarr"
    shutil.copytree(clean, bad)
    return bad


def _set_attrs(store: Path, **changes) -> None:
    meta = json.loads((store / "zarr.json").read_text())
    meta["attributes"].update(changes)
    (store / "zarr.json").write_text(json.dumps(meta))


def _attrs(clean: Path) -> dict:
    return json.loads((clean / "zarr.json").read_text())["attributes"]


#: case -> (attribute changes made from the clean attributes, what the message names)
MALFORMED = {
    "grid rows a string": (lambda a: {"grid": {**a["grid"], "rows": "64"}}, "grid.rows"),
    "grid rows negative": (lambda a: {"grid": {**a["grid"], "rows": -64}}, "grid.rows"),
    "grid of 10**6 x 10**6 cells": (lambda a: {"grid": {**a["grid"], "rows": 10**6, "cols": 10**6}}, "memory budget"),
    "resolution zero": (lambda a: {"grid": {**a["grid"], "resolution": 0}}, "grid.resolution"),
    "sequence ../x": (lambda a: {"sequences": [*a["sequences"], "../x"]}, "'../x'"),
    "sequence /abs": (lambda a: {"sequences": [*a["sequences"], "/etc"]}, "'/etc'"),
    "sequence twice": (lambda a: {"sequences": a["sequences"] * 2}, "twice"),
    "split naming an unknown sequence": (lambda a: {"splits": {**a["splits"], "test": ["seq-99999"]}}, "splits.test"),
    "dt zero": (lambda a: {"dt": 0.0}, "'dt'"),
    "dt negative": (lambda a: {"dt": -0.1}, "'dt'"),
    "unknown channel": (lambda a: {"channels": ["m_occ", "bogus"]}, "channels"),
    "channels a string": (lambda a: {"channels": "m_occ"}, "channels"),
    "anchors malformed": (lambda a: {"anchors": {"shapes": [[1, 2]], "orientations_deg": [0]}}, "anchors.shapes"),
    "format_version a string": (lambda a: {"format_version": "1"}, "format_version"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
@pytest.mark.parametrize("command", ["info", "predict-naive"])
def test_malformed_root_attribute(clean, tmp_path, capsys, case, command):
    change, needle = MALFORMED[case]
    bad = _copy(clean, tmp_path)
    _set_attrs(bad, **change(_attrs(clean)))
    out = tmp_path / "p.zarr"
    argv = ["info", str(bad)] if command == "info" else ["predict-naive", "--data", str(bad), "--out", str(out)]
    refused_in_one_line(capsys, argv, str(bad), needle)
    assert not out.exists()


def _dogma_chunk(store: Path) -> Path:
    seq = open_store(store).split("test")[0]
    return store / "sequences" / seq / "dogma" / "c" / "0" / "0" / "0" / "0"


@pytest.mark.parametrize("target", ["another store's chunk", "/dev/zero"])
def test_chunk_linked_out_of_the_store(clean, tmp_path, capsys, target):
    bad = _copy(clean, tmp_path)
    chunk = _dogma_chunk(bad)
    source = _dogma_chunk(clean) if target != "/dev/zero" else Path("/dev/zero")
    chunk.unlink()
    chunk.symlink_to(source)
    out = tmp_path / "p.zarr"
    refused_in_one_line(capsys, ["predict-naive", "--data", str(bad), "--out", str(out)], str(bad), "outside the folder")
    assert not out.exists()


def test_sequence_folder_linked_out_of_the_store(clean, tmp_path, capsys):
    bad = _copy(clean, tmp_path)
    seq = open_store(bad).split("test")[0]
    folder = bad / "sequences" / seq
    shutil.rmtree(folder)
    folder.symlink_to(clean / "sequences" / seq)
    refused_in_one_line(capsys, ["info", str(bad)], str(bad), "outside the folder")


def test_a_link_inside_the_store_is_read(clean, tmp_path):
    bad = _copy(clean, tmp_path)
    chunk = _dogma_chunk(bad)
    twin = chunk.with_name("twin")
    os.replace(chunk, twin)
    chunk.symlink_to(twin)
    store = open_store(bad)
    assert store.dogma(store.split("test")[0], slice(0, 1)).shape[0] == 1


def test_dogma_array_stating_a_huge_shape(clean, tmp_path, capsys):
    bad = _copy(clean, tmp_path)
    meta_path = _dogma_chunk(bad).parents[4] / "zarr.json"
    meta = json.loads(meta_path.read_text())
    meta["shape"] = [10**9, *meta["shape"][1:]]
    meta_path.write_text(json.dumps(meta))
    out = tmp_path / "p.zarr"
    refused_in_one_line(capsys, ["predict-naive", "--data", str(bad), "--out", str(out)], str(bad), "dogma")
    assert not out.exists()


def test_crop_larger_than_the_grid(clean, tmp_path, capsys):
    out = tmp_path / "run"
    refused_in_one_line(capsys, ["train", "--model", "cnn", "--data", str(clean), "--out", str(out), "--crop", "1000",
                        "--window", "4", "--max-steps", "1"], str(clean), "crop")
    assert not out.exists()


def test_open_store_checks_only_the_top_and_the_sequences_read(clean, tmp_path):
    """A link out of a sequence nobody reads does not stop reading another one (the walk is per sequence)."""
    bad = _copy(clean, tmp_path)
    store = open_store(bad)
    train_seq, test_seq = store.split("train")[0], store.split("test")[0]
    chunk = bad / "sequences" / train_seq / "dogma" / "c" / "0" / "0" / "0" / "0"
    chunk.unlink()
    chunk.symlink_to("/dev/zero")
    store = open_store(bad)
    assert store.dogma(test_seq, slice(0, 1)).shape[0] == 1
    with pytest.raises(Exception, match="outside the folder"):
        store.dogma(train_seq, slice(0, 1))
