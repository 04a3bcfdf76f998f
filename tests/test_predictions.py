"""Prediction sets: the writer, the reader, and every refusal (with a fuzzed reader)."""

import shutil

import numpy as np
import pandas as pd
import pytest
import zarr
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dogma_bench.naive import naive_predict
from dogma_bench.evaluate.predictions import (
    DYNAMIC_CHUNK_FRAMES,
    PredictionError,
    block_frames,
    read_predictions,
    validate_predictions,
    write_predictions,
)
from dogma_bench.pipeline import build_store
from dogma_bench.store import open_store
from tests.conftest import DATASETS


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    out = tmp_path_factory.mktemp("pred") / "tiny.zarr"
    build_store(DATASETS / "tiny.toml", out, sequences=4, workers=1, progress=False)
    return out


def meta_for(store, **kw):
    meta = {"model": "m", "team": "t", "code": "https://example.org/code", "checkpoint_sha256": "a" * 64,
            "data_fingerprint": store.fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 3.0}
    meta.update(kw)
    return meta


@pytest.fixture(scope="module")
def naive(store_path):
    store = open_store(store_path)
    return naive_predict(store, "test")


@pytest.fixture(scope="module")
def good(store_path, naive, tmp_path_factory):
    store = open_store(store_path)
    path = tmp_path_factory.mktemp("pred") / "good.zarr"
    boxes, dynamic = naive
    write_predictions(path, meta_for(store), boxes, dynamic)
    return path


def test_round_trip(store_path, good, naive):
    store = open_store(store_path)
    pred = read_predictions(good)
    validate_predictions(pred, store, "test")
    boxes, dynamic = naive
    pd.testing.assert_frame_equal(pred.boxes.reset_index(drop=True), boxes.reset_index(drop=True), check_dtype=False)
    seq = store.split("test")[0]
    assert np.allclose(pred.dynamic(seq), dynamic[seq], atol=1e-3)
    assert pred.meta["ms_per_frame"] == 3.0


def _write(tmp_path, store, boxes, dynamic, name="p.zarr", **meta):
    path = tmp_path / name
    write_predictions(path, meta_for(store, **meta), boxes, dynamic)
    return read_predictions(path)


@pytest.mark.parametrize("mutate,words", [
    (lambda b, d, s: (b, {k: v for k, v in list(d.items())[1:]} | {}), "have no dynamic scores"),
    (lambda b, d, s: (b, {**d, s.split("train")[0]: next(iter(d.values()))}), "not in the test split"),
    (lambda b, d, s: (b, {k: v[:-12] for k, v in d.items()}), "12 frames of sequence"),
    (lambda b, d, s: (b, {k: v[:, :10] for k, v in d.items()}), "grid"),
    (lambda b, d, s: (b, {k: np.where(v > 0.9, np.nan, v) for k, v in d.items()}), "NaN or inf cells"),
    (lambda b, d, s: (b, {k: np.where(v > 0.9, -0.25, v) for k, v in d.items()}), "scores outside [0, 1]"),
    (lambda b, d, s: (b, {k: np.where(v > 0.9, 1.5, v) for k, v in d.items()}), "scores outside [0, 1]"),
    (lambda b, d, s: (b, {k: np.where(v > 0.9, np.inf, v) for k, v in d.items()}), "NaN or inf cells"),
    (lambda b, d, s: (b.assign(score=b["score"] + 2.0), d), "scores outside [0, 1]"),
    (lambda b, d, s: (b.assign(width=-b["width"]), d), "negative width or length"),
    (lambda b, d, s: (pd.concat([b, b.iloc[:3]]), d), "3 boxes are duplicates"),
    (lambda b, d, s: (b.assign(x=np.where(np.arange(len(b)) < 2, np.inf, b["x"])), d), "2 boxes have NaN or inf"),
    (lambda b, d, s: (b.assign(frame=b["frame"] + 500), d), "frame numbers outside"),
])
def test_bad_content_is_refused_with_counts(store_path, naive, tmp_path, mutate, words):
    store = open_store(store_path)
    boxes, dynamic = mutate(*naive, store)
    assert len(naive[0]) > 3
    pred = _write(tmp_path, store, boxes, dynamic)
    with pytest.raises(PredictionError, match=None) as info:
        validate_predictions(pred, store, "test")
    assert words in str(info.value)


def test_wrong_fingerprint_split_and_meta(store_path, naive, tmp_path):
    store = open_store(store_path)
    pred = _write(tmp_path, store, *naive, name="fp.zarr", data_fingerprint="b" * 64)
    with pytest.raises(PredictionError, match="another data set"):
        validate_predictions(pred, store, "test")
    pred = _write(tmp_path, store, *naive, name="split.zarr", split="val")
    with pytest.raises(PredictionError, match="split"):
        validate_predictions(pred, store, "test")
    for bad, words in (({"code": "ftp://x"}, "http"), ({"checkpoint_sha256": "xyz"}, "sha256"), ({"ms_per_frame": -1}, "non-negative"),
                       ({"model": ""}, "non-empty"), ({"track_min_score": 1.5}, r"track_min_score must be a number in \[0, 1\]"),
                       ({"track_min_score": "0.3"}, "track_min_score must be a number"),
                       ({"supervision": "oracle"}, "supervision must be one of")):
        with pytest.raises(PredictionError, match=words):
            write_predictions(tmp_path / "m.zarr", meta_for(store, **bad), *naive)
    meta = meta_for(store)
    del meta["team"]
    with pytest.raises(PredictionError, match="missing team"):
        write_predictions(tmp_path / "m2.zarr", meta, *naive)


def test_wrong_dtypes_and_foreign_paths(good, tmp_path, store_path):
    copy = tmp_path / "dtype.zarr"
    shutil.copytree(good, copy)
    g = zarr.open_group(str(copy / "boxes"), mode="r+")
    g.create_array("frame", data=g["frame"][...].astype(np.float64), overwrite=True)
    with pytest.raises(PredictionError, match="column 'frame' has dtype float64"):
        read_predictions(copy)
    with pytest.raises(PredictionError, match="does not exist"):
        read_predictions(tmp_path / "nothing.zarr")
    with pytest.raises(PredictionError, match="not a dogma-bench prediction set"):
        read_predictions(store_path)
    with pytest.raises(PredictionError, match="already exists"):
        write_predictions(good, meta_for(open_store(store_path)), pd.DataFrame(), {})


_JSONISH = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=8),
                        lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3), max_leaves=6)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(meta_key=st.sampled_from(["model", "team", "code", "checkpoint_sha256", "data_fingerprint", "split", "hardware",
                                 "ms_per_frame", "supervision", "track_min_score", "extra"]),
       meta_value=_JSONISH, column=st.sampled_from(["sequence", "frame", "x", "score", "yaw"]),
       values=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=20),
       dtype=st.sampled_from(["float32", "int8", "int64", "uint16", "bool"]), which=st.integers(0, 2))
def test_fuzzed_reader_only_ever_refuses_cleanly(good, store_path, tmp_path_factory, meta_key, meta_value, column, values, dtype, which):
    copy = tmp_path_factory.mktemp("fuzz") / "f.zarr"
    shutil.copytree(good, copy)
    root = zarr.open_group(str(copy), mode="r+")
    if which == 0:
        meta = dict(root.attrs["meta"])
        meta[meta_key] = meta_value
        root.attrs["meta"] = meta
    elif which == 1:
        arr = np.asarray(values, dtype=np.float64)
        with np.errstate(all="ignore"):
            data = arr.astype(dtype) if dtype != "bool" else arr > 0
        root["boxes"].create_array(column, data=data, overwrite=True)
    else:
        root["boxes"].attrs["sequences"] = meta_value
    try:
        pred = read_predictions(copy)
        validate_predictions(pred, open_store(store_path), "test")
    except PredictionError:
        pass


def _one_frame_per_chunk(path) -> None:
    """Store every ``dynamic`` array of the set at ``path`` again with one frame per chunk (the
    layout of sets written before several frames shared a chunk)."""
    dynamic = zarr.open_group(path, mode="r+")["dynamic"]
    for seq in list(dynamic.keys()):
        values = dynamic[seq][...]
        dynamic.create_array(seq, data=values, chunks=(1, *values.shape[1:]), overwrite=True,
                             dimension_names=["frame", "row", "col"])


def test_sets_with_one_frame_per_chunk_score_as_the_written_layout(store_path, good, tmp_path):
    from dogma_bench.evaluate import evaluate

    store = open_store(store_path)
    seq = store.split("test")[0]
    written = zarr.open_group(good, mode="r")["dynamic"][seq]
    assert written.chunks == (DYNAMIC_CHUNK_FRAMES, *store.grid.shape) and written.shape[0] > DYNAMIC_CHUNK_FRAMES
    legacy = tmp_path / "legacy.zarr"
    shutil.copytree(good, legacy)
    _one_frame_per_chunk(legacy)
    assert zarr.open_group(legacy, mode="r")["dynamic"][seq].chunks == (1, *store.grid.shape)
    pred = read_predictions(legacy)
    validate_predictions(pred, store, "test")
    assert np.array_equal(pred.dynamic(seq), read_predictions(good).dynamic(seq))
    new, _ = evaluate([good], store_path)
    old, _ = evaluate([legacy], store_path)
    assert list(new.values()) == list(old.values())


def test_scores_at_the_unit_interval_edges_are_accepted(store_path, naive, tmp_path):
    """0, -0, the least subnormal and 1 are scores in [0, 1]; the next float16 above 1 is not."""
    store = open_store(store_path)
    boxes, dynamic = naive
    edges = np.array([0.0, -0.0, np.float16(2.0 ** -24), 1.0], np.float16)
    tiled = {k: np.resize(edges, v.shape).astype(np.float16) for k, v in dynamic.items()}
    pred = _write(tmp_path, store, boxes, tiled, name="edges.zarr")
    validate_predictions(pred, store, "test", keep_dynamic=True)
    seq = store.split("test")[0]
    assert np.array_equal(pred.dynamic(seq), tiled[seq].astype(np.float32))
    above = {k: np.where(v == 1.0, np.nextafter(np.float16(1), np.float16(2)), v) for k, v in tiled.items()}
    pred = _write(tmp_path, store, boxes, above, name="above.zarr")
    with pytest.raises(PredictionError, match=r"scores outside \[0, 1\]"):
        validate_predictions(pred, store, "test")


def test_dynamic_cells_are_the_blocks_values_there(good, store_path):
    store = open_store(store_path)
    seq = store.split("test")[0]
    pred = read_predictions(good)
    validate_predictions(pred, store, "test", keep_dynamic=True)
    block = slice(0, block_frames(store.grid.rows * store.grid.cols))
    assert (seq, block.start, block.stop) in pred._kept
    full = read_predictions(good).dynamic(seq, block).ravel()
    rng = np.random.default_rng(3)
    positions = [np.sort(rng.choice(full.size, 500, replace=False)).astype(np.int32), np.zeros(0, np.int64)]
    cells = pred.dynamic_cells(seq, block, positions)  # the block validation kept
    assert [c.dtype for c in cells] == [np.float32, np.float32]
    assert np.array_equal(cells[0], full[positions[0]]) and len(cells[1]) == 0
    assert (seq, block.start, block.stop) not in pred._kept
    assert np.array_equal(pred.dynamic_cells(seq, block, positions[:1])[0], full[positions[0]])  # read again
