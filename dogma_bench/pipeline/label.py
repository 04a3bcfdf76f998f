"""Labelling a store in place: ``label_store(path)``, sequence by sequence, resumable.

Per sequence: read its DOGMa, run :func:`dogma_bench.labels.generate_labels`, rewrite
``labels/cells`` and ``labels/boxes``, recompute the sequence digest from what is stored; then
the store fingerprint. The ``labels`` group's ``status`` is ``"writing"`` while a sequence is
being labelled and ``"generated"`` (with the parameters used) when it is done, so a killed run
picks up where it stopped and a finished sequence is not labelled twice.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np
import zarr

from dogma_bench.labels import LabelParams
from dogma_bench.conventions import occupancy_probability
from dogma_bench.labels.generate import labels_from_occupancy
from dogma_bench.store.fingerprint import array_digest, finalize_store, restamp_digest
from dogma_bench.store.format import LABEL_BOX_COLUMNS, LABELS_GENERATED, LABELS_UNAVAILABLE, SEQUENCES, StoreError
from dogma_bench.limits import check_budget
from dogma_bench.store.read import open_store
from dogma_bench.store.tables import write_table

__all__ = ["label_sequence", "label_store", "params_dict", "LABELLED", "UNAVAILABLE"]

LABELLED = LABELS_GENERATED
UNAVAILABLE = LABELS_UNAVAILABLE  # written before moving-ego labels existed; such sequences are relabelled


def label_sequence(group: zarr.Group, grid, dt: float, params: LabelParams, masses=None,
                   known: dict | None = None) -> dict:
    """Label one (complete) sequence group in place; returns counts.

    ``masses`` (float16 ``[T, 2, rows, cols]``, the stored ``m_occ, m_free``) and ``known`` (the
    digests of arrays written in this process, :func:`restamp_digest`) spare a build reading back
    what it has just written; without them both come from the store.
    """
    labels = group["labels"]
    labels.attrs["status"] = "writing"
    poses = group["ego_pose"][...]
    if masses is None:
        masses = group["dogma"][:, :2]  # m_occ and m_free are all the rule reads
    variance = None
    if np.abs(poses[:, :2] - poses[:1, :2]).max() > 0.1 * grid.resolution:  # a moving ego also checks the filter's velocity variance
        variance = group["dogma"][:, 4:6].astype(np.float32).sum(axis=1)
    cells, boxes = labels_from_occupancy(occupancy_probability(masses), grid, dt, params, ego_poses=poses,
                                         velocity_variance=variance)
    arr = labels["cells"]
    cells = np.asarray(cells, dtype=arr.dtype)
    arr[...] = cells  # one call: the store encodes the frames' chunks together
    # the labels' arrays were just rewritten: never taken from ``known`` but from what was written
    written = {k: v for k, v in (known or {}).items() if not k.startswith("labels/")}
    written["labels/cells"] = (str(cells.dtype), cells.shape, array_digest(cells))
    for col, values in write_table(group, "labels/boxes", boxes, LABEL_BOX_COLUMNS).items():
        written[f"labels/boxes/{col}"] = (str(values.dtype), values.shape, array_digest(values))
    restamp_digest(group, written)
    labels.attrs.update({"status": LABELLED, "params": params_dict(params)})
    return {"boxes": int(len(boxes)), "tracks": int(boxes["track_id"].nunique()) if len(boxes) else 0}


def params_dict(params: LabelParams) -> dict:
    """The label parameters as plain JSON (stored beside the labels, compared on resume)."""
    return {k: {kk: float(vv) if isinstance(vv, float) else vv for kk, vv in v.items()} for k, v in asdict(params).items()}


def label_store(path: str, params: LabelParams | None = None, progress=None) -> dict:
    """Label every sequence of a store that is not labelled with ``params`` yet; returns a summary."""
    params = params or LabelParams()
    store = open_store(path)
    if store.attrs.get("source", "simulation") not in ("simulation", "kitti", "nuscenes"):
        raise StoreError(f"{path!r}: unknown source {store.attrs.get('source')!r}")
    root = zarr.open_group(str(path), mode="r+")
    parent = root[SEQUENCES]
    wanted = params_dict(params)
    done, kept = [], []
    for seq in store.sequences:
        if not store.is_complete(seq):
            raise StoreError(f"sequence {seq} of {path!r} is incomplete; finish the build first")
        group = parent[seq]
        attrs = dict(group["labels"].attrs)
        if attrs.get("status") == LABELLED and attrs.get("params") == wanted:
            kept.append(seq)
        else:
            grid = store.grid
            # the whole sequence at once: float16 masses, float32 P_O and its working copies, the cells
            check_budget(16 * store.frames(seq) * grid.rows * grid.cols,
                         f"store {str(path)!r}: labelling {seq} ({store.frames(seq)} frames of {grid.rows} × {grid.cols} cells)")
            label_sequence(group, grid, store.dt, params)
            done.append(seq)
        if progress:
            progress(seq)
    fingerprint = finalize_store(root, store.sequences)
    return {"labelled": done, "kept": kept, "fingerprint": fingerprint}
