"""Occlusion census of a data set's truth: how much of it is hidden, and for how long at a stretch.

Definitions (docs/labels.md, "Occlusion census"):

- *in-grid* truth box-frame: a truth box whose centre lies inside the grid (the scoring protocol's
  rule, :meth:`dogma_bench.protocol.Protocol.inside_grid`);
- *hidden*: ``visibility < MIN_VISIBILITY`` (the visibility the simulator stores with each box);
- *gap*: a maximal run of consecutive in-grid hidden frames of one truth track whose frames just
  before and just after are in-grid and visible. A run that starts or ends the track, or that
  touches a frame outside the grid, is not a gap: nothing was seen on that side of it.

Gaps are counted in the length bins of :data:`GAP_BINS` (frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from dogma_bench.conventions import MIN_VISIBILITY
from dogma_bench.protocol import PROTOCOL

__all__ = ["CENSUS_COLUMNS", "GAP_BINS", "OcclusionCensus", "occlusion_census", "split_census", "track_gaps"]

#: gap length bins, frames: (label, shortest, longest) with ``None`` for no upper end
GAP_BINS: tuple[tuple[str, int, int | None], ...] = (("1-2", 1, 2), ("3-7", 3, 7), ("8-19", 8, 19), (">=20", 20, None))

#: columns of :attr:`OcclusionCensus.sequences`
CENSUS_COLUMNS = ["sequence", "box_frames", "hidden", "hidden_share", "gaps",
                  *[f"gaps_{label}" for label, _, _ in GAP_BINS], "gaps_>=8", "longest_gap"]


def track_gaps(frames: np.ndarray, in_grid: np.ndarray, hidden: np.ndarray) -> list[tuple[int, int]]:
    """The gaps of one truth track as ``(first frame, length in frames)``, in frame order.

    Args:
        frames: int ``[N]`` the track's frame numbers, ascending.
        in_grid: bool ``[N]`` the box centre lies inside the grid.
        hidden: bool ``[N]`` visibility below the threshold.
    """
    visible = in_grid & ~hidden
    out = []
    n = len(frames)
    i = 0
    while i < n:
        if not (in_grid[i] and hidden[i]):
            i += 1
            continue
        j = i
        while j + 1 < n and in_grid[j + 1] and hidden[j + 1] and frames[j + 1] == frames[j] + 1:
            j += 1
        before = i > 0 and visible[i - 1] and frames[i - 1] == frames[i] - 1
        after = j + 1 < n and visible[j + 1] and frames[j + 1] == frames[j] + 1
        if before and after:
            out.append((int(frames[i]), j - i + 1))
        i = j + 1
    return out


def _bin_counts(lengths: list[int]) -> dict[str, int]:
    a = np.asarray(lengths, dtype=np.int64)
    out = {}
    for label, lo, hi in GAP_BINS:
        out[f"gaps_{label}"] = int(((a >= lo) & (a <= (hi if hi is not None else np.iinfo(np.int64).max))).sum())
    out["gaps_>=8"] = int((a >= 8).sum())
    return out


@dataclass(frozen=True)
class OcclusionCensus:
    """The census of a set of sequences.

    Attributes:
        sequences: one row per sequence, columns :data:`CENSUS_COLUMNS` (``box_frames``: in-grid
            truth box-frames; ``hidden``: those hidden; ``gaps_<bin>``: gaps by length).
        gaps: every gap, columns ``sequence, track_id, first_frame, frames``.
    """

    sequences: pd.DataFrame
    gaps: pd.DataFrame

    @property
    def box_frames(self) -> int:
        return int(self.sequences["box_frames"].sum())

    @property
    def hidden(self) -> int:
        return int(self.sequences["hidden"].sum())

    @property
    def hidden_share(self) -> float:
        return self.hidden / self.box_frames if self.box_frames else 0.0

    def totals(self) -> dict:
        """The whole set: counts summed over its sequences, per-sequence means and minima of the
        gap counts, and the hidden share's minimum over the sequences (JSON-ready)."""
        seq = self.sequences
        n = len(seq)
        # {key in the totals: column}: "all" for every gap, the bin's label for one bin
        gap_cols = {"all": "gaps", **{label: f"gaps_{label}" for label, _, _ in GAP_BINS}, ">=8": "gaps_>=8"}
        return {
            "sequences": n,
            "box_frames": self.box_frames,
            "hidden": self.hidden,
            "hidden_share": self.hidden_share,
            "gaps": {k: int(seq[c].sum()) for k, c in gap_cols.items()},
            "per_sequence_mean": {k: float(seq[c].mean()) if n else 0.0 for k, c in gap_cols.items()},
            "per_sequence_min": {**{k: int(seq[c].min()) if n else 0 for k, c in gap_cols.items()},
                                 "hidden_share": float(seq["hidden_share"].min()) if n else 0.0},
            "longest_gap": int(seq["longest_gap"].max()) if n else 0,
            "min_visibility": MIN_VISIBILITY,
        }


def occlusion_census(truth: pd.DataFrame, grid_half_extent: float, min_visibility: float = MIN_VISIBILITY,
                     sequences: list[str] | None = None) -> OcclusionCensus:
    """The occlusion census (module docstring) of ``truth``.

    Args:
        truth: truth boxes with ``sequence, frame, track_id, x, y, visibility`` (m, grid frame).
        grid_half_extent: half the grid's width (m).
        min_visibility: boxes less visible than this are hidden.
        sequences: the sequences to report, in this order (default: those in ``truth``, sorted);
            one without truth rows gets a row of zeros.
    """
    missing = [c for c in ("sequence", "frame", "track_id", "x", "y", "visibility") if c not in truth.columns]
    if missing:
        raise ValueError(f"truth lacks column(s) {', '.join(missing)}")
    t = truth[["sequence", "frame", "track_id", "x", "y", "visibility"]].copy()
    t["sequence"] = t["sequence"].astype(str)
    t["in_grid"] = np.asarray(PROTOCOL.inside_grid(t["x"].to_numpy(), t["y"].to_numpy(), grid_half_extent), bool)
    t["hidden"] = t["visibility"].to_numpy() < min_visibility
    t = t.sort_values(["sequence", "track_id", "frame"], kind="stable")
    names = sorted(t["sequence"].unique()) if sequences is None else [str(s) for s in sequences]
    gaps = []
    for (seq, tid), g in t.groupby(["sequence", "track_id"], sort=True):
        frames = g["frame"].to_numpy(np.int64)
        hidden = g["hidden"].to_numpy()
        in_grid = g["in_grid"].to_numpy()
        gaps += [(seq, int(tid), first, length) for first, length in track_gaps(frames, in_grid, hidden)]
    gap_df = pd.DataFrame(gaps, columns=["sequence", "track_id", "first_frame", "frames"])
    rows = []
    by_seq = {s: g for s, g in t.groupby("sequence", sort=False)}
    gaps_by_seq = {s: g["frames"].tolist() for s, g in gap_df.groupby("sequence", sort=False)}
    for seq in names:
        g = by_seq.get(seq)
        box_frames = int(g["in_grid"].sum()) if g is not None else 0
        hidden = int((g["in_grid"] & g["hidden"]).sum()) if g is not None else 0
        lengths = gaps_by_seq.get(seq, [])
        rows.append({"sequence": seq, "box_frames": box_frames, "hidden": hidden,
                     "hidden_share": hidden / box_frames if box_frames else 0.0, "gaps": len(lengths),
                     **_bin_counts(lengths), "longest_gap": max(lengths, default=0)})
    return OcclusionCensus(sequences=pd.DataFrame(rows, columns=CENSUS_COLUMNS), gaps=gap_df)



def split_census(store, split: str, sequences: int | None = None) -> OcclusionCensus:
    """The census of a store's ``split`` (its first ``sequences`` sequences if given) from the
    truth boxes it holds; only complete sequences count."""
    from dogma_bench.store.format import SEQUENCES

    parent = store.root[SEQUENCES]
    names = [s for s in store.split(split)[:sequences] if s in parent and parent[s].attrs.get("complete")]
    tables = [store.truth_boxes(s) for s in names]
    columns = ["sequence", "frame", "track_id", "x", "y", "visibility"]
    truth = pd.concat(tables, ignore_index=True) if tables else pd.DataFrame(columns=columns)
    return occlusion_census(truth, store.grid.width / 2, sequences=names)
