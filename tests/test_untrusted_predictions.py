"""Prediction sets as a hostile submitter makes them: links out of the set, stated sizes that would
exhaust memory, values against the spec, colliding names, outputs inside inputs, stale temporaries
and plot labels. Each is refused with one ``error:`` line (exit code 2) before anything is read or
written, or, where the input is legitimate, scored."""

from __future__ import annotations

import dataclasses
import os
import shutil
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import zarr

from dogma_bench.cli import main
from dogma_bench.confined import EscapingPathError
from dogma_bench.evaluate import evaluate
from dogma_bench.evaluate.predictions import PredictionError, check_meta, read_predictions, validate_predictions, write_predictions
from dogma_bench.evaluate.reference import naive_prediction_set
from dogma_bench.limits import ResourceLimitError
from dogma_bench.pipeline import build_store
from dogma_bench.sim import load_recipe
from dogma_bench.store import open_store
from dogma_bench.tracking import track_boxes
from dogma_bench.tracking.tracker import max_boxes_per_frame
from tests.conftest import DATASETS


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A one-sequence store of 12 frames (all in the test split) and its naive prediction set."""
    work = tmp_path_factory.mktemp("untrusted")
    store_path = work / "tiny.zarr"
    recipe = load_recipe(DATASETS / "tiny.toml")
    recipe = dataclasses.replace(recipe, frames=12, splits=dataclasses.replace(recipe.splits, val=0.0, test=1.0))
    build_store(recipe, store_path, sequences=1, workers=1, progress=False)
    store = open_store(store_path)
    pred = work / "naive.zarr"
    naive_prediction_set(store, "test", out=pred)
    return work, store_path, pred, store.split("test")[0]


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, symlinks=True)
    return dst


def _refused(capsys, argv: list[str], *words: str) -> str:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def _meta(store, **changes) -> dict:
    meta = {"model": "m", "team": "t", "code": "https://example.org/m", "checkpoint_sha256": "a" * 64,
            "data_fingerprint": store.fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 2.0}
    return {**meta, **changes}


def _boxes(seq: str, n: int, frame: int = 0, **columns) -> pd.DataFrame:
    """``n`` distinct boxes in one frame, on a line across the grid."""
    table = pd.DataFrame({"sequence": seq, "frame": frame, "x": np.linspace(-8, 8, n), "y": 0.0, "width": 0.5,
                          "length": 0.5, "yaw": 0.0, "score": 0.9})
    return table.assign(**columns)


def _dynamic(store, seq: str, dtype=np.float16) -> dict[str, np.ndarray]:
    return {seq: np.zeros((store.frames(seq), *store.grid.shape), dtype=dtype)}


# links and special files


def test_box_column_linked_to_the_stores_truth_is_refused(clean, tmp_path, capsys):
    work, store_path, pred, seq = clean
    bad = _copy(pred, tmp_path / "linked.zarr")
    truth = store_path / "sequences" / seq / "truth" / "boxes"
    for column in ("x", "y", "width", "length", "yaw"):
        shutil.rmtree(bad / "boxes" / column)
        os.symlink(truth / column, bad / "boxes" / column)
    _refused(capsys, ["evaluate", bad, "--data", store_path, "--out", tmp_path / "r"], "link", "outside the folder", "boxes/x")
    assert not (tmp_path / "r").exists()


def test_chunk_linked_to_dev_zero_and_a_fifo_are_refused(clean, tmp_path, capsys):
    work, store_path, pred, seq = clean
    bad = _copy(pred, tmp_path / "zero.zarr")
    chunk = bad / "dynamic" / seq / "c" / "0" / "0" / "0"
    chunk.unlink()
    os.symlink("/dev/zero", chunk)
    _refused(capsys, ["evaluate", bad, "--data", store_path, "--out", tmp_path / "r"], "/dev/zero", "outside the folder")
    fifo = _copy(pred, tmp_path / "fifo.zarr")
    chunk = fifo / "dynamic" / seq / "c" / "0" / "0" / "0"
    chunk.unlink()
    os.mkfifo(chunk)  # a read would block forever
    _refused(capsys, ["evaluate", fifo, "--data", store_path, "--out", tmp_path / "r"], "not a regular file")
    with pytest.raises(EscapingPathError):
        read_predictions(fifo)


def test_link_inside_the_set_is_read(clean, tmp_path):
    work, store_path, pred, seq = clean
    inside = _copy(pred, tmp_path / "inside.zarr")
    dynamic = zarr.open_group(inside, mode="r+")["dynamic"]
    values = dynamic[seq][...]  # stored again one frame per chunk, so that frame 1 has a chunk of its own to link
    dynamic.create_array(seq, data=values, chunks=(1, *values.shape[1:]), overwrite=True, dimension_names=["frame", "row", "col"])
    chunks = inside / "dynamic" / seq / "c"
    (chunks / "1" / "0" / "0").unlink()
    os.symlink(chunks / "0" / "0" / "0", chunks / "1" / "0" / "0")
    loaded = read_predictions(inside)
    validate_predictions(loaded, open_store(store_path), "test")
    assert np.array_equal(loaded.dynamic(seq, 1), loaded.dynamic(seq, 0))


# sizes stated by the metadata


def test_a_hundred_million_stated_boxes_are_refused_before_reading(clean, tmp_path):
    """The columns state 10⁸ rows and hold no chunk (zarr would read them as fill values): the
    table's 51 GB are refused from the metadata alone."""
    work, store_path, pred, seq = clean
    bomb = _copy(pred, tmp_path / "bomb.zarr")
    group = zarr.open_group(str(bomb / "boxes"), mode="r+")
    for column in group.attrs["columns"]:
        dtype = group[column].dtype
        group.create_array(column, shape=(10 ** 8,), chunks=(10 ** 6,), dtype=dtype, fill_value=0, overwrite=True)
    tracemalloc.start()
    try:
        with pytest.raises(ResourceLimitError, match=r"100000000 boxes needs 47\.7 GiB, more than the memory budget"):
            read_predictions(bomb)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20 << 20


def test_ten_million_boxes_under_a_small_budget(clean, tmp_path, capsys, monkeypatch):
    work, store_path, pred, seq = clean
    bomb = _copy(pred, tmp_path / "ten.zarr")
    group = zarr.open_group(str(bomb / "boxes"), mode="r+")
    for column in group.attrs["columns"]:
        group.create_array(column, shape=(10 ** 7,), chunks=(10 ** 6,), dtype=group[column].dtype, fill_value=0, overwrite=True)
    monkeypatch.setenv("DOGMA_BENCH_MEMORY_BUDGET", "1G")
    _refused(capsys, ["evaluate", bomb, "--data", store_path, "--out", tmp_path / "r"],
             "10000000 boxes", "memory budget of 1.0 GiB", "DOGMA_BENCH_MEMORY_BUDGET")


def test_huge_chunks_are_refused_before_reading(clean, tmp_path, capsys):
    work, store_path, pred, seq = clean
    store = open_store(store_path)
    bomb = _copy(pred, tmp_path / "chunks.zarr")
    dyn = zarr.open_group(str(bomb / "dynamic"), mode="r+")
    frames, (rows, cols) = store.frames(seq), store.grid.shape
    dyn.create_array(seq, shape=(frames, rows, cols), chunks=(10 ** 7, rows, cols), dtype="float16", fill_value=0,
                     overwrite=True)
    _refused(capsys, ["evaluate", bomb, "--data", store_path, "--out", tmp_path / "r"],
             f"dynamic/{seq}: chunks of shape (10000000, {rows}, {cols})", "memory budget")
    column = _copy(pred, tmp_path / "column.zarr")
    group = zarr.open_group(str(column / "boxes"), mode="r+")
    n = group["x"].shape[0]
    group.create_array("x", shape=(n,), chunks=(10 ** 12,), dtype="float64", fill_value=0, overwrite=True)
    _refused(capsys, ["evaluate", column, "--data", store_path, "--out", tmp_path / "r"], "boxes/x: chunks of shape")


def test_too_many_boxes_in_one_frame_are_refused_before_tracking(clean, tmp_path, capsys, monkeypatch):
    work, store_path, pred, seq = clean
    store = open_store(store_path)
    monkeypatch.setenv("DOGMA_BENCH_MEMORY_BUDGET", "4M")
    limit = max_boxes_per_frame()
    assert 50 < limit < 150
    crowded = _boxes(seq, limit + 1, frame=3)
    path = write_predictions(tmp_path / "crowded.zarr", _meta(store), crowded, _dynamic(store, seq))
    _refused(capsys, ["evaluate", path, "--data", store_path, "--out", tmp_path / "r"],
             f"{limit + 1} boxes in sequence {seq} frame 3", f"keep at most {limit} boxes per frame")
    assert not (tmp_path / "r").exists()
    with pytest.raises(ResourceLimitError, match="tracking compares every pair"):
        track_boxes(crowded)
    fits = _boxes(seq, limit, frame=3)
    assert len(track_boxes(pd.concat([fits.assign(frame=f) for f in range(3)], ignore_index=True))) == 3 * limit


# values against the spec


def test_float64_dynamic_scores_are_refused(clean, tmp_path):
    work, store_path, pred, seq = clean
    store = open_store(store_path)
    copy = _copy(pred, tmp_path / "f64.zarr")
    dyn = zarr.open_group(str(copy / "dynamic"), mode="r+")
    dyn.create_array(seq, data=np.zeros((store.frames(seq), *store.grid.shape)), overwrite=True)
    with pytest.raises(PredictionError, match=rf"f64.zarr.*dynamic/{seq} has dtype float64; the format stores float16"):
        validate_predictions(read_predictions(copy), store, "test")
    dyn.create_array(seq, data=np.zeros((store.frames(seq), *store.grid.shape), dtype=np.float32), overwrite=True)
    validate_predictions(read_predictions(copy), store, "test")  # float32 is in the spec


@pytest.mark.parametrize("value", [1e308, float("inf"), float("nan"), -1.0, 3.6e6 + 1])
def test_impossible_ms_per_frame_is_refused(clean, tmp_path, value):
    work, store_path, pred, seq = clean
    with pytest.raises(PredictionError, match="meta.ms_per_frame"):
        check_meta(_meta(open_store(store_path), ms_per_frame=value))
    copy = _copy(pred, tmp_path / "ms.zarr")
    root = zarr.open_group(str(copy), mode="r+")
    root.attrs["meta"] = {**root.attrs["meta"], "ms_per_frame": value}
    with pytest.raises(PredictionError, match=r"ms.zarr'?: meta.ms_per_frame"):
        read_predictions(copy)
    assert check_meta(_meta(open_store(store_path), ms_per_frame=3.6e6))["ms_per_frame"] == 3.6e6


def test_repeated_track_id_in_a_frame_is_refused(clean, tmp_path, capsys):
    work, store_path, pred, seq = clean
    store = open_store(store_path)
    boxes = pd.concat([_boxes(seq, 3, frame=f, track_id=np.array([7, 8, 9])) for f in range(4)], ignore_index=True)
    fine = write_predictions(tmp_path / "ids.zarr", _meta(store), boxes, _dynamic(store, seq))
    validate_predictions(read_predictions(fine), store, "test")
    boxes.loc[5, "track_id"] = 7  # frame 1 now has track 7 twice
    path = write_predictions(tmp_path / "twice.zarr", _meta(store), boxes, _dynamic(store, seq))
    _refused(capsys, ["evaluate", path, "--data", store_path, "--out", tmp_path / "r"],
             "twice.zarr", "1 boxes repeat a track_id", f"track 7 in sequence {seq} frame 1")


def test_every_refusal_names_the_set(clean, tmp_path):
    work, store_path, pred, seq = clean
    store = open_store(store_path)
    path = write_predictions(tmp_path / "nan.zarr", _meta(store), _boxes(seq, 2, x=np.nan), _dynamic(store, seq))
    with pytest.raises(PredictionError, match=r"^prediction set '.*nan.zarr': 2 boxes have NaN or inf values$"):
        validate_predictions(read_predictions(path), store, "test")


# the evaluate command: names, outputs, temporaries, plots


def test_two_sets_with_one_model_and_file_name_both_appear(clean, tmp_path, capsys):
    work, store_path, pred, seq = clean
    a = _copy(pred, tmp_path / "a" / "pred.zarr")
    b = _copy(pred, tmp_path / "b" / "pred.zarr")
    c = _copy(pred, tmp_path / "c.zarr")
    results, _ = evaluate([a, b, c], store_path, out=tmp_path / "report")
    model = read_predictions(a).meta["model"]
    assert list(results) == [f"{model} (a/pred.zarr)", f"{model} (b/pred.zarr)", f"{model} (c.zarr)"]
    assert results[f"{model} (a/pred.zarr)"]["detection"] == results[f"{model} (b/pred.zarr)"]["detection"]
    table = (tmp_path / "report" / "table.md").read_text()
    assert "a/pred.zarr" in table and "b/pred.zarr" in table
    _refused(capsys, ["evaluate", a, tmp_path / "a" / ".." / "a" / "pred.zarr", "--data", store_path,
                      "--out", tmp_path / "again"], "is given twice")
    assert not (tmp_path / "again").exists()


def test_out_inside_an_input_is_refused(clean, tmp_path, capsys):
    work, store_path, pred, seq = clean
    copy = _copy(pred, tmp_path / "p.zarr")
    before = sorted(p.relative_to(copy) for p in copy.rglob("*"))
    for out in (copy, copy / "report", store_path / "report"):
        _refused(capsys, ["evaluate", copy, "--data", store_path, "--out", out, "--overwrite"],
                 "is inside the input", "choose a folder outside it")
    assert sorted(p.relative_to(copy) for p in copy.rglob("*")) == before
    assert not (store_path / "report").exists()


def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True, check=True)
    return int(done.stdout)


def test_stale_temporaries_of_killed_runs_are_cleaned(clean, tmp_path, capsys):
    work, store_path, pred, seq = clean
    out = tmp_path / "pred.zarr"
    dead = tmp_path / f".pred.zarr.{_dead_pid()}.tmp"
    (dead / "boxes").mkdir(parents=True)
    live_process = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        live = tmp_path / f".pred.zarr.{live_process.pid}.tmp"
        live.mkdir()
        other = tmp_path / f".other.zarr.{_dead_pid()}.tmp"  # another output's: not this run's to clean
        other.mkdir()
        assert main(["predict-naive", "--data", str(store_path), "--out", str(out)]) == 0
        assert out.is_dir() and not dead.exists() and live.is_dir() and other.is_dir()
        report = tmp_path / "report"
        stale_report = tmp_path / f".report.{_dead_pid()}.tmp"
        stale_report.mkdir()
        assert main(["evaluate", str(out), "--data", str(store_path), "--out", str(report)]) == 0
        assert (report / "metrics.json").is_file() and not stale_report.exists()
    finally:
        live_process.kill()
        live_process.wait()
    capsys.readouterr()


def test_dollar_signs_in_model_names_are_drawn_literally(clean, tmp_path):
    work, store_path, pred, seq = clean
    store = open_store(store_path)
    loaded = read_predictions(pred)
    names = [r"$\frac{1}{$", "price $5 and $6", "a_b^c $x$"]
    paths = []
    for i, name in enumerate(names):
        paths.append(write_predictions(tmp_path / f"p{i}.zarr", {**loaded.meta, "model": name}, loaded.boxes,
                                       {seq: loaded.dynamic(seq)}))
    results, _ = evaluate(paths, store_path, out=tmp_path / "report")
    assert list(results) == names
    for plot in ("pr.png", "roc.png", "hota.png"):
        assert (tmp_path / "report" / plot).stat().st_size > 1000
    assert store.fingerprint == read_predictions(paths[0]).meta["data_fingerprint"]
