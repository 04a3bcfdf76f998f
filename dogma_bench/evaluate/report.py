"""Reports: metrics.json, the side-by-side table (Markdown, CSV, LaTeX), ROC, PR and HOTA plots.

The table is one pandas DataFrame (:func:`score_table`): Markdown by ``DataFrame.to_markdown``
(tabulate), CSV by ``to_csv`` (plain numbers, ``<column>_low`` / ``<column>_high`` for the
intervals), LaTeX by ``to_latex`` (which escapes the text). A value with a bootstrap interval
reads ``0.262 [0.21, 0.31]`` (``docs/scoring-protocol.md``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from dogma_bench.conventions import MIN_VISIBILITY  # noqa: E402
from dogma_bench.paper import paper_curves  # noqa: E402  (re-exported: the report draws them)
from dogma_bench.untrusted_text import plot_label  # noqa: E402  (model names are a submission's text)

__all__ = ["Column", "TABLE_COLUMNS", "COMPACT_COLUMNS", "table_rows", "score_table", "caption", "format_value",
           "write_report", "paper_curves"]


@dataclass(frozen=True)
class Column:
    """One column of the score table: where its value (and interval) sit in a model's results."""

    key: str
    title: str
    path: tuple = ()
    interval: tuple | None = None
    digits: int = 3


def _rmse(key: str, title: str, digits: int = 3) -> Column:
    return Column(key, title, ("detection", "rmse", key), ("detection", "rmse", f"{key}_interval"), digits)


# the ranking columns first (AP, AUC), the paper's Table I errors, the nuScenes view, occlusion,
# tracking, then the paper protocol (against the labels) where the headline is the truth
TABLE_COLUMNS = [
    Column("model", "Model"),
    Column("ap", "AP", ("detection", "ap"), ("detection", "ap_interval")),
    Column("ap_iou_0.3", "AP@IoU0.3", ("detection", "ap_iou_0.3"), ("detection", "ap_iou_0.3_interval")),
    Column("auc", "AUC", ("segmentation", "auc"), ("segmentation", "auc_interval")),
    _rmse("width", "Width [m]"), _rmse("length", "Length [m]"), _rmse("position", "Position [m]"),
    _rmse("orientation_deg", "Orientation [deg]", 1),
    *[Column(f"nd_ap_{d}", f"AP@{d}m (centre dist.)", ("detection", "distance", "ap", d)) for d in ("0.5", "1", "2", "4")],
    Column("nd_map", "mAP (centre dist.)", ("detection", "distance", "map")),
    Column("ate", "ATE [m]", ("detection", "distance", "ate")),
    Column("ase", "ASE", ("detection", "distance", "ase")),
    Column("aoe_deg", "AOE [deg]", ("detection", "distance", "aoe_deg"), digits=1),
    Column("occluded_recall", "Occluded recall", ("detection", "occluded_recall")),
    Column("mota", "MOTA", ("tracking", "clear_mot", "mota")),
    Column("idf1", "IDF1", ("tracking", "clear_mot", "idf1")),
    Column("hota", "HOTA", ("tracking", "hota", "hota")),
    Column("id_switches", "ID switches", ("tracking", "clear_mot", "id_switches"), digits=0),
    Column("occlusion_survival", "Occlusion survival", ("tracking", "occlusion", "survival")),
    Column("paper_ap", "AP (labels, paper protocol)", ("paper_protocol", "ap"), ("paper_protocol", "ap_interval")),
    Column("paper_auc", "AUC (labels, paper protocol)", ("paper_protocol", "auc"), ("paper_protocol", "auc_interval")),
]
_BY_KEY = {c.key: c for c in TABLE_COLUMNS}
# what a narrow console shows (every column: table.md); AP at IoU 0.3 without its interval
COMPACT_COLUMNS = [_BY_KEY["model"], _BY_KEY["ap"], _BY_KEY["auc"],
                   Column("ap_iou_0.3", "AP@0.3", ("detection", "ap_iou_0.3")), _BY_KEY["hota"]]


def _get(result: dict, path: tuple):
    value = result
    for key in path:
        if not isinstance(value, dict):
            return None
        value = value.get(key)
    return value


def format_value(value, interval=None, digits: int = 3) -> str:
    """``0.262 [0.21, 0.31]``: the value to ``digits`` decimals, the interval to one fewer (at
    least one: ``27.0 [24.1, 30.2]``), or as many as the value where fewer would print bounds
    that exclude the printed value or lie one step apart (``0.009 [0.005, 0.016]``, not
    ``[0.01, 0.02]``; ``0.937 [0.927, 0.945]``, not ``[0.93, 0.94]``); ``-`` for none."""
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "-"
    if isinstance(value, str):
        return value
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool) and digits == 0:
        return str(int(value))
    text = f"{value:.{digits}f}"
    if interval and all(v is not None for v in interval):
        d = max(digits - 1, 1)
        shown = float(text)
        # more digits where fewer would print bounds that exclude the value or hardly differ
        while d < digits and not (round(interval[0], d) <= shown <= round(interval[1], d)
                                  and round(interval[1], d) - round(interval[0], d) > 1.5 * 10.0 ** -d):
            d += 1
        text += f" [{interval[0]:.{d}f}, {interval[1]:.{d}f}]"
    return text


def table_rows(results: dict[str, dict], columns=None) -> list[dict]:
    """Per model: ``{column key: (value, interval or None)}`` (``model``: the name)."""
    columns = TABLE_COLUMNS if columns is None else columns
    rows = []
    for name, r in results.items():
        row = {}
        for c in columns:
            row[c.key] = (name, None) if c.key == "model" else (_get(r, c.path), _get(r, c.interval) if c.interval else None)
        rows.append(row)
    return rows


def _used_columns(results: dict[str, dict], columns) -> list[Column]:
    """The columns some model has a value for (the paper protocol only where it was scored)."""
    rows = table_rows(results, columns)
    return [c for c in columns if c.key == "model" or any(row[c.key][0] is not None for row in rows)]


def score_table(results: dict[str, dict], columns=None, numeric: bool = False) -> pd.DataFrame:
    """The side-by-side table, one row per model: formatted text (``numeric=False``, column
    titles as headers) or plain numbers with ``<key>_low`` / ``<key>_high`` (``numeric=True``,
    column keys as headers)."""
    columns = _used_columns(results, TABLE_COLUMNS if columns is None else columns)
    rows = table_rows(results, columns)
    if numeric:
        data = []
        for row in rows:
            out = {}
            for c in columns:
                value, interval = row[c.key]
                out[c.key] = value
                if c.interval:
                    out[f"{c.key}_low"], out[f"{c.key}_high"] = interval if interval else (None, None)
            data.append(out)
        return pd.DataFrame(data)
    return pd.DataFrame([[format_value(*row[c.key], c.digits) for c in columns] for row in rows],
                        columns=[c.title for c in columns])


def caption(results: dict[str, dict], against: str) -> str:
    """What the numbers are scored against, and how the intervals were made."""
    boot = next((((r.get("detection") or {}).get("bootstrap")) for r in results.values()
                 if (r.get("detection") or {}).get("bootstrap")), None)
    what = {"truth": "the simulator's ground truth", "labels": "the data set's automatic labels"}.get(against, against)
    text = f"Scored against the {against} ({what})"
    if against == "truth" and any(r.get("paper_protocol") for r in results.values()):
        text += "; the paper protocol columns score the same predictions against the automatic labels"
    text += "."
    if boot:
        text += (f" In brackets: {100 * boot['level']:.0f} % bootstrap intervals over the {boot['sequences']} test "
                 f"sequences ({boot['resamples']} resamples, seed {boot['seed']}).")
    return text


def write_report(results: dict[str, dict], out: str | Path, against: str) -> dict[str, Path]:
    """Write every report file into folder ``out``; returns their paths by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    paths["json"] = out / "metrics.json"
    paths["json"].write_text(json.dumps({"against": against, "caption": caption(results, against), "models": results},
                                        indent=2, sort_keys=True) + "\n")
    text = caption(results, against)
    table = score_table(results)
    paths["markdown"] = out / "table.md"
    paths["markdown"].write_text(f"{text}\n\n" + table.to_markdown(index=False, disable_numparse=True) + "\n")
    paths["csv"] = out / "table.csv"
    score_table(results, numeric=True).to_csv(paths["csv"], index=False)
    paths["latex"] = out / "table.tex"
    # pandas escapes the cells and headers; the caption is ours, and its only LaTeX special is "%"
    paths["latex"].write_text(table.to_latex(index=False, escape=True, caption=text.replace("%", r"\%"),
                                             column_format="l" + "r" * (table.shape[1] - 1)))
    paper = paper_curves()
    fig, ax = plt.subplots(figsize=(6, 5))
    for key, label in (("precision_recall_convlstm", "paper CNN+ConvLSTM (Ulm data)"), ("precision_recall_cnn", "paper CNN (Ulm data)")):
        if key in paper:
            ax.plot(paper[key][:, 0], paper[key][:, 1], color="gray", alpha=0.35, lw=1, ls="--" if "cnn" == key[-3:] else "-", label=label)
    for name, r in results.items():
        pr = r["detection"]["pr_curve"]
        ax.plot(pr["recall"], pr["precision"], lw=1.5, label=f"{plot_label(name)} (AP {r['detection']['ap']:.3f})")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.02), title=f"Detection, IoU 0.5, against the {against}")
    ax.legend(fontsize=7)
    paths["pr"] = out / "pr.png"
    fig.savefig(paths["pr"], dpi=140, bbox_inches="tight")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 5))
    if "roc_convlstm" in paper:
        ax.plot(paper["roc_convlstm"][:, 0], paper["roc_convlstm"][:, 1], color="gray", alpha=0.35, lw=1, label="paper CNN+ConvLSTM (Ulm data)")
    for name, r in results.items():
        roc = r["segmentation"]["roc_curve"]
        ax.plot(roc["fpr"], roc["tpr"], lw=1.5, label=f"{plot_label(name)} (AUC {r['segmentation']['auc']:.4f})")
    ax.plot([0, 1], [0, 1], color="black", lw=0.5, ls=":")
    ax.set(xlabel="false positive rate", ylabel="true positive rate", xlim=(0, 1), ylim=(0, 1.02), title=f"Static vs dynamic cells, against the {against}")
    ax.legend(fontsize=7)
    paths["roc"] = out / "roc.png"
    fig.savefig(paths["roc"], dpi=140, bbox_inches="tight")
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 5))
    for name, r in results.items():
        h = (r.get("tracking") or {}).get("hota")
        if h:
            ax.plot(h["alpha"], h["HOTA_alpha"], lw=1.5, marker=".", label=f"{plot_label(name)} (HOTA {h['hota']:.3f})")
    ax.set(xlabel="localisation threshold alpha (rotated IoU)", ylabel="HOTA", xlim=(0, 1), ylim=(0, 1.02),
           title=f"Tracking (TrackEval HOTA), against the {against}")
    ax.legend(fontsize=7)
    paths["hota"] = out / "hota.png"
    fig.savefig(paths["hota"], dpi=140, bbox_inches="tight")
    plt.close(fig)
    occlusion = _occlusion_timeline(results, against, out / "occlusion.png")
    if occlusion:
        paths["occlusion"] = occlusion
    return paths


def _occlusion_timeline(results: dict[str, dict], against: str, path: Path, most: int = 40) -> Path | None:
    """Per occlusion event (truth only): the hidden frames and the frames each model lost the object."""
    import matplotlib.pyplot as plt

    sets = {name: (r.get("tracking") or {}).get("occlusion_events") for name, r in results.items()}
    sets = {k: v for k, v in sets.items() if v and v.get("sequence")}
    if not sets:
        return None
    first = next(iter(sets.values()))
    # the events some model had found before the occlusion (the others cannot be survived)
    rows = [i for i in range(len(first["sequence"])) if any(ev["matched_before"][i] for ev in sets.values())]
    rows = (rows or list(range(len(first["sequence"]))))[:most]
    n = len(rows)
    fig, ax = plt.subplots(figsize=(8, 0.22 * n * len(sets) + 1.2))
    height = 0.8 / len(sets)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for j, (name, ev) in enumerate(sets.items()):
        colour = colours[j % len(colours)]
        for k, i in enumerate(rows):
            y = k + j * height
            start, hidden = ev["first_hidden_frame"][i], ev["hidden_frames"][i]
            ax.barh(y, hidden, left=start, height=height, color="#dddddd", edgecolor="none")
            before, after = ev["last_match_before"][i], ev["first_match_after"][i]
            if before is not None:
                end = after if after is not None else start + hidden  # never found again: lost to the end of the run
                if end - before > 1:
                    ax.barh(y, end - before - 1, left=before + 1, height=height * 0.5, color=colour,
                            hatch=None if after is not None else "//", label=f"{plot_label(name)}: frames lost" if k == 0 else None)
            if ev["survived"][i]:
                ax.plot(start + hidden, y, marker="o", ms=3, color=colour)
    ax.set_yticks(range(n), [plot_label(f"{first['sequence'][i]} #{first['track_id'][i]}") for i in rows], fontsize=6)
    ax.invert_yaxis()
    ax.set(xlabel="frame", title=f"Occlusions (grey: visibility < {MIN_VISIBILITY}), frames lost (hatched: not found again), "
                                 f"dot: same id after; against the {against}")
    if ax.get_legend_handles_labels()[0]:  # no model lost a found object: nothing to label
        ax.legend(fontsize=7, loc="lower right")
    fig.savefig(path, dpi=140, bbox_inches="tight")
    plt.close(fig)
    return path
