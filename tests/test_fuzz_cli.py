"""Every command of the CLI, driven with damaged inputs, answers with one ``error:`` line and exit
code 2, never a traceback; and the top-level handler maps the failures no reader catches (a full
disk, a read-only output, memory, a library decoding an input, a bug) to one line.

The commands are listed from the typer app itself: a command added without cases here fails
:func:`test_every_command_has_damaged_input_cases`. Each command takes its inputs from
placeholders (``{store}``, ``{pred}``, ``{ckpt}`` …); every placeholder has a list of damages
(missing, garbage bytes, cut short, a folder where a file goes, wrong JSON types…). The cases are
the product, in a fixed order; a fixed-seed sample of them runs by default, the rest under
``-m slow``.
"""

from __future__ import annotations

import dataclasses
import errno
import http.server
import json
import os
import random
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest
import torch
import typer.main
import zarr

import dogma_bench.atomic
import dogma_bench.evaluate.run
from dogma_bench.cli import app, describe_failure, main
from dogma_bench.evaluate.reference import naive_prediction_set
from dogma_bench.pipeline import build_store
from dogma_bench.sim import load_recipe
from dogma_bench.store import open_store
from tests.conftest import DATASETS, ROOT
from tests.kitti_layouts import write_raw_drive
from tests.nuscenes_layout import write_nuscenes

SEED = 28
FAST_SHARE = 0.3  # of the cases beyond the first damage of each input, the share that runs by default
BOARD = ROOT / "leaderboard"


# the clean inputs, made once


@pytest.fixture(scope="module")
def clean(tmp_path_factory) -> dict[str, Path]:
    work = tmp_path_factory.mktemp("fuzz-clean")
    recipe = load_recipe(DATASETS / "tiny.toml")
    # two sequences of 10 frames: one to train on, one to test
    recipe = dataclasses.replace(recipe, frames=10, splits=dataclasses.replace(recipe.splits, val=0.0, test=0.5))
    build_store(recipe, work / "tiny.zarr", sequences=2, workers=1, progress=False)
    naive_prediction_set(open_store(work / "tiny.zarr"), "test", out=work / "pred.zarr")
    run = work / "run"  # a checkpoint of this grid, so that a damaged field is what a command meets first
    assert main(["train", "--model", "cnn", "--data", str(work / "tiny.zarr"), "--out", str(run), "--window", "4",
                 "--max-steps", "1"]) == 0
    shutil.copy(run / "model.pt", work / "model.pt")
    board = work / "board"
    shutil.copytree(BOARD / "entries", board / "entries")
    kitti = work / "kitti"
    write_raw_drive(kitti, frames=3)
    nuscenes = work / "nuscenes"
    write_nuscenes(nuscenes, sweeps=4)
    return {"store": work / "tiny.zarr", "pred": work / "pred.zarr", "ckpt": run / "model.pt", "ckpt2": work / "model.pt",
            "recipe": DATASETS / "tiny.toml", "run": run, "board": board, "kitti": kitti, "nuscenes": nuscenes}


# damages: each takes the clean input and a scratch folder, and returns the damaged path


def _copy(src: Path, scratch: Path) -> Path:
    dst = scratch / src.name
    (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
    return dst


def _garbage(rng: random.Random, n: int = 600) -> bytes:
    return bytes(rng.randrange(256) for _ in range(n))


def missing(src: Path, scratch: Path, rng: random.Random) -> Path:
    return scratch / f"no-such-{src.name}"


def garbage_file(src: Path, scratch: Path, rng: random.Random) -> Path:
    path = scratch / src.name
    path.write_bytes(_garbage(rng))
    return path


def empty_folder(src: Path, scratch: Path, rng: random.Random) -> Path:
    path = scratch / src.name
    path.mkdir()
    return path


def _edit_json(path: Path, edit: Callable[[dict], None]) -> None:
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _zarr_json_garbage(pattern: str):
    def damage(src, scratch, rng):
        path = _copy(src, scratch)
        for target in sorted(path.glob(pattern)):
            target.write_bytes(_garbage(rng))
        return path
    damage.__name__ = f"garbage {pattern}"
    return damage


def _zarr_json_cut(relative: str):
    def damage(src, scratch, rng):
        path = _copy(src, scratch)
        target = path / relative
        target.write_bytes(target.read_bytes()[: target.stat().st_size // 2])
        return path
    damage.__name__ = f"cut short {relative}"
    return damage


def _attribute(key: str, value, relative: str = "zarr.json"):
    def damage(src, scratch, rng):
        path = _copy(src, scratch)
        _edit_json(path / relative, lambda d: d["attributes"].__setitem__(key, value))
        return path
    damage.__name__ = f"{relative} {key}={json.dumps(value)[:30]}"
    return damage


def _first_chunk(folder: Path) -> Path:
    return next(p for p in sorted(folder.rglob("*")) if p.is_file() and p.name != "zarr.json")


def _chunk_garbage(pattern: str):
    def damage(src, scratch, rng):
        path = _copy(src, scratch)
        for folder in sorted(p for p in path.glob(pattern) if p.is_dir()):
            chunk = _first_chunk(folder)
            chunk.write_bytes(_garbage(rng, chunk.stat().st_size or 64))
        return path
    damage.__name__ = f"garbage chunk of {pattern}"
    return damage


def store_grid_rows_text(src, scratch, rng):
    path = _copy(src, scratch)
    _edit_json(path / "zarr.json", lambda d: d["attributes"]["grid"].__setitem__("rows", "sixty-four"))
    return path


def store_huge_grid(src, scratch, rng):
    path = _copy(src, scratch)
    _edit_json(path / "zarr.json", lambda d: d["attributes"]["grid"].update(rows=10 ** 6, cols=10 ** 6))
    return path


def _torch_edit(edit: Callable[[dict], None], name: str):
    def damage(src, scratch, rng):
        data = torch.load(src, map_location="cpu", weights_only=True)
        edit(data)
        path = scratch / src.name
        torch.save(data, path)
        return path
    damage.__name__ = name
    return damage


def cut_short(src, scratch, rng):
    path = scratch / src.name
    path.write_bytes(src.read_bytes()[: src.stat().st_size // 3])
    return path


def empty_file(src, scratch, rng):
    path = scratch / src.name
    path.write_bytes(b"")
    return path


def recipe_text(text: str, name: str):
    def damage(src, scratch, rng):
        path = scratch / "recipe.toml"
        path.write_text(text)
        return path
    damage.__name__ = name
    return damage


def _entry_edit(edit: Callable[[dict], None], name: str):
    def damage(src, scratch, rng):
        path = _copy(src, scratch)
        entry = sorted((path / "entries").glob("*.json"))[0]
        _edit_json(entry, edit)
        return path
    damage.__name__ = name
    return damage


def entry_garbage(src, scratch, rng):
    path = _copy(src, scratch)
    sorted((path / "entries").glob("*.json"))[0].write_bytes(_garbage(rng))
    return path


def entries_a_file(src, scratch, rng):
    path = scratch / src.name
    path.mkdir()
    (path / "entries").write_bytes(_garbage(rng))
    return path


def history_garbage(src, scratch, rng):
    path = _copy(src, scratch)
    (path / "history.jsonl").write_bytes(_garbage(rng))
    return path


def history_wrong_types(src, scratch, rng):
    path = _copy(src, scratch)
    (path / "history.jsonl").write_text('{"step": "one", "loss": [1]}\n[]\n')
    return path


def kitti_oxts_garbage(src, scratch, rng):
    path = _copy(src, scratch)
    _first_chunk(next(path.rglob("oxts"))).write_bytes(_garbage(rng))
    return path


def kitti_sweep_cut(src, scratch, rng):
    path = _copy(src, scratch)
    sweep = sorted(next(path.rglob("velodyne_points")).rglob("*.bin"))[0]
    sweep.write_bytes(sweep.read_bytes()[:7])
    return path


def nuscenes_table(name: str, content: bytes | None, label: str):
    def damage(src, scratch, rng):
        path = _copy(src, scratch)
        (path / "v1.0-mini" / name).write_bytes(content if content is not None else _garbage(rng))
        return path
    damage.__name__ = label
    return damage


def under_a_file(src, scratch, rng):
    blocker = scratch / "a-file"
    blocker.write_text("not a folder\n")
    return blocker / "out"


def unwritable(src, scratch, rng):
    return Path("/proc/dogma-bench-fuzz/out")  # no one may create files in /proc, root included


DAMAGES: dict[str, list[Callable]] = {
    "store": [missing, garbage_file, empty_folder, _zarr_json_garbage("zarr.json"), _zarr_json_cut("zarr.json"),
              store_grid_rows_text, store_huge_grid, _attribute("sequences", ["../../etc"]),
              _attribute("sequences", {"seq-00000": 1}), _attribute("splits", "test"),
              _chunk_garbage("sequences/*/dogma"), _zarr_json_garbage("sequences/*/zarr.json")],
    "pred": [missing, garbage_file, empty_folder, _zarr_json_garbage("zarr.json"), _attribute("meta", ["model"]),
             _attribute("sequences", "seq-00001", "boxes/zarr.json"), _zarr_json_cut("boxes/x/zarr.json"),
             _chunk_garbage("dynamic/*")],
    "ckpt": [missing, garbage_file, cut_short, empty_file, empty_folder,
             _torch_edit(lambda d: d["grid"].__setitem__("rows", "x"), "grid rows text"),
             _torch_edit(lambda d: d["config"].__setitem__("in_channels", 10 ** 9), "10^9 input channels"),
             _torch_edit(lambda d: d.__setitem__("anchors", {"shapes": "wide"}), "anchors malformed"),
             _torch_edit(lambda d: d.__setitem__("model", "this:X"), "model names a module")],
    "recipe": [missing, empty_folder, garbage_file, recipe_text("frames = [\n", "TOML cut short"),
               recipe_text('frames = "many"\ngrid = "tiny"\n', "frames as text"),
               recipe_text('frames = 10\ngrid = "tiny"\n[sensors.a]\nbeams = 70588\nlayers = 128\n', "huge sensor")],
    "board": [garbage_file, entries_a_file, entry_garbage, _entry_edit(lambda d: d.pop("metrics"), "entry without metrics"),
              _entry_edit(lambda d: d.__setitem__("team", ["list"]), "team as a list")],
    "run": [missing, empty_folder, garbage_file, history_garbage, history_wrong_types],
    "kitti": [missing, garbage_file, empty_folder, kitti_oxts_garbage, kitti_sweep_cut],
    "nuscenes": [missing, garbage_file, empty_folder, nuscenes_table("scene.json", None, "scene.json garbage"),
                 nuscenes_table("sample_data.json", b'{"not": "a list"}', "sample_data.json a dict")],
    "out": [under_a_file, unwritable],
}

# the command line of each command with clean inputs in placeholders; {out} is a fresh output path
COMMANDS: dict[str, list[str]] = {
    "demo": ["demo", "--out", "{out}", "--sequences", "1"],
    "scene": ["scene", "{recipe}", "--out", "{out}.png"],
    "dogma": ["dogma", "{recipe}", "--out", "{out}.png"],
    "evaluate": ["evaluate", "{pred}", "--data", "{store}", "--out", "{out}"],
    "predict-naive": ["predict-naive", "--data", "{store}", "--out", "{out}.zarr"],
    "label-quality": ["label-quality", "{store}", "--split", "test", "--json", "{out}.json"],
    "label": ["label", "{store}"],
    "anchors": ["anchors", "{store}", "--split", "test"],
    "models": ["models"],
    "train": ["train", "--data", "{store}", "--out", "{out}", "--init-from", "{ckpt}", "--window", "4", "--max-steps", "1"],
    "predict": ["predict", "--checkpoint", "{ckpt}", "--data", "{store}", "--out", "{out}.zarr"],
    "average-checkpoints": ["average-checkpoints", "{ckpt}", "{ckpt2}", "--out", "{out}.pt"],
    "learning-curve": ["learning-curve", "{run}", "--out", "{out}.png"],
    "tune-decode": ["tune-decode", "--checkpoint", "{ckpt}", "--data", "{store}", "--split", "train", "--frames", "2"],
    "build": ["build", "{recipe}", "--out", "{out}.zarr", "--sequences", "1"],
    "recipes": ["recipes"],
    "info": ["info", "{store}"],
    "check": ["check", "{store}"],
    "import-kitti": ["import-kitti", "{kitti}", "--out", "{out}.zarr"],
    "import-nuscenes": ["import-nuscenes", "{nuscenes}", "--scene", "scene-0061", "--out", "{out}.zarr"],
    "view": ["view", "{store}", "--sequence", "seq-00000", "--predictions", "{pred}", "--out", "{out}.rrd"],
    "leaderboard add": ["leaderboard", "add", "{pred}", "--data", "{store}", "--board", "{board}"],
    "leaderboard rescore": ["leaderboard", "rescore", "{pred}", "--data", "{store}", "--board", "{board}"],
    "leaderboard show": ["leaderboard", "show", "--board", "{board}"],
    "leaderboard site": ["leaderboard", "site", "--out", "{out}", "--board", "{board}"],
    "leaderboard serve": ["leaderboard", "serve", "--port", "0", "--board", "{board}"],
}
#: inputs that stay clean (the second checkpoint to average with)
CLEAN_ONLY = {"ckpt2"}
#: commands without an input to damage (they read only the installed package): run once, clean
NO_INPUT = {"models", "recipes"}
#: commands whose cases are all heavy (they build or import before they reach a damaged part)
ALWAYS_SLOW = {"demo"}

#: damages in a part the command never reads: it succeeds (info reads no chunks, label finds the
#: store labelled and has nothing to do, anchors read the label boxes only, train --init-from
#: copies the weights into the model typed with --model and never resolves the checkpoint's name)
NOT_READ = {("info", "store", "garbage chunk of sequences/*/dogma"), ("label", "store", "garbage chunk of sequences/*/dogma"),
            ("anchors", "store", "garbage chunk of sequences/*/dogma"), ("train", "ckpt", "model names a module")}
#: `check` reports a damaged store as its findings: "broken: …" lines and exit code 1
CHECK_FINDING = re.compile(r"^(broken: .+|\d+ problem\(s\) in .+)$")

@dataclass(frozen=True)
class Case:
    command: str
    placeholder: str
    damage: Callable

    @property
    def id(self) -> str:
        return f"{self.command}|{self.placeholder}|{self.damage.__name__}"


def _commands_of_the_app() -> list[str]:
    def walk(cmd, prefix=()):
        if hasattr(cmd, "commands"):
            for name, sub in cmd.commands.items():
                yield from walk(sub, (*prefix, name))
        else:
            yield " ".join(prefix)

    return sorted(walk(typer.main.get_command(app)))


def _placeholders(argv: list[str]) -> list[str]:
    names = []
    for arg in argv:
        if arg.startswith("{") and "}" in arg:
            name = arg[1:arg.index("}")]
            if name not in names:
                names.append(name)
    return names


def _cases() -> list:
    rng = random.Random(SEED)
    params = []
    for command, argv in sorted(COMMANDS.items()):
        for placeholder in (p for p in _placeholders(argv) if p not in CLEAN_ONLY):
            for i, damage in enumerate(DAMAGES[placeholder]):
                case = Case(command, placeholder, damage)
                marks = []
                if command in ALWAYS_SLOW or (i > 0 and rng.random() > FAST_SHARE):
                    marks.append(pytest.mark.slow)
                params.append(pytest.param(case, id=case.id, marks=marks))
    return params


def test_every_command_has_damaged_input_cases():
    assert _commands_of_the_app() == sorted(COMMANDS), "a command of the CLI has no fuzz cases here (or one was removed)"
    for command, argv in COMMANDS.items():
        assert command in NO_INPUT or _placeholders(argv), f"{command} names no input to damage"
        assert set(_placeholders(argv)) <= set(DAMAGES) | CLEAN_ONLY


def _argv(argv: list[str], inputs: dict[str, Path], out: Path) -> list[str]:
    filled = []
    for arg in argv:
        for name, path in inputs.items():
            arg = arg.replace("{" + name + "}", str(path))
        filled.append(arg.replace("{out}", str(out)))
    return filled


def _no_serving(monkeypatch) -> None:
    """`leaderboard serve` on a board that passed every check stops at once instead of serving."""
    def stop(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(http.server.ThreadingHTTPServer, "serve_forever", stop)


@pytest.mark.parametrize("case", _cases())
def test_damaged_input_is_refused_in_one_line(case: Case, clean, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _no_serving(monkeypatch)
    scratch = tmp_path / "damaged"
    scratch.mkdir()
    rng = random.Random(f"{SEED}|{case.id}")
    inputs = dict(clean)
    if case.placeholder == "out":
        out = case.damage(tmp_path, scratch, rng)
    else:
        inputs[case.placeholder] = case.damage(clean[case.placeholder], scratch, rng)
        out = tmp_path / "out"
    argv = _argv(COMMANDS[case.command], inputs, out)
    monkeypatch.delitem(sys.modules, "this", raising=False)  # an import of it prints the Zen each time
    code = main(argv)
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert "Traceback" not in captured.err + captured.out, captured.err
    assert "The Zen of Python" not in captured.out + captured.err  # no module named by a file is imported
    if (case.command, case.placeholder, case.damage.__name__) in NOT_READ:
        assert code == 0, captured.err
        return
    if case.command == "check" and code == 1:
        findings = [line for line in (captured.out + captured.err).splitlines() if line.strip()]
        assert findings and all(CHECK_FINDING.match(line) for line in findings), captured.out + captured.err
        return
    assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), f"exit {code}: {captured.err}"
    assert "internal error" not in lines[0], lines[0]
    assert not (tmp_path / "out").exists() or case.placeholder == "out" or not any((tmp_path / "out").iterdir())


@pytest.mark.parametrize("command", sorted(NO_INPUT))
def test_commands_without_inputs_run_cleanly(command, capsys):
    assert main(COMMANDS[command]) == 0
    assert "Traceback" not in capsys.readouterr().err


# the top-level handler: failures no reader turns into a message


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in err, err
    return lines[0]


def _failing_replace(number: int):
    real = os.replace

    def replace(src, dst, *args, **kwargs):
        if ".tmp" in os.fspath(src) and not os.fspath(src).endswith(".old"):
            raise OSError(number, os.strerror(number), os.fspath(dst))
        return real(src, dst, *args, **kwargs)

    return replace


@pytest.mark.parametrize("number,words", [(errno.ENOSPC, "no space left on the device"),
                                          (errno.EROFS, "the file system is read-only"),
                                          (errno.EACCES, "permission denied")])
def test_a_failing_final_rename_is_one_line_and_keeps_the_old_output(clean, tmp_path, capsys, monkeypatch, number, words):
    out = tmp_path / "pred.zarr"
    assert main(["predict-naive", "--data", str(clean["store"]), "--out", str(out)]) == 0
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    capsys.readouterr()
    monkeypatch.setattr(dogma_bench.atomic.os, "replace", _failing_replace(number))
    code = main(["predict-naive", "--data", str(clean["store"]), "--out", str(out), "--overwrite"])
    line = _one_line(capsys)
    assert code == 2 and words in line and f"{out}" in line and ".tmp" not in line, line
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before  # the old set is whole
    assert [p.name for p in tmp_path.iterdir()] == ["pred.zarr"]  # no temporary left


def test_a_full_disk_while_writing_the_report(clean, tmp_path, capsys, monkeypatch):
    def full(results, out, against):
        Path(out).mkdir(parents=True, exist_ok=True)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # a write() names no file

    monkeypatch.setattr(dogma_bench.evaluate.run, "write_report", full)
    report = tmp_path / "report"
    code = main(["evaluate", str(clean["pred"]), "--data", str(clean["store"]), "--out", str(report)])
    line = _one_line(capsys)
    assert code == 2 and "no space left on the device" in line and f"--out {str(report)!r}" in line, line
    assert not report.exists() and list(tmp_path.iterdir()) == []


def test_memory_internal_and_decoding_errors(clean, tmp_path, capsys, monkeypatch):
    argv = ["evaluate", str(clean["pred"]), "--data", str(clean["store"]), "--out", str(tmp_path / "r")]

    def raising(error):
        def score(*args, **kwargs):
            raise error
        return score

    cases = [(MemoryError("Unable to allocate 7.28 TiB"), 2, ["out of memory", "7.28 TiB", "DOGMA_BENCH_MEMORY_BUDGET"]),
             (json.JSONDecodeError("Expecting value", "x", 0), 2, ["cannot be read", "JSONDecodeError", str(clean["pred"])]),
             (EOFError("Ran out of input"), 2, ["cannot be read", "EOFError"]),
             (zarr.errors.NodeTypeValidationError("node", "array", "group"), 2, ["cannot be read", "NodeTypeValidationError"]),
             (KeyError("sequence"), 1, ["internal error (KeyError: 'sequence')", "please report it", "DOGMA_BENCH_TRACEBACK=1"])]
    for error, expected, words in cases:
        monkeypatch.setattr(dogma_bench.evaluate.run, "score_prediction_set", raising(error))
        code = main(argv)
        line = _one_line(capsys)
        assert code == expected and all(w in line for w in words), line
        assert not (tmp_path / "r").exists()
    monkeypatch.setenv("DOGMA_BENCH_TRACEBACK", "1")
    with pytest.raises(KeyError):
        main(argv)


def test_usage_errors_keep_typers_message_and_code(capsys):
    assert main(["evaluate"]) == 2
    assert "Missing argument" in capsys.readouterr().err
    assert main(["--version"]) == 0


def test_messages_are_one_line_whatever_the_error_says():
    from dogma_bench.errors import DogmaBenchError

    message, code = describe_failure(DogmaBenchError("first\nsecond\r\nthird"), ["info", "x"])
    assert code == 2 and "\n" not in message and "\r" not in message and "third" in message
    message, code = describe_failure(PermissionError(errno.EACCES, "denied", "/x/.p.zarr.123.tmp"), ["predict"])
    assert message == "'/x/p.zarr': permission denied; choose a path this user may read or write, or change its permissions"
    assert code == 2
