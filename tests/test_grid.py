import numpy as np
import pytest

from dogma_bench.grid import PRESETS, GridSpec, preset


def test_cell_centre_convention_matches_design():
    g = GridSpec(rows=4, cols=6, resolution=0.5)
    x, y = g.cell_center(0, 0)
    assert (float(x), float(y)) == (0.25 - 1.5, 0.25 - 1.0)
    # row index grows northward, column index eastward
    x1, y1 = g.cell_center(1, 0)
    x2, y2 = g.cell_center(0, 1)
    assert y1 > y and x1 == x
    assert x2 > x and y2 == y


def test_ego_sits_at_the_centre():
    g = GridSpec(64, 64, 0.3)
    assert g.bounds == pytest.approx((-9.6, -9.6, 9.6, 9.6))
    assert g.cell_of(0.0, 0.0) == (32, 32)
    odd = GridSpec(901, 901, 0.15)
    x, y = odd.cell_center(450, 450)  # the centre cell of an odd grid is centred on the ego
    assert abs(float(x)) < 1e-9 and abs(float(y)) < 1e-9


def test_cell_metre_round_trip():
    g = preset("small")
    rows, cols = np.meshgrid(np.arange(g.rows), np.arange(g.cols), indexing="ij")
    x, y = g.cell_center(rows, cols)
    r, c = g.cell_of(x, y)
    assert np.array_equal(r, rows) and np.array_equal(c, cols)
    assert g.contains(x, y).all()
    assert not g.contains(g.width, 0.0)
    assert not g.contains(0.0, -g.height / 2 - 1e-6)


def test_cell_centers_array():
    g = GridSpec(3, 5, 1.0)
    x, y = g.cell_centers()
    assert x.shape == (3, 5)
    assert x[0].tolist() == [-2.0, -1.0, 0.0, 1.0, 2.0]
    assert y[:, 0].tolist() == [-1.0, 0.0, 1.0]


def test_presets():
    assert PRESETS["tiny"] == GridSpec(64, 64, 0.3)
    assert PRESETS["small"] == GridSpec(192, 192, 0.2)
    assert PRESETS["paper"] == GridSpec(901, 901, 0.15)
    with pytest.raises(ValueError, match="unknown grid preset 'huge'"):
        preset("huge")


@pytest.mark.parametrize("args,word", [((0, 4, 0.1), "rows"), ((4, -1, 0.1), "cols"), ((4, 4, 0.0), "resolution"),
                                       ((4, 4, float("nan")), "resolution"), ((4.5, 4, 0.1), "rows")])
def test_invalid_grid(args, word):
    with pytest.raises(ValueError, match=word):
        GridSpec(*args)
