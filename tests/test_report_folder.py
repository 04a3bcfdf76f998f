"""``evaluate`` never rewrites files that git tracks: a report folder holding tracked files is refused."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from dogma_bench.cli import main
from dogma_bench.evaluate.run import tracked_files

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")

REPO = Path(__file__).resolve().parents[1]


def _git(folder: Path, *args: str) -> None:
    subprocess.run(["git", "-C", str(folder), *args], check=True, capture_output=True)


@pytest.fixture
def repo(tmp_path) -> Path:
    _git(tmp_path, "init", "-q")
    (tmp_path / "kept").mkdir()
    (tmp_path / "kept" / "table.md").write_text("committed\n")
    _git(tmp_path, "add", "kept/table.md")
    (tmp_path / "scratch").mkdir()
    (tmp_path / "scratch" / "note.txt").write_text("not tracked\n")
    return tmp_path


def test_tracked_files(repo, tmp_path_factory):
    assert tracked_files(repo / "kept") == ["table.md"]
    assert tracked_files(repo / "scratch") == []
    assert tracked_files(repo / "missing") == []
    assert tracked_files(tmp_path_factory.mktemp("outside")) == []


def test_evaluate_refuses_a_tracked_folder(repo, capsys):
    code = main(["evaluate", str(repo / "pred.zarr"), "--data", str(repo / "data.zarr"), "--out", str(repo / "kept")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("error: ") and "tracked by git" in err and "--overwrite" in err
    assert (repo / "kept" / "table.md").read_text() == "committed\n"
    # past the check, the next problem is named (here: no such data set); --overwrite-tracked is
    # the former name of --overwrite (issue 20 folded it into the one output rule)
    for flag in ("--overwrite", "--overwrite-tracked"):
        code = main(["evaluate", str(repo / "pred.zarr"), "--data", str(repo / "data.zarr"), "--out", str(repo / "kept"),
                     flag])
        err = capsys.readouterr().err
        assert code == 2 and "tracked by git" not in err and "--overwrite" not in err


def test_report_folders_are_ignored_and_none_is_committed():
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    assert not [f for f in tracked_files(REPO) if f.startswith("report/")]
    ignored = subprocess.run(["git", "-C", str(REPO), "check-ignore", "-q", "report/metrics.json"], check=False)
    assert ignored.returncode == 0, "report/ is not ignored by .gitignore"
