"""``dogma-bench view``: Rerun recordings written for real and read back with rerun's own reader."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from dogma_bench.cli import main
from dogma_bench.evaluate import write_predictions
from dogma_bench.naive import naive_predict
from dogma_bench.grid import GridSpec
from dogma_bench.pipeline import build_store
from dogma_bench.store import open_store
from dogma_bench.viz import box_strips, to_pixels, write_recording, write_recording_with_summary
from tests.conftest import DATASETS


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """A labelled tiny store (4 sequences of 30 frames), naive predictions for its test split and
    the same predictions claiming another data set."""
    work = tmp_path_factory.mktemp("view")
    store_path = work / "tiny.zarr"
    build_store(DATASETS / "tiny.toml", store_path, sequences=4, workers=1, progress=False)
    store = open_store(store_path)
    boxes, dynamic = naive_predict(store, "test")
    meta = {"model": "naive", "team": "us", "code": "https://example.org/naive", "checkpoint_sha256": "c" * 64,
            "data_fingerprint": store.fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 1.0}
    pred = write_predictions(work / "naive.zarr", meta, boxes, dynamic)
    other = write_predictions(work / "other.zarr", {**meta, "data_fingerprint": "0" * 64}, boxes, dynamic)
    return work, store_path, store, pred, other


def read_rrd(path):
    """Per entity path: the set of ``frame`` values it has rows at, and its component columns."""
    import rerun.chunk as rc

    frames, components = defaultdict(set), defaultdict(set)
    for chunk in rc.RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        entity = chunk.entity_path
        components[entity] |= {n for n in batch.schema.names if ":" in n}
        if "frame" in batch.schema.names:
            frames[entity] |= set(batch.column("frame").to_pylist())
    return frames, components


def images(path, entity):
    """Frame -> the flat uint8 buffer of the image logged at ``entity``."""
    import rerun.chunk as rc

    out = {}
    for chunk in rc.RrdReader(str(path)).stream():
        if chunk.entity_path == entity and not chunk.is_static:
            batch = chunk.to_record_batch()
            for f, buf in zip(batch.column("frame").to_pylist(), batch.column("Image:buffer").to_pylist()):
                out[f] = np.asarray(buf[0], dtype=np.uint8)
    return out


def strips_at(path, entity, frame):
    import rerun.chunk as rc

    for chunk in rc.RrdReader(str(path)).stream():
        if chunk.entity_path != entity:
            continue
        batch = chunk.to_record_batch()
        col = [n for n in batch.schema.names if n.endswith("strips")][0]
        for f, strips in zip(batch.column("frame").to_pylist(), batch.column(col).to_pylist()):
            if f == frame:
                return np.asarray(strips, dtype=np.float64)
    raise AssertionError(f"no {entity} at frame {frame}")


def test_box_corners_in_image_pixels():
    grid = GridSpec(10, 20, 0.5)  # 10 m east-west, 5 m north-south; image 20 px wide, 10 high
    # a box 2 m long (east), 1 m wide, centred 1 m east and 0.5 m north of the ego
    strip = box_strips([[1.0, 0.5, 1.0, 2.0, 0.0]], grid)[0]
    # corners (m): front-right (2, 0), front-left (2, 1), rear-left (0, 1), rear-right (0, 0), then closed;
    # u = x / res + cols / 2, v = rows / 2 - y / res
    np.testing.assert_allclose(strip, [[14, 5], [14, 3], [10, 3], [10, 5], [14, 5]], atol=1e-12)
    # heading north (yaw pi/2): the length runs up the image (v decreases), the front is at the top
    north = box_strips([[0.0, 0.0, 1.0, 2.0, np.pi / 2]], grid)[0]
    np.testing.assert_allclose(north, [[11, 3], [9, 3], [9, 7], [11, 7], [11, 3]], atol=1e-12)
    # every cell (r, c) centre lands on the centre of north-up image pixel (rows - 1 - r, c)
    xs, ys = grid.cell_centers()
    rr_, cc_ = np.meshgrid(np.arange(grid.rows), np.arange(grid.cols), indexing="ij")
    px = to_pixels(np.stack(np.broadcast_arrays(xs, ys), axis=-1), grid)
    np.testing.assert_allclose(px[..., 0], cc_ + 0.5)
    np.testing.assert_allclose(px[..., 1], grid.rows - 1 - rr_ + 0.5)


def test_recording_without_predictions(setup):
    work, store_path, store, _, _ = setup
    seq = store.sequences[0]
    out, summary = write_recording_with_summary(store_path, seq, work / "plain.rrd")
    frames, components = read_rrd(out)
    n = store.frames(seq)
    for entity in ("/grid/p_o", "/grid/segmentation", "/grid/truth", "/grid/labels", "/grid/velocity", "/grid/ego",
                   "/dogma/channels/m_occ", "/dogma/channels/cov_v_en", "/stats/boxes/truth", "/stats/boxes/labels",
                   "/stats/matched/labels_iou50"):
        assert frames[entity] == set(range(n)), entity
    scans = [e for e in frames if e.startswith("/grid/scans/")]
    assert scans and all(frames[e] == set(range(n)) for e in scans)
    assert not any(e.startswith("/grid/predict") for e in frames)
    assert any("ImageBuffer" in c or "buffer" in c for c in components["/grid/p_o"])
    assert any(c.endswith("strips") for c in components["/grid/truth"])
    assert any(c.endswith("vectors") for c in components["/grid/velocity"])
    assert any(c.endswith("scalars") for c in components["/stats/boxes/truth"])
    assert any("AnnotationContext" in c for c in components["/grid/truth"])
    assert not list(work.glob(".*.tmp"))
    # the ego outline read back is the ego's box in image pixels
    ego = store.attrs["recipe"]["ego"]
    got = strips_at(out, "/grid/ego", 3)
    np.testing.assert_allclose(got[0], box_strips([[0, 0, ego["width"], ego["length"], 0.0]], store.grid)[0], atol=1e-4)
    # the P_O image read back is north up: visible road users sit on occupied pixels, not on their mirror images
    grid, truth = store.grid, store.truth_boxes(seq)
    imgs = {f: b.reshape(grid.rows, grid.cols) for f, b in images(out, "/grid/p_o").items()}
    seen = truth[(truth["visibility"] > 0.5) & (truth["x"].abs() < 8) & (truth["y"].abs() < 8)]
    assert len(seen) >= 10
    px = to_pixels(seen[["x", "y"]].to_numpy(), grid).astype(int)
    here = np.mean([imgs[f][v, u] for f, (u, v) in zip(seen["frame"], px)]) / 255
    mirrored = np.mean([imgs[f][grid.rows - 1 - v, u] for f, (u, v) in zip(seen["frame"], px)]) / 255
    assert here > 0.5 and here > mirrored + 0.2, (here, mirrored)


def test_recording_with_predictions_and_frames(setup):
    work, store_path, store, pred, _ = setup
    seq = store.split("test")[0]
    out = write_recording(store_path, seq, work / "pred.rrd", predictions=pred, frames="5:12", scans=False)
    frames, _ = read_rrd(out)
    for entity in ("/grid/predictions", "/grid/predicted_dynamic", "/dogma/predicted_dynamic", "/stats/boxes/predictions",
                   "/stats/predicted_dynamic_mean", "/stats/matched/predictions_iou50", "/grid/p_o", "/grid/truth"):
        assert frames[entity] == set(range(5, 12)), entity
    assert not any(e.startswith("/grid/scans/") for e in frames)


def run(capsys, *args):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_writes_a_file(setup, capsys):
    work, store_path, store, _, _ = setup
    code, out, err = run(capsys, "view", store_path, "--sequence", store.sequences[1], "--out", work / "cli.rrd",
                         "--frames", ":4", "--no-scans")
    assert code == 0, err
    assert "wrote" in out and (work / "cli.rrd").stat().st_size > 0
    frames, _ = read_rrd(work / "cli.rrd")
    assert frames["/grid/p_o"] == {0, 1, 2, 3}


@pytest.mark.parametrize("extra, words", [
    (["--sequence", "seq-99999"], ["seq-99999", "seq-00000"]),
    (["--sequence", "seq-00000", "--frames", "10:99"], ["outside", "0:30"]),
    (["--sequence", "seq-00000", "--frames", "a:b"], ["A:B"]),
    (["--sequence", "OTHER", "--predictions", "OTHERPRED"], ["another data set"]),
    (["--sequence", "NONTEST", "--predictions", "PRED"], ["no sequence"]),
])
def test_cli_bad_input_is_one_error_line(setup, capsys, extra, words):
    work, store_path, store, pred, other = setup
    test_seq = store.split("test")[0]
    not_test = next(s for s in store.sequences if s not in store.split("test"))
    extra = [{"OTHER": test_seq, "NONTEST": not_test, "OTHERPRED": other, "PRED": pred}.get(a, a) for a in extra]
    target = work / "bad.rrd"
    code, out, err = run(capsys, "view", store_path, *extra, "--out", target)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:"), err
    assert all(w in lines[0] for w in words), lines[0]
    assert not target.exists() and not list(work.glob(".bad.rrd*"))


def test_cli_missing_store_and_bad_out(setup, capsys, tmp_path):
    work, store_path, store, _, _ = setup
    code, _, err = run(capsys, "view", tmp_path / "none.zarr", "--sequence", "seq-00000", "--out", tmp_path / "a.rrd")
    assert code == 2 and err.startswith("error:") and len(err.strip().splitlines()) == 1
    for bad in (tmp_path / "no-folder" / "a.rrd", tmp_path / "a.png", "/proc/a.rrd"):
        code, _, err = run(capsys, "view", store_path, "--sequence", "seq-00000", "--out", bad)
        assert code == 2 and err.startswith("error:") and len(err.strip().splitlines()) == 1, err
    assert not list(tmp_path.rglob("*.rrd*"))


def test_without_out_and_display_writes_into_the_current_folder(setup, capsys, tmp_path, monkeypatch):
    work, store_path, store, _, _ = setup
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.chdir(tmp_path)
    seq = store.sequences[0]
    code, out, err = run(capsys, "view", store_path, "--sequence", seq, "--frames", "0:2", "--no-scans", "--no-channels")
    assert code == 0, err
    assert (tmp_path / f"{seq}.rrd").exists() and "no display" in out
