import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import zarr

from dogma_bench.cli import main
from dogma_bench.dogma import run_sequence
from dogma_bench.labels import generate_labels
from dogma_bench.sim import load_recipe, simulate
from dogma_bench.pipeline import build_store, sequence_seed
from dogma_bench.store import StoreError, check_sequence_id, open_store
from dogma_bench.store.check import check_store, store_info
from dogma_bench.store.fingerprint import restamp_digest
from dogma_bench.store.write import FRAMES_PER_CHUNK
from tests.conftest import DATASETS

TINY = DATASETS / "tiny.toml"
N = 3


@pytest.fixture(scope="module")
def serial_store(tmp_path_factory):
    out = tmp_path_factory.mktemp("stores") / "serial.zarr"
    result = build_store(TINY, out, sequences=N, workers=1, progress=False)
    return out, result


def test_round_trip_of_every_array_and_table(serial_store):
    out, _ = serial_store
    store = open_store(out)
    recipe = load_recipe(TINY)
    seq = simulate(recipe, sequence_seed(0, 1))
    states = run_sequence(seq, seed=sequence_seed(0, 1), progress=False)
    sid = "seq-00001"
    assert np.array_equal(store.group(sid)["dogma"][...], states.astype(np.float16))
    assert store.dogma(sid).dtype == np.float32
    assert np.array_equal(store.truth_cells(sid), seq.truth_cells())
    assert np.array_equal(store.ego_pose(sid), seq.ego_poses)
    truth = store.truth_boxes(sid)
    expected = seq.truth.assign(sequence=sid)[["sequence", *seq.truth.columns]]
    pd.testing.assert_frame_equal(truth, expected, check_dtype=False, check_categorical=False)
    assert list(truth["cls"].cat.categories) == ["pedestrian", "cyclist", "car"]
    # the labels are those of the written DOGMa (float16, as stored)
    cells, boxes = generate_labels(states.astype(np.float16), store.grid, recipe.dt)
    assert np.array_equal(store.label_cells(sid), cells) and store.labels_status(sid) == "generated"
    pd.testing.assert_frame_equal(store.label_boxes(sid).drop(columns="sequence"), boxes, check_dtype=False)
    assert store.grid.to_dict() == {"rows": 64, "cols": 64, "resolution": 0.3}
    assert store.channels[0] == "m_occ" and store.dt == 0.1


def test_root_attributes_and_splits(serial_store):
    out, result = serial_store
    attrs = dict(zarr.open_group(str(out), mode="r").attrs)
    for key in ("format", "format_version", "grid", "channels", "dt", "recipe", "seed", "toolkit_version", "splits", "fingerprint"):
        assert key in attrs
    assert attrs["fingerprint"] == result.fingerprint
    splits = attrs["splits"]
    assert sorted(sum(splits.values(), [])) == [f"seq-0000{i}" for i in range(N)]
    assert len(splits["val"]) == 1 and len(splits["test"]) == 1  # round(0.25 * 3)


def test_ordinary_zarr_clients_read_it(serial_store):
    xr = pytest.importorskip("xarray")
    import dask.array as da

    out, _ = serial_store
    ds = xr.open_zarr(str(out / "sequences" / "seq-00000"), consolidated=False)
    assert ds["dogma"].dims == ("frame", "channel", "row", "col")
    assert ds["ego_pose"].dims == ("frame", "pose")
    arr = da.from_zarr(str(out / "sequences" / "seq-00000" / "dogma"))
    assert arr.shape == (30, 7, 64, 64) and arr.chunksize == (FRAMES_PER_CHUNK, 1, 64, 64)


def test_digest_is_of_values_whatever_the_chunks(serial_store, tmp_path):
    """A sequence copied into the layout of stores written before (one frame, every channel, per
    chunk) has the digest the build stamped: the fingerprint does not depend on the chunking."""
    out, _ = serial_store
    group = zarr.open_group(str(out / "sequences" / "seq-00000"), mode="r")
    stamped = group.attrs["digest"]
    assert group["dogma"].chunks == (FRAMES_PER_CHUNK, 1, 64, 64) and group["truth/cells"].chunks == (FRAMES_PER_CHUNK, 64, 64)
    copy = zarr.open_group(str(tmp_path / "old.zarr"), mode="w")

    def walk(src, dst):
        for name, arr in src.arrays():
            chunks = (1, *arr.shape[1:]) if arr.ndim >= 3 else arr.chunks
            dst.create_array(name, data=arr[...], chunks=chunks, compressors=zarr.codecs.ZstdCodec(level=3))
        for name, sub in src.groups():
            walk(sub, dst.create_group(name))

    walk(group, copy)
    assert copy["dogma"].chunks == (1, 7, 64, 64)
    assert restamp_digest(copy) == stamped


def test_same_fingerprint_on_a_dask_cluster_over_loopback(serial_store, tmp_path):
    from dask.distributed import LocalCluster

    _, serial = serial_store
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        on_dask = build_store(TINY, tmp_path / "dask.zarr", sequences=N, scheduler=cluster.scheduler_address, progress=False)
    assert on_dask.fingerprint == serial.fingerprint
    two = build_store(TINY, tmp_path / "two.zarr", sequences=N, workers=2, progress=False)
    assert two.fingerprint == serial.fingerprint


def _worker_environs(names) -> list[dict]:
    from dask.distributed import Client

    from dogma_bench.pipeline.build import local_cluster

    with local_cluster(2) as cluster, Client(cluster) as client:
        return list(client.run(lambda: {name: os.environ.get(name) for name in names}).values())


def test_local_workers_start_with_the_malloc_thresholds(monkeypatch):
    from dogma_bench.pipeline.build import WORKER_MALLOC

    names = (*WORKER_MALLOC, "OMP_NUM_THREADS")
    for name in WORKER_MALLOC:  # as in a fresh process (an earlier Dask cluster here leaves Dask's values behind)
        monkeypatch.delenv(name, raising=False)
    expected = {**{name: str(value) for name, value in WORKER_MALLOC.items()}, "OMP_NUM_THREADS": "1"}
    assert _worker_environs(names) == [expected, expected]
    monkeypatch.setenv("MALLOC_TRIM_THRESHOLD_", "123456")  # the user's own setting wins
    assert [env["MALLOC_TRIM_THRESHOLD_"] for env in _worker_environs(names)] == ["123456", "123456"]


def test_killed_build_resumes_to_the_same_fingerprint(serial_store, tmp_path):
    _, serial = serial_store
    out = tmp_path / "killed.zarr"
    exe = Path(sys.executable).parent / "dogma-bench"
    proc = subprocess.Popen([str(exe), "build", str(TINY), "--out", str(out), "--sequences", str(N), "--workers", "1"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    # wait until the first sequence is complete and the second is being written, then SIGKILL
    while time.time() < deadline:
        if (out / "sequences" / "seq-00001" / "dogma").exists():
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = open_store(out)
    assert before.is_complete("seq-00000") and not before.is_complete("seq-00002") and before.fingerprint is None
    assert check_store(before)  # the half-written state is reported
    first = sorted(p.stat().st_mtime_ns for p in (out / "sequences" / "seq-00000").rglob("*") if p.is_file())
    resumed = build_store(TINY, out, sequences=N, workers=1, progress=False)
    assert "seq-00000" in resumed.kept and "seq-00002" in resumed.built
    assert resumed.fingerprint == serial.fingerprint
    assert sorted(p.stat().st_mtime_ns for p in (out / "sequences" / "seq-00000").rglob("*") if p.is_file()) == first


def test_half_written_sequence_is_detected_and_rebuilt(serial_store, tmp_path):
    src, serial = serial_store
    out = tmp_path / "half.zarr"
    shutil.copytree(src, out)
    group = zarr.open_group(str(out / "sequences" / "seq-00002"), mode="r+")
    group.attrs["complete"] = False
    shutil.rmtree(out / "sequences" / "seq-00002" / "dogma" / "c" / "2")
    problems = check_store(open_store(out))
    assert any("seq-00002" in p and "incomplete" in p for p in problems)
    resumed = build_store(TINY, out, sequences=N, workers=1, progress=False)
    assert resumed.built == ["seq-00002"] and resumed.fingerprint == serial.fingerprint
    assert check_store(open_store(out)) == []


def test_check_finds_a_corrupted_chunk(serial_store, tmp_path):
    src, _ = serial_store
    out = tmp_path / "corrupt.zarr"
    shutil.copytree(src, out)
    assert check_store(open_store(out)) == []
    chunk = out / "sequences" / "seq-00001" / "dogma" / "c" / "1" / "0" / "0" / "0"
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0xFF
    chunk.write_bytes(bytes(data))
    problems = check_store(open_store(out))
    assert problems and all("seq-00001" in p or p.startswith("root") for p in problems)
    assert any("sequences/seq-00001/dogma" in p or "digest" in p for p in problems)


def test_refuses_foreign_or_different_out(serial_store, tmp_path):
    foreign = tmp_path / "photos"
    foreign.mkdir()
    (foreign / "holiday.jpg").write_bytes(b"not yours")
    with pytest.raises(StoreError, match="not a dogma-bench store"):
        build_store(TINY, foreign, sequences=1, workers=1, progress=False)
    assert (foreign / "holiday.jpg").read_bytes() == b"not yours" and len(list(foreign.iterdir())) == 1
    a_file = tmp_path / "file.zarr"
    a_file.write_text("x")
    with pytest.raises(StoreError, match="is a file"):
        build_store(TINY, a_file, sequences=1, workers=1, progress=False)
    src, _ = serial_store
    with pytest.raises(StoreError, match="different definition"):
        build_store(TINY, src, sequences=N, seed=7, workers=1, progress=False)


@pytest.mark.parametrize("bad", ["../escape", "a/b", "..", "", ".hidden", "x\\y", "seq 1", "a..b"])
def test_sequence_ids_cannot_escape(serial_store, bad):
    with pytest.raises(StoreError, match="not allowed"):
        check_sequence_id(bad)
    with pytest.raises(StoreError):
        open_store(serial_store[0]).group(bad)


def test_info_counts(serial_store):
    info = store_info(open_store(serial_store[0]))
    assert info.sequences == N and info.complete == N and info.frames == 30 * N
    assert info.splits == {"train": 1, "val": 1, "test": 1}
    assert info.objects["pedestrian"]["tracks"] > 0 and info.size_bytes > 0
    assert info.raw_bytes > info.size_bytes


def test_fsspec_url_output():
    url = "memory://dogma-test/store.zarr"
    result = build_store(TINY, url, sequences=1, workers=1, progress=False)
    store = open_store(url)
    assert store.fingerprint == result.fingerprint and check_store(store) == []


def test_cli_build_info_check(capsys, tmp_path):
    out = tmp_path / "cli.zarr"
    assert main(["build", str(TINY), "--out", str(out), "--sequences", "1", "--workers", "1"]) == 0
    printed = capsys.readouterr().out
    assert "fingerprint" in printed and "frames/s" in printed
    assert main(["info", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "fingerprint" in printed and "pedestrians" in printed
    assert main(["check", str(out)]) == 0
    zarr.open_group(str(out / "sequences" / "seq-00000"), mode="r+").attrs["complete"] = False
    assert main(["check", str(out)]) == 1
    err = capsys.readouterr().err
    assert "seq-00000" in err and "incomplete" in err


@pytest.mark.parametrize("args,words", [
    (["info", "{tmp}/nothing.zarr"], "does not exist"),
    (["check", "{tmp}"], "not a dogma-bench store"),
    (["build", "no/such.toml", "--out", "{tmp}/x.zarr"], "does not exist"),
    (["build", "{tiny}", "--out", "{tmp}/y.zarr", "--workers", "0"], "workers"),
])
def test_cli_bad_input(capsys, tmp_path, args, words):
    args = [a.format(tmp=tmp_path, tiny=TINY) for a in args]
    code = main(args)
    out, err = capsys.readouterr()
    assert code == 2 and words in err and "Traceback" not in out + err


def test_torch_windows_with_worker_processes(serial_store):
    torch = pytest.importorskip("torch")
    from torch.utils.data import DataLoader

    from dogma_bench.store.torch_dataset import DogmaWindows, collate_windows

    out, _ = serial_store
    ds = DogmaWindows(str(out), split="train", window=8, stride=4, channels="masses")
    assert len(ds) == 6  # one train sequence of 30 frames: starts 0, 4, ..., 20
    item = ds[1]
    assert item["x"].shape == (8, 2, 64, 64) and item["x"].dtype == torch.float32 and item["start"] == 4
    full = DogmaWindows(str(out), split="train", window=8, channels="all", truth_cells=True)
    assert full[0]["x"].shape == (8, 7, 64, 64) and full[0]["truth_cells"].dtype == torch.bool
    batches = list(DataLoader(ds, batch_size=2, num_workers=2, collate_fn=collate_windows))
    assert len(batches) == 3 and batches[0]["x"].shape == (2, 8, 2, 64, 64) and len(batches[0]["boxes"]) == 2
    expected = open_store(out).dogma(ds.items[0][0], slice(0, 8))[:, :2]
    assert np.array_equal(batches[0]["x"][0].numpy(), expected)
    with pytest.raises(ValueError, match="unknown channels"):
        DogmaWindows(str(out), channels=["speed"])
    with pytest.raises(StoreError, match="unknown split"):
        DogmaWindows(str(out), split="holdout")


def test_windows_read_only_a_crop_equal_to_the_whole_item_cut(serial_store):
    from dogma_bench.store.torch_dataset import DogmaWindows

    out, _ = serial_store
    for channels in ("all", "masses", ["v_north", "m_occ"]):
        ds = DogmaWindows(str(out), split="train", window=5, stride=5, channels=channels, truth_cells=True)
        whole, cut = ds[2], ds.read(2, slice(7, 40), slice(20, 52))
        assert cut["x"].shape == (5, len(ds.channel_names), 33, 32)
        for key in ("x", "cells", "truth_cells"):
            assert np.array_equal(cut[key].numpy(), whole[key].numpy()[..., 7:40, 20:52])
        assert np.array_equal(cut["boxes"].numpy(), whole["boxes"].numpy())


def test_label_in_place_is_resumable(serial_store, tmp_path):
    from dogma_bench.labels import CellRule, LabelParams
    from dogma_bench.pipeline.label import label_store

    src, serial = serial_store
    out = tmp_path / "relabel.zarr"
    shutil.copytree(src, out)
    again = label_store(str(out))
    assert again["labelled"] == [] and again["fingerprint"] == serial.fingerprint  # the build labelled it already
    other = LabelParams(cells=CellRule(min_free_frames=2))
    changed = label_store(str(out), other)
    assert len(changed["labelled"]) == N and check_store(open_store(out)) == []
    zarr.open_group(str(out / "sequences" / "seq-00001" / "labels"), mode="r+").attrs["status"] = "writing"  # killed
    resumed = label_store(str(out), other)
    assert resumed["labelled"] == ["seq-00001"] and resumed["fingerprint"] == changed["fingerprint"]
    back = label_store(str(out))
    assert back["fingerprint"] == serial.fingerprint  # the same labels give the same content again
    assert main(["label", str(out)]) == 0


def test_float16_frames_round_exactly_as_numpy():
    from dogma_bench.store.write import float16_frame

    rng = np.random.default_rng(0)
    values = (rng.standard_normal(1_000_000) * np.exp(rng.uniform(-30.0, 12.0, 1_000_000))).astype(np.float32)
    edges = np.float32([0.0, -0.0, 5.96e-8, 2.98e-8, 2.9802326e-8, 6.1e-5, 6.097e-5, 0.1, 1 / 3, 65504, 65519, 65520,
                        7e4, -7e4, np.inf, -np.inf])  # subnormals, ties, the largest float16, overflow
    for v in (values, edges, values.reshape(1000, 1000)):
        with np.errstate(over="ignore"):
            want = v.astype(np.float16)
        got = float16_frame(v)
        assert got.dtype == np.float16 and got.shape == v.shape
        assert np.array_equal(got.view(np.uint16), want.view(np.uint16))


def test_restamp_takes_known_digests_only_where_they_fit(serial_store, tmp_path):
    from dogma_bench.store.fingerprint import restamp_digest

    src, _ = serial_store
    out = tmp_path / "copy.zarr"
    shutil.copytree(src, out)
    group = zarr.open_group(str(out / "sequences" / "seq-00000"), mode="r+")
    stored = group.attrs["digest"]
    arr = group["dogma"]
    assert restamp_digest(group) == stored  # everything read back
    right = {"dogma": (str(arr.dtype), tuple(arr.shape), "0" * 64)}
    assert restamp_digest(group, right) != stored  # a known digest is taken as it is
    stale = {"dogma": (str(arr.dtype), (1, *arr.shape[1:]), "0" * 64)}
    assert restamp_digest(group, stale) == stored  # of another shape: read back instead


def test_frame_array_blocks_and_fill_frames_store_and_hash_every_frame(tmp_path):
    from dogma_bench.store.fingerprint import array_digest
    from dogma_bench.store.write import FrameArray

    rng = np.random.default_rng(3)
    frames = 2 * FRAMES_PER_CHUNK + 5
    values = rng.integers(1, 255, (frames, 5, 6), dtype=np.uint8)
    fill = {3, *range(FRAMES_PER_CHUNK, 2 * FRAMES_PER_CHUNK)}  # one frame of chunk 0, all of chunk 1
    values[sorted(fill)] = 0
    group = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    arr = FrameArray(group, "a/cells", values.shape, "uint8", ["frame", "row", "col"], block_bytes=3 * 5 * 6)
    for t in range(values.shape[0]):
        arr.write_fill(t) if t in fill else arr.write(t, values[t])
    entry = arr.entry()
    assert entry == ("uint8", values.shape, array_digest(values))
    assert group["a/cells"].chunks == (FRAMES_PER_CHUNK, 5, 6)
    np.testing.assert_array_equal(group["a/cells"][...], values)
    stored = sorted(int(p.name) for p in (tmp_path / "s.zarr" / "a" / "cells" / "c").iterdir())
    assert stored == [0, 2]  # a chunk of fill frames only is never stored
    with pytest.raises(RuntimeError, match="in order"):
        arr.write(3, values[3])


def test_frame_array_per_channel_chunks(tmp_path):
    from dogma_bench.store.fingerprint import array_digest
    from dogma_bench.store.write import FrameArray

    values = np.random.default_rng(4).random((13, 3, 4, 5)).astype(np.float16)
    group = zarr.open_group(str(tmp_path / "s.zarr"), mode="w")
    arr = FrameArray(group, "dogma", values.shape, "float16", ["frame", "channel", "row", "col"], per_channel=True)
    for t in range(values.shape[0]):
        arr.write(t, values[t])
    assert arr.entry() == ("float16", values.shape, array_digest(values))
    assert group["dogma"].chunks == (FRAMES_PER_CHUNK, 1, 4, 5)
    np.testing.assert_array_equal(group["dogma"][...], values)


def test_bulk_reads_change_only_how_zarr_schedules_reads(serial_store):
    from dogma_bench.store.bulk import BULK_READ_SETTINGS, bulk_reads

    out, _ = serial_store
    before = {key: zarr.config.get(key) for key in BULK_READ_SETTINGS}
    plain = open_store(out)
    with bulk_reads():
        assert {key: zarr.config.get(key) for key in BULK_READ_SETTINGS} == BULK_READ_SETTINGS
        bulk = open_store(out)
        for sid in ("seq-00000", "seq-00002"):
            assert np.array_equal(bulk.read(sid, "dogma", (slice(None), 0)), plain.read(sid, "dogma", (slice(None), 0)))
            assert np.array_equal(bulk.label_cells(sid), plain.label_cells(sid))
    assert {key: zarr.config.get(key) for key in BULK_READ_SETTINGS} == before
