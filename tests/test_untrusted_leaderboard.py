"""The leaderboard against hostile submissions and boards: names that collide as file names, two adds
at once, a store that claims the benchmark's fingerprint or was altered after its build, submitted
text that would add Markdown rows or remote images, malformed entry files and board folders."""

from __future__ import annotations

import contextlib
import functools
import io
import json
import multiprocessing
import os
import re
import shutil
from pathlib import Path

import pytest

from dogma_bench.cli import main
from dogma_bench.evaluate import write_predictions
from dogma_bench.evaluate.columns import MARKDOWN, columns_for
from dogma_bench.leaderboard import LeaderboardError, add_entry, load_entries, render_markdown, rescore_entries
from dogma_bench.leaderboard.entries import BENCHMARK_SMALL_FINGERPRINT
from dogma_bench.leaderboard.validate import EntryError
from dogma_bench.naive import naive_predict
from dogma_bench.pipeline import build_store
from dogma_bench.sim import load_recipe
from dogma_bench.store import open_store
from tests.conftest import DATASETS

HOSTILE_TEXT = "<img src=http://x> ![x](http://y) | 1 | evil |"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny store (one test sequence), its fingerprint, and its naive predictions."""
    work = tmp_path_factory.mktemp("untrusted-board")
    store_path = work / "tiny.zarr"
    build_store(load_recipe(DATASETS / "tiny.toml"), store_path, sequences=4, workers=1, progress=False)
    store = open_store(store_path)
    boxes, dynamic = naive_predict(store, "test")
    return work, str(store_path), store.fingerprint, boxes, dynamic


def _predictions(tiny, out: Path, model: str = "naive-velocity", team: str = "dogma-bench", shift: float = 0.0,
                 **meta) -> str:
    """A prediction set on the tiny store's test split; ``shift`` moves every box (another content digest)."""
    _, _, fingerprint, boxes, dynamic = tiny
    meta = {"model": model, "team": team, "code": "https://example.org/m", "checkpoint_sha256": "c" * 64,
            "data_fingerprint": fingerprint, "split": "test", "hardware": "cpu", "ms_per_frame": 1.0, **meta}
    return write_predictions(out, meta, boxes.assign(x=boxes["x"] + shift), dynamic)


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def _table_rows(readme: str) -> list[str]:
    return [line for line in readme.splitlines() if line.startswith("|")]


def _cells(row: str) -> list[str]:
    """A Markdown table row's cells (a backslash-escaped pipe is text, not a column)."""
    return re.split(r"(?<!\\)\|", row.strip())[1:-1]


@pytest.fixture
def cli_on_tiny(tiny, monkeypatch):
    """The real command line, with the tiny store's fingerprint standing in for the published one."""
    from dogma_bench.leaderboard import board

    fingerprint = tiny[2]
    monkeypatch.setattr(board, "submit", functools.partial(board.submit, required_fingerprint=fingerprint))
    monkeypatch.setattr(board, "rescore", functools.partial(board.rescore, required_fingerprint=fingerprint))


# ---------------------------------------------------------------- 1. names keyed by their slug

def test_names_that_make_the_same_file_are_one_entry(tiny, tmp_path):
    _, store, fingerprint, _, _ = tiny
    board = tmp_path / "board"
    add_entry(_predictions(tiny, tmp_path / "a.zarr"), store, board=board, required_fingerprint=fingerprint)
    first = _files(board)
    other = _predictions(tiny, tmp_path / "b.zarr", model="Naive Velocity", team="Dogma Bench", shift=0.5)
    with pytest.raises(LeaderboardError) as err:
        add_entry(other, store, board=board, required_fingerprint=fingerprint)
    message = str(err.value)
    assert "'naive-velocity' by 'dogma-bench'" in message and "'Naive Velocity' by 'Dogma Bench'" in message
    assert "dogma-bench--naive-velocity.json" in message
    assert _files(board) == first  # nothing replaced, nothing added
    # names that differ only after the slug's 60 characters are the same file too
    long_a, long_b = "m" * 70 + "a", "m" * 70 + "b"
    add_entry(_predictions(tiny, tmp_path / "c.zarr", model=long_a, shift=1.0), store, board=board,
              required_fingerprint=fingerprint)
    with pytest.raises(LeaderboardError, match="the same entry as"):
        add_entry(_predictions(tiny, tmp_path / "d.zarr", model=long_b, shift=1.5), store, board=board,
                  required_fingerprint=fingerprint)
    assert len(list((board / "entries").glob("*.json"))) == 2


@pytest.mark.parametrize("field, value, problem", [
    ("model", "evil\x1b[2Jmodel", "control or invisible characters"),
    ("team", "lab\u202eb", "control or invisible characters"),  # a right-to-left override
    ("model", "!!! ???", "no letter or digit"),
    ("team", "t" * 101, "more than 100"),
])
def test_names_that_are_not_one_short_line_are_refused(tiny, tmp_path, field, value, problem):
    _, store, fingerprint, _, _ = tiny
    pred = _predictions(tiny, tmp_path / "p.zarr", **{field: value})
    board = tmp_path / "board"
    with pytest.raises(EntryError, match=problem):
        add_entry(pred, store, board=board, required_fingerprint=fingerprint)
    assert not (board / "entries").exists() or not list((board / "entries").iterdir())


# ---------------------------------------------------------------- 2. two adds at once

def _add_in_another_process(pred: str, store: str, board: str, fingerprint: str, barrier, results) -> None:
    """``dogma-bench leaderboard add`` in this (spawned) process, scoring only once the other process
    has also passed the duplicate check; puts (exit code, stderr) on ``results``."""
    from dogma_bench.cli import main
    from dogma_bench.leaderboard import board as board_module
    from dogma_bench.leaderboard import entries

    board_module.submit = functools.partial(board_module.submit, required_fingerprint=fingerprint)
    score = entries.score_prediction_set

    def score_once_both_checked(*args, **kwargs):
        barrier.wait(timeout=120)
        return score(*args, **kwargs)

    entries.score_prediction_set = score_once_both_checked
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["leaderboard", "add", pred, "--data", store, "--board", board])
    results.put((code, err.getvalue()))


def test_two_concurrent_adds_of_the_same_names_add_one(tiny, tmp_path):
    _, store, fingerprint, _, _ = tiny
    board = tmp_path / "board"
    preds = [_predictions(tiny, tmp_path / f"p{i}.zarr", shift=0.3 * i) for i in range(2)]  # same names, other content
    context = multiprocessing.get_context("spawn")
    barrier, results = context.Barrier(2), context.Queue()
    workers = [context.Process(target=_add_in_another_process, args=(p, store, str(board), fingerprint, barrier, results))
               for p in preds]
    for w in workers:
        w.start()
    outcomes = sorted(results.get(timeout=300) for _ in workers)
    for w in workers:
        w.join(timeout=60)
    assert [code for code, _ in outcomes] == [0, 2], outcomes
    line = _one_error_line(outcomes[1][1])
    assert "already has 'naive-velocity' by 'dogma-bench'" in line
    assert [p.name for p in (board / "entries").iterdir()] == ["dogma-bench--naive-velocity.json"]
    rows = [r for r in _table_rows((board / "README.md").read_text()) if "naive-velocity" in r]
    assert len(rows) == 1
    assert len(list((board / "site" / "entries").glob("*.html"))) == 1


# ---------------------------------------------------------------- 3. a store's content, not its claims

def _edit_root_attributes(store: Path, **attrs) -> None:
    meta_file = store / "zarr.json"
    meta = json.loads(meta_file.read_text())
    meta["attributes"].update(attrs)
    meta_file.write_text(json.dumps(meta))


def test_a_store_claiming_the_benchmark_fingerprint_is_refused(tiny, tmp_path, capsys):
    _, store, fingerprint, _, _ = tiny
    fake = tmp_path / "fake.zarr"
    shutil.copytree(store, fake)
    _edit_root_attributes(fake, fingerprint=BENCHMARK_SMALL_FINGERPRINT)
    assert open_store(fake).fingerprint == BENCHMARK_SMALL_FINGERPRINT
    pred = _predictions(tiny, tmp_path / "p.zarr", data_fingerprint=BENCHMARK_SMALL_FINGERPRINT)  # as made on it
    board = tmp_path / "board"
    with pytest.raises(LeaderboardError, match=f"states the fingerprint {BENCHMARK_SMALL_FINGERPRINT[:12]}…, but its header and sequence digests "
                                               f"give {fingerprint[:12]}…"):
        add_entry(pred, fake, board=board)
    code = main(["leaderboard", "add", pred, "--data", str(fake), "--board", str(board)])
    assert code == 2 and "is not the benchmark" in _one_error_line(capsys.readouterr().err)
    assert not board.exists()
    # the dry run reports what the content says, and that a real add would refuse it
    entry = add_entry(pred, fake, board=board, dry_run=True)
    assert entry["data_fingerprint"] == fingerprint and "states the fingerprint" in entry["data_problems"][0]
    assert main(["leaderboard", "add", pred, "--data", str(fake), "--board", str(board), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "contradicts what it states" in out and "would refuse it" in out and "it is the benchmark" not in out
    assert not board.exists()
    # rescore checks the same
    with pytest.raises(LeaderboardError, match="states the fingerprint"):
        rescore_entries([pred], fake, board=board)


def test_a_store_altered_after_its_build_is_refused(tiny, tmp_path, capsys):
    _, store, fingerprint, _, _ = tiny
    altered = tmp_path / "altered.zarr"
    shutil.copytree(store, altered)
    (seq,) = open_store(altered).split("test")
    chunks = altered / "sequences" / seq / "dogma" / "c"
    (chunks / "0" / "0" / "0" / "0").write_bytes((chunks / "0" / "1" / "0" / "0").read_bytes())  # m_free as m_occ: decodes, other data
    assert open_store(altered).fingerprint == fingerprint  # what it states is unchanged
    pred = _predictions(tiny, tmp_path / "p.zarr")
    board = tmp_path / "board"
    with pytest.raises(LeaderboardError, match=f"test sequence '{seq}' does not match its recorded digest"):
        add_entry(pred, altered, board=board, required_fingerprint=fingerprint)
    assert not board.exists()
    entry = add_entry(pred, altered, board=board, required_fingerprint=fingerprint, dry_run=True)
    assert "does not match its recorded digest" in entry["data_problems"][0]
    # the untouched store passes the same checks
    assert add_entry(pred, store, board=board, required_fingerprint=fingerprint)["data_fingerprint"] == fingerprint


# ---------------------------------------------------------------- 4. submitted text in README.md

def test_submitted_text_is_one_literal_markdown_cell(tiny, tmp_path):
    _, store, fingerprint, _, _ = tiny
    board = tmp_path / "board"
    add_entry(_predictions(tiny, tmp_path / "a.zarr", model="plain", team="lab"), store, board=board,
              required_fingerprint=fingerprint)
    add_entry(_predictions(tiny, tmp_path / "b.zarr", model=HOSTILE_TEXT, team=f"team {HOSTILE_TEXT}", shift=0.4,
                           hardware="cpu\n| 1 | evil |\n<img src=http://z> ![y](http://w)"),
              store, board=board, required_fingerprint=fingerprint)
    # an entry file from a pull request: newlines and markup in fields the command never checks
    crafted = json.loads(next((board / "entries").glob("lab--plain.json")).read_text())
    crafted.update(model="crafted\n| 9 | evil |", team="<b>x</b>", date="![d](http://d)", supervision="<i>")
    (board / "entries" / "crafted.json").write_text(json.dumps(crafted))
    readme = render_markdown(load_entries(board))
    rows = _table_rows(readme)
    # header and rule of both tables (the ranked one is empty: the tiny store is not the benchmark), a row per entry
    assert len(rows) == 2 + 2 + 3 and sum(r.startswith("| - |") for r in rows) == 3
    assert {len(_cells(r)) for r in rows} == {len(columns_for(MARKDOWN)) + 1}  # the rank, then the board's columns
    assert "<img" not in readme and "![" not in readme and "<b>" not in readme and "<i>" not in readme
    assert "| 9 |" not in readme and "| 1 | evil" not in readme
    hostile = next(r for r in rows if "evil" in r and "crafted" not in r)
    assert r"&lt;img src=http://x&gt; \!\[x\]\(http://y\) \| 1 \| evil \|" in hostile


# ---------------------------------------------------------------- 5. malformed entries and boards

def _board_with(tmp_path: Path, name: str, content) -> Path:
    board = tmp_path / "board"
    (board / "entries").mkdir(parents=True)
    path = board / "entries" / name
    if callable(content):
        content(path)
    else:
        path.write_text(content)
    return board


def _sparse(size: int):
    def make(path: Path) -> None:
        with open(path, "wb") as f:
            f.truncate(size)
    return make


@pytest.mark.parametrize("name, content, problem", [
    ("no-metrics.json", json.dumps({"model": "m", "team": "t", "date": "d", "hardware": "h", "against": "truth",
                                    "ms_per_frame": 1.0}), "lacks metrics"),
    ("string-ap.json", json.dumps({"model": "m", "team": "t", "date": "d", "hardware": "h", "against": "truth",
                                   "ms_per_frame": 1.0, "metrics": {"ap": "<b>1</b>", "auc": 0.5}}),
     "metrics.ap must be a finite number"),
    ("list-team.json", json.dumps({"model": "m", "team": ["t"], "date": "d", "hardware": "h", "against": "truth",
                                   "ms_per_frame": 1.0, "metrics": {}}), "team must be text"),
    ("no-rmse.json", json.dumps({"model": "m", "team": "t", "date": "d", "hardware": "h", "against": "truth",
                                 "ms_per_frame": 1.0, "metrics": {"ap": 0.1, "auc": 0.5}}), "metrics.rmse must be a table"),
    ("array.json", "[1, 2]", "must hold a JSON object"),
    ("broken.json", '{"model": ', "not valid JSON"),
    ("deep.json", "[" * 100000, "not valid JSON"),
    ("latin1.json", lambda p: p.write_bytes(b'{"model": "caf\xe9"}'), "is not UTF-8 text"),
    ("huge.json", _sparse(17 << 20), "more than an entry's 16 MiB"),
    ("link.json", lambda p: p.symlink_to("/etc/passwd"), "outside the folder"),
    ("fifo.json", lambda p: os.mkfifo(p), "not a regular file"),
])
def test_a_malformed_entry_is_one_error_line_naming_its_file(tmp_path, capsys, name, content, problem):
    board = _board_with(tmp_path, name, content)
    before = _files(board) if name != "fifo.json" else None
    for command in (["leaderboard", "show", "--board", str(board)],
                    ["leaderboard", "site", "--board", str(board), "--out", str(tmp_path / "site")]):
        assert main(command) == 2
        line = _one_error_line(capsys.readouterr().err)
        assert name in line
        if problem:
            assert problem in line
    assert not (tmp_path / "site").exists()
    if before is not None:
        assert _files(board) == before


def test_board_folders_that_cannot_be_used(tiny, tmp_path, capsys, cli_on_tiny):
    _, store, _, _, _ = tiny
    pred = _predictions(tiny, tmp_path / "p.zarr")
    a_file = tmp_path / "board.txt"
    a_file.write_text("not a board\n")
    for command in (["leaderboard", "add", pred, "--data", store, "--board", str(a_file)],
                    ["leaderboard", "rescore", pred, "--data", store, "--board", str(a_file)],
                    ["leaderboard", "show", "--board", str(a_file)]):
        assert main(command) == 2
        assert "is a file, not a leaderboard folder" in _one_error_line(capsys.readouterr().err)
    assert a_file.read_text() == "not a board\n"
    entries_file = tmp_path / "board"
    entries_file.mkdir()
    (entries_file / "entries").write_text("x")
    assert main(["leaderboard", "add", pred, "--data", store, "--board", str(entries_file)]) == 2
    assert "entries' is not a folder" in _one_error_line(capsys.readouterr().err)
    site_file = tmp_path / "site-file"
    (site_file / "entries").mkdir(parents=True)
    (site_file / "site").write_text("x")
    assert main(["leaderboard", "add", pred, "--data", store, "--board", str(site_file)]) == 2
    assert "site' is not a folder" in _one_error_line(capsys.readouterr().err)
    linked = tmp_path / "linked"
    linked.mkdir()
    (linked / "entries").symlink_to(tmp_path / "elsewhere", target_is_directory=True)
    assert main(["leaderboard", "show", "--board", str(linked)]) == 2
    assert "is not a folder (a file or a link)" in _one_error_line(capsys.readouterr().err)
    # a board that cannot be created (sysfs takes no folders, not even from root)
    assert main(["leaderboard", "add", pred, "--data", store, "--board", "/sys/dogma-bench-board"]) == 2
    assert "cannot write to the leaderboard folder '/sys/dogma-bench-board'" in _one_error_line(capsys.readouterr().err)


def _add_with_a_file_size_limit(pred: str, store: str, board: str, fingerprint: str, limit: int, results) -> None:
    """``leaderboard add`` in this (spawned) process where no file may grow past ``limit`` bytes: the
    kernel refuses such writes with EFBIG, as a full disk refuses them with ENOSPC."""
    import resource
    import signal

    from dogma_bench.cli import main
    from dogma_bench.leaderboard import board as board_module

    board_module.submit = functools.partial(board_module.submit, required_fingerprint=fingerprint)
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a killed process
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["leaderboard", "add", pred, "--data", store, "--board", board])
    results.put((code, err.getvalue()))


def test_a_failed_write_leaves_the_board_as_it_was(tiny, tmp_path, capsys, cli_on_tiny):
    _, store, fingerprint, _, _ = tiny
    board = tmp_path / "board"
    assert main(["leaderboard", "add", _predictions(tiny, tmp_path / "a.zarr"), "--data", store,
                 "--board", str(board)]) == 0
    before = _files(board)
    entry_bytes = max(p.stat().st_size for p in (board / "entries").iterdir())
    page_bytes = min(p.stat().st_size for p in (board / "site" / "entries").iterdir())
    assert entry_bytes + 1000 < page_bytes  # the limit lets the entry through and stops the site
    pred = _predictions(tiny, tmp_path / "b.zarr", model="second", shift=0.5)
    context = multiprocessing.get_context("spawn")
    results = context.Queue()
    worker = context.Process(target=_add_with_a_file_size_limit,
                             args=(pred, store, str(board), fingerprint, entry_bytes + 1000, results))
    worker.start()
    code, err = results.get(timeout=300)
    worker.join(timeout=60)
    line = _one_error_line(err)
    assert code == 2 and "cannot write the leaderboard" in line and "File too large" in line and "nothing was added" in line
    assert _files(board) == before  # no entry, README and site unchanged, no temporaries left
    assert sorted(p.name for p in board.iterdir()) == [".lock", "README.md", "entries", "site"]


def test_a_killed_writers_temporaries_are_cleaned_by_the_next_add(tiny, tmp_path, capsys, cli_on_tiny):
    _, store, _, _, _ = tiny
    board = tmp_path / "board"
    (board / "entries").mkdir(parents=True)
    stale = [board / ".README.md.99999.tmp", board / "entries" / ".x--y.json.99999.tmp"]
    for path in stale:
        path.write_text("half")
    (board / ".site.99999.tmp" / "entries").mkdir(parents=True)
    assert main(["leaderboard", "add", _predictions(tiny, tmp_path / "a.zarr"), "--data", store,
                 "--board", str(board)]) == 0, capsys.readouterr().err
    assert sorted(p.name for p in board.iterdir()) == [".lock", "README.md", "entries", "site"]
    assert [p.name for p in (board / "entries").iterdir()] == ["dogma-bench--naive-velocity.json"]
    dry = main(["leaderboard", "add", _predictions(tiny, tmp_path / "b.zarr", shift=0.2), "--data", store,
                "--board", str(board), "--dry-run"])
    assert dry == 2 and "already has" in _one_error_line(capsys.readouterr().err)  # same names: refused in a dry run too
    assert len(load_entries(board)) == 1
