"""The data set page's facts (``data_info`` for :func:`~dogma_bench.leaderboard.site.build_site`) from a store."""

from __future__ import annotations

from pathlib import Path

__all__ = ["dataset_info"]


def dataset_info(data: str | Path, picture_png: Path) -> dict:
    """Recipe name, fingerprint, split sizes, class counts of the store ``data``, and a picture of one
    frame (the middle frame of the first test sequence, truth boxes drawn) written to ``picture_png``."""
    from dogma_bench.dogma.render import save_dogma
    from dogma_bench.store import open_store
    from dogma_bench.store.check import store_info

    store = open_store(data)
    info = store_info(store)
    data_info = {
        "name": (store.attrs.get("recipe") or {}).get("name") or Path(str(data)).stem,
        "fingerprint": info.fingerprint, "splits": info.splits, "frames": info.frames, "classes": info.objects,
    }
    complete = [s for s in (store.splits.get("test") or []) + store.sequences if store.is_complete(s)]
    if complete:
        seq = complete[0]
        t = store.frames(seq) // 2
        boxes = store.truth_boxes(seq)
        save_dogma(store.dogma(seq, slice(t, t + 1))[0], store.grid, picture_png, boxes=boxes[boxes["frame"] == t],
                   title=f"{data_info['name']}: sequence {seq}, frame {t} (green: truth boxes)")
        data_info["picture_png"] = str(picture_png)
        data_info["picture_caption"] = f"sequence {seq}, frame {t}: occupancy, cell velocities and the truth boxes"
    return data_info
