import subprocess
import sys
from pathlib import Path

import pytest

from dogma_bench import __version__
from dogma_bench.cli import main
from tests.conftest import DATASETS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_help_and_version(capsys):
    code, out, _ = run(capsys, "--help")
    assert code == 0 and "scene" in out
    code, out, _ = run(capsys, "--version")
    assert code == 0 and out.strip() == f"dogma-bench {__version__}"


def test_console_script_is_installed():
    exe = Path(sys.executable).parent / "dogma-bench"
    result = subprocess.run([str(exe), "--version"], capture_output=True, text=True, check=False)
    assert result.returncode == 0 and __version__ in result.stdout


def test_scene_writes_a_picture(capsys, tmp_path):
    out = tmp_path / "pics" / "scene.png"
    code, stdout, _ = run(capsys, "scene", str(DATASETS / "tiny.toml"), "--seed", "2", "--frame", "3", "--out", str(out))
    assert code == 0, stdout
    data = out.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 20_000
    assert "road users" in stdout


@pytest.mark.parametrize(
    "args,words",
    [
        (["scene", "no/such/recipe.toml"], "does not exist"),
        (["scene", "{tiny}", "--out", "x.jpg"], "must end in one of"),
        (["scene", "{tiny}", "--frame", "500"], "past the recipe's"),
        (["scene", "{bad}"], "'scene.buildings'"),
        (["scene", "{tiny}", "--seed", "-4"], "seed"),
    ],
)
def test_scene_bad_input_is_one_clear_error(capsys, tmp_path, args, words):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene]\nbuildings = 4\n")
    args = [a.format(tiny=DATASETS / "tiny.toml", bad=bad) for a in args]
    if "--out" not in args:
        args += ["--out", str(tmp_path / "s.png")]
    code, out, err = run(capsys, *args)
    assert code == 2
    assert words in err
    assert "Traceback" not in err + out
    assert not (tmp_path / "s.png").exists()


def test_dogma_writes_a_picture(capsys, tmp_path):
    out = tmp_path / "dogma.png"
    code, stdout, _ = run(capsys, "dogma", str(DATASETS / "tiny.toml"), "--seed", "1", "--frame", "5", "--out", str(out))
    assert code == 0, stdout
    assert out.read_bytes().startswith(PNG_MAGIC)
    assert "64x64 cells" in stdout


@pytest.mark.parametrize("args,words", [(["--frame", "99"], "past the recipe's"), (["--out", "d.gif"], "must end in one of")])
def test_dogma_bad_input(capsys, tmp_path, args, words):
    code, out, err = run(capsys, "dogma", str(DATASETS / "tiny.toml"), *args)
    assert code == 2 and words in err and "Traceback" not in err + out
