import numpy as np
import pytest

from dogma_bench.labels import CellRule, cell_scores, label_cells, naive_cells

F, O, U = 0.1, 0.95, 0.5  # free, occupied, unknown P_O


def series(*values) -> np.ndarray:
    """One cell's P_O over time as a [T, 1, 1] sequence."""
    return np.asarray(values, dtype=np.float32)[:, None, None]


def test_passing_object_is_dynamic():
    lab = label_cells(series(F, F, F, O, O, O, F, F, F, F))[:, 0, 0]
    assert lab.tolist() == [0, 0, 0, 2, 2, 2, 0, 0, 0, 0]


def test_uncovered_wall_rises_from_unknown_and_stays_static():
    lab = label_cells(series(U, U, U, U, O, O, O, O, O, O))[:, 0, 0]
    assert lab.tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 1, 1]


def test_object_that_stops_for_a_while_stays_dynamic():
    p = series(F, F, F, O, O, O, O, O, O, O, O, F, F, F)
    lab = label_cells(p, CellRule(static_share=0.9))[:, 0, 0]
    assert (lab[3:11] == 2).all() and (lab[:3] == 0).all() and (lab[11:] == 0).all()


def test_arrival_without_leaving_and_leaving_without_arrival_are_dynamic():
    arrives = label_cells(series(F, F, F, F, F, F, O, O, O, O), CellRule(static_share=1.0))[:, 0, 0]
    assert (arrives[6:] == 2).all()
    leaves = label_cells(series(O, O, O, O, F, F, F, F, F, F), CellRule(static_share=1.0))[:, 0, 0]
    assert (leaves[:4] == 2).all()


def test_a_wall_that_flickers_free_for_a_frame_stays_static():
    lab = label_cells(series(O, O, O, F, O, O, O, O, F, O, O, O))[:, 0, 0]
    assert set(lab.tolist()) == {0, 1} and (lab[[0, 1, 2, 4, 5, 6, 7, 9]] == 1).all()
    short = label_cells(series(O, O, O, F, F, O, O), CellRule(static_share=1.0))[:, 0, 0]
    assert (short[[0, 1, 2, 5, 6]] == 1).all()  # two free frames: still shorter than min_free_frames


def test_cells_are_independent_and_vectorised():
    a = series(F, F, F, O, O, F, F, F)
    b = series(U, U, O, O, O, O, O, O)
    both = np.concatenate([a, b], axis=2)
    lab = label_cells(both)
    assert np.array_equal(lab[:, :, :1], label_cells(a)) and np.array_equal(lab[:, :, 1:], label_cells(b))


def test_naive_cells_follow_the_filter_speed():
    dogma = np.zeros((1, 7, 1, 3), np.float32)
    dogma[0, 0] = [0.95, 0.95, 0.1]
    dogma[0, 2] = [2.0, 0.3, 2.0]
    assert naive_cells(dogma)[0, 0].tolist() == [2, 1, 0]


def test_cell_scores():
    labels = np.zeros((1, 5, 5), np.uint8)
    truth = np.zeros((1, 5, 5), bool)
    truth[0, 2, 2] = True
    labels[0, 2, 2] = 2  # right
    labels[0, 2, 3] = 2  # one cell off: counted right with the default tolerance
    labels[0, 0, 0] = 2  # wrong
    labels[0, 4, 4] = 1
    s = cell_scores(labels, truth)
    assert (s["tp"], s["fp"], s["fn"]) == (2, 1, 0)
    assert s["precision"] == pytest.approx(2 / 3) and s["recall"] == 1.0
    assert cell_scores(labels, truth, tolerance_cells=0)["fp"] == 2


def test_bad_input():
    with pytest.raises(ValueError, match="T, rows, cols"):
        label_cells(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        label_cells(np.full((2, 2, 2), np.nan))
    with pytest.raises(ValueError, match="free < occupied"):
        CellRule(free=0.9, occupied=0.5)
