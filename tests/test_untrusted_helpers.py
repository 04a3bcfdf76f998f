"""The shared guards for text, sizes and folders that come from strangers."""

from __future__ import annotations

import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import pytest

from dogma_bench.confined import EscapingPathError, check_confined, check_relative_key
from dogma_bench.limits import DEFAULT_MEMORY_BUDGET, ENV_VAR, ResourceLimitError, check_budget, memory_budget
from dogma_bench.untrusted_text import markdown_cell, one_line, plot_label


def test_markdown_cell_is_one_literal_cell():
    hostile = "Dogma | Bench\n| 1 | evil |\r<img src=http://x> ![x](http://y) [a](b) *b* `c` ~~d~~ &amp;"
    cell = markdown_cell(hostile)
    assert "\n" not in cell and "\r" not in cell
    assert "<img" not in cell and "![" not in cell and "](" not in cell
    # every pipe escaped: the cell cannot add a column
    assert cell.count("|") == cell.count("\\|") == 4
    assert "&lt;img" in cell and "&amp;amp;" in cell
    assert markdown_cell("convlstm-truth") == "convlstm-truth"


def test_one_line_bounds_length():
    assert one_line("a\x00b\u2028c") == "a b c"
    assert len(one_line("x" * 1000, limit=50)) == 50


def test_plot_label_is_literal_for_matplotlib(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [0, 1], label=plot_label("cost $x^{"))
    ax.set_title(plot_label("a $b$ c"))
    ax.legend()
    fig.savefig(tmp_path / "p.png")  # mathtext would raise on the unbalanced "$x^{"
    plt.close(fig)
    assert ax.get_title() == r"a \$b\$ c"


def test_memory_budget_from_environment(monkeypatch):
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert memory_budget() == DEFAULT_MEMORY_BUDGET
    monkeypatch.setenv(ENV_VAR, "16G")
    assert memory_budget() == 16 << 30
    monkeypatch.setenv(ENV_VAR, "1.5M")
    assert memory_budget() == int(1.5 * (1 << 20))
    check_budget(1 << 20, "one MiB")
    with pytest.raises(ResourceLimitError, match=r"a grid of 10 × 10 cells needs 2\.0 MiB.*DOGMA_BENCH_MEMORY_BUDGET"):
        check_budget(2 << 20, "a grid of 10 × 10 cells")
    with pytest.raises(ResourceLimitError):
        check_budget(float("nan"), "nan bytes")
    monkeypatch.setenv(ENV_VAR, "lots")
    with pytest.raises(ResourceLimitError, match="not a size"):
        memory_budget()


def test_check_confined_refuses_links_out_and_special_files(tmp_path):
    root = tmp_path / "pred.zarr"
    (root / "boxes").mkdir(parents=True)
    (root / "boxes" / "x").write_bytes(b"1")
    os.symlink(root / "boxes" / "x", root / "boxes" / "inside")  # a link that stays inside is fine
    check_confined(root, "prediction set")
    outside = tmp_path / "truth"
    outside.write_bytes(b"2")
    os.symlink(outside, root / "boxes" / "y")
    with pytest.raises(EscapingPathError, match=r"'boxes/y' is a link to .*outside the folder"):
        check_confined(root, "prediction set")
    os.unlink(root / "boxes" / "y")
    os.symlink("/dev/zero", root / "boxes" / "z")
    with pytest.raises(EscapingPathError, match="outside the folder"):
        check_confined(root, "prediction set")
    os.unlink(root / "boxes" / "z")
    os.mkfifo(root / "boxes" / "fifo")
    with pytest.raises(EscapingPathError, match="not a regular file"):
        check_confined(root, "prediction set")
    os.unlink(root / "boxes" / "fifo")
    linked_root = tmp_path / "alias.zarr"
    os.symlink(root, linked_root)  # the folder itself may be a link
    check_confined(linked_root, "prediction set")


@pytest.mark.parametrize("key", ["../x", "/etc/passwd", "a/../b", "a//b", "a\\b", "", ".", "a\nb"])
def test_check_relative_key_refuses_paths_out(key):
    with pytest.raises(EscapingPathError):
        check_relative_key(key, "store")


def test_check_relative_key_keeps_plain_names():
    assert check_relative_key("seq-00000", "store") == "seq-00000"
    assert check_relative_key("dynamic/seq-00000", "store") == "dynamic/seq-00000"
