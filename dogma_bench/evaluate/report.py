"""Reports: metrics.json, the side-by-side table (Markdown, CSV, LaTeX), ROC, PR and HOTA plots."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dogma_bench.conventions import MIN_VISIBILITY  # noqa: E402
from dogma_bench.paper import paper_curves  # noqa: E402  (re-exported: the report draws them)

__all__ = ["TABLE_COLUMNS", "table_rows", "write_report", "paper_curves"]

# the paper's Table I (width, length, position, orientation RMSE, AP), then AUC and occlusion, then tracking
TABLE_COLUMNS = [
    ("model", "Model"), ("width", "Width [m]"), ("length", "Length [m]"), ("position", "Position [m]"),
    ("orientation_deg", "Orientation [deg]"), ("ap", "AP"), ("auc", "AUC"), ("occluded_recall", "Occluded recall"),
    ("mota", "MOTA"), ("idf1", "IDF1"), ("hota", "HOTA"), ("id_switches", "ID switches"),
    ("occlusion_survival", "Occlusion survival"),
]


def table_rows(results: dict[str, dict]) -> list[dict]:
    rows = []
    for name, r in results.items():
        det, seg = r["detection"], r["segmentation"]
        trk = r.get("tracking") or {}
        mot, hota = trk.get("clear_mot") or {}, trk.get("hota") or {}
        rows.append({"model": name, **det["rmse"], "ap": det["ap"], "auc": seg["auc"], "occluded_recall": det.get("occluded_recall"),
                     "mota": mot.get("mota"), "idf1": mot.get("idf1"), "hota": hota.get("hota"), "id_switches": mot.get("id_switches"),
                     "occlusion_survival": (trk.get("occlusion") or {}).get("survival")})
    return rows


def _fmt(key: str, value) -> str:
    if value is None:
        return "-"
    if isinstance(value, str):
        return value
    if isinstance(value, int):
        return str(value)
    return f"{value:.1f}" if key == "orientation_deg" else f"{value:.3f}" if key not in ("ap", "auc") else f"{value:.4f}"


def _latex_escape(text: str) -> str:
    for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("$", r"\$"), ("#", r"\#"), ("_", r"\_"),
                 ("{", r"\{"), ("}", r"\}"), ("~", r"\textasciitilde{}"), ("^", r"\textasciicircum{}")):
        text = text.replace(a, b)
    return text


def write_report(results: dict[str, dict], out: str | Path, against: str) -> dict[str, Path]:
    """Write every report file into folder ``out``; returns their paths by kind."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    paths["json"] = out / "metrics.json"
    paths["json"].write_text(json.dumps({"against": against, "models": results}, indent=2, sort_keys=True) + "\n")
    rows = table_rows(results)
    header = [title for _, title in TABLE_COLUMNS]
    cells = [[_fmt(k, row[k]) for k, _ in TABLE_COLUMNS] for row in rows]
    md = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(c) + " |" for c in cells]
    paths["markdown"] = out / "table.md"
    paths["markdown"].write_text(f"Scored against the {against}.\n\n" + "\n".join(md) + "\n")
    paths["csv"] = out / "table.csv"
    with paths["csv"].open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow([k for k, _ in TABLE_COLUMNS])
        for row in rows:
            writer.writerow([row[k] if row[k] is not None else "" for k, _ in TABLE_COLUMNS])
    tex = [r"\begin{tabular}{l" + "r" * (len(header) - 1) + "}", r"\hline",
           " & ".join(_latex_escape(h) for h in header) + r" \\", r"\hline"]
    tex += [" & ".join(_latex_escape(c) for c in row) + r" \\" for row in cells]
    tex += [r"\hline", r"\end{tabular}"]
    paths["latex"] = out / "table.tex"
    paths["latex"].write_text("\n".join(tex) + "\n")
    paper = paper_curves()
    fig, ax = plt.subplots(figsize=(6, 5))
    for key, label in (("precision_recall_convlstm", "paper CNN+ConvLSTM (Ulm data)"), ("precision_recall_cnn", "paper CNN (Ulm data)")):
        if key in paper:
            ax.plot(paper[key][:, 0], paper[key][:, 1], color="gray", alpha=0.35, lw=1, ls="--" if "cnn" == key[-3:] else "-", label=label)
    for name, r in results.items():
        pr = r["detection"]["pr_curve"]
        ax.plot(pr["recall"], pr["precision"], lw=1.5, label=f"{name} (AP {r['detection']['ap']:.3f})")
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
        ax.plot(roc["fpr"], roc["tpr"], lw=1.5, label=f"{name} (AUC {r['segmentation']['auc']:.4f})")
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
            ax.plot(h["alpha"], h["HOTA_alpha"], lw=1.5, marker=".", label=f"{name} (HOTA {h['hota']:.3f})")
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
                            hatch=None if after is not None else "//", label=f"{name}: frames lost" if k == 0 else None)
            if ev["survived"][i]:
                ax.plot(start + hidden, y, marker="o", ms=3, color=colour)
    ax.set_yticks(range(n), [f"{first['sequence'][i]} #{first['track_id'][i]}" for i in rows], fontsize=6)
    ax.invert_yaxis()
    ax.set(xlabel="frame", title=f"Occlusions (grey: visibility < {MIN_VISIBILITY}), frames lost (hatched: not found again), "
                                 f"dot: same id after; against the {against}")
    ax.legend(fontsize=7, loc="lower right")
    fig.savefig(path, dpi=140, bbox_inches="tight")
    plt.close(fig)
    return path
