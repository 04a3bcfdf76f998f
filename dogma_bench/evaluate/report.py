"""Reports: metrics.json, the side-by-side table (Markdown, CSV, LaTeX), ROC, PR and HOTA plots.

The table is one pandas DataFrame (:func:`score_table`): Markdown by ``DataFrame.to_markdown``
(tabulate), CSV by ``to_csv`` (plain numbers, ``<column>_low`` / ``<column>_high`` for the
intervals), LaTeX by ``to_latex`` (which escapes the text). A value with a bootstrap interval
reads ``0.262 [0.21, 0.31]`` (``docs/scoring-protocol.md``).
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from dogma_bench.evaluate.columns import CONSOLE, REPORT, Column, columns_for, format_value  # noqa: E402
from dogma_bench.evaluate.results import MetricsFile, SetScores  # noqa: E402
from dogma_bench.paper import paper_curves  # noqa: E402  (re-exported: the report draws them)
from dogma_bench.protocol import PROTOCOL  # noqa: E402
from dogma_bench.untrusted_text import plot_label  # noqa: E402  (model names are a submission's text)

__all__ = ["Column", "TABLE_COLUMNS", "COMPACT_COLUMNS", "table_rows", "score_table", "caption", "format_value",
           "write_report", "paper_curves"]


# the report's columns (every one) and the console's narrow view: the registry's (evaluate/columns.py)
TABLE_COLUMNS = columns_for(REPORT)
COMPACT_COLUMNS = columns_for(CONSOLE)


def table_rows(results: dict[str, dict], columns=None) -> list[dict]:
    """Per model: ``{column key: (value, interval or None)}`` (``model``: the name)."""
    columns = TABLE_COLUMNS if columns is None else columns
    return [{c.key: c.of_result(r, name) for c in columns} for name, r in results.items()]


def _used_columns(results: dict[str, dict], columns: list[Column]) -> list[Column]:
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
                if c.result_interval:
                    out[f"{c.key}_low"], out[f"{c.key}_high"] = interval if interval else (None, None)
            data.append(out)
        return pd.DataFrame(data)
    return pd.DataFrame([[c.format(*row[c.key]) for c in columns] for row in rows],
                        columns=[c.title for c in columns])


def caption(results: dict[str, dict], against: str) -> str:
    """What the numbers are scored against, and how the intervals were made."""
    boot = next((((r.get("detection") or {}).get("bootstrap")) for r in results.values()
                 if (r.get("detection") or {}).get("bootstrap")), None)
    what = {"truth": "the simulator's ground truth", "labels": "the data set's automatic labels"}.get(against, against)
    text = f"Scored against the {against} ({what}) under scoring protocol {PROTOCOL.version}"
    if against == "truth" and any(r.get("paper_protocol") for r in results.values()):
        text += "; the paper protocol columns score the same predictions against the automatic labels"
    text += "."
    if boot:
        split = next((r["split"] for r in results.values() if r.get("split")), "test")
        text += (f" In brackets: {100 * boot['level']:.0f} % bootstrap intervals over the {boot['sequences']} {split} "
                 f"sequences ({boot['resamples']} resamples, seed {boot['seed']}).")
    if any(r.get("memory_gain") for r in results.values()):
        text += (" Memory gain: the score online minus that of the same checkpoint with its state reset before every "
                 "frame (the row marked reset every frame), its interval the paired bootstrap of the difference.")
    return text


def write_report(results: dict[str, dict], out: str | Path, against: str) -> dict[str, Path]:
    """Write every report file into folder ``out``; returns their paths by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    text = caption(results, against)
    paths["json"] = out / "metrics.json"
    metrics = MetricsFile(against, text, {name: SetScores.from_dict(r, name) for name, r in results.items()})
    paths["json"].write_text(json.dumps(metrics.to_dict(), indent=2, sort_keys=True) + "\n")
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
    ax.set(xlabel="frame", title=f"Occlusions (grey: visibility < {PROTOCOL.min_visibility}), frames lost (hatched: not found again), "
                                 f"dot: same id after; against the {against}")
    if ax.get_legend_handles_labels()[0]:  # no model lost a found object: nothing to label
        ax.legend(fontsize=7, loc="lower right")
    fig.savefig(path, dpi=140, bbox_inches="tight")
    plt.close(fig)
    return path
