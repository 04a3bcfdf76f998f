"""One table of the headline figures of every benchmark, from their result JSON.

``summary_rows(results)`` maps each benchmark's result dict (``benchmarks/results/<name>.json``)
to rows ``benchmark, figure, value, unit, baseline, baseline_value, ratio, ratio_kind, target``;
figures a result does not have are skipped, so older or partial results still summarise.
``ratio_kind`` says how to read ``ratio``:

- ``faster``: how many times faster than the baseline (baseline time / time, or rate / baseline rate);
- ``of baseline``: value / baseline value, plainly (e.g. ConvLSTM / CNN, store / raw ``.npy``);
- ``smaller``: baseline size / size.

``print_table`` prints the rows with rich; ``render_markdown`` writes them as a Markdown table
for the README section between ``<!-- results:start -->`` and ``<!-- results:end -->``
(``rewrite_readme``).
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path
from typing import Any

START, END = "<!-- results:start -->", "<!-- results:end -->"
COLUMNS = ("benchmark", "figure", "value", "unit", "baseline", "baseline_value", "ratio", "target")
HEADERS = ("benchmark", "figure", "value", "unit", "baseline", "baseline value", "ratio", "target")


def _get(d: Any, path: tuple) -> Any:
    for key in path:
        if not isinstance(d, dict) or key not in d:
            return None
        d = d[key]
    return d if isinstance(d, (int, float)) and not isinstance(d, bool) else None


def _key(path) -> tuple:
    return tuple(path.split(".")) if isinstance(path, str) else tuple(path)


class _Rows:
    """Collects the rows of one benchmark; a row whose value is missing is skipped."""

    def __init__(self, name: str, result: dict, rows: list):
        self.name, self.result, self.rows = name, result, rows
        self.quick = bool(result.get("quick"))

    def add(self, figure: str, key, unit: str, baseline: str = "", base_key=None, ratio_key=None,
            kind: str = "faster", better: str = "lower", target: str = "", scale: float = 1.0,
            base_scale: float = 1.0, source: dict | None = None) -> None:
        src = self.result if source is None else source
        value = _get(src, _key(key))
        if value is None:
            return
        value *= scale
        base = _get(src, _key(base_key)) if base_key is not None else None
        base = base * base_scale if base is not None else None
        ratio = _get(src, _key(ratio_key)) if ratio_key is not None else None
        if ratio is None and base is not None and value and base:
            if kind == "faster":
                ratio = base / value if better == "lower" else value / base
            elif kind == "smaller":
                ratio = base / value
            else:
                ratio = value / base
        self.rows.append({"benchmark": self.name, "figure": figure + (" (quick)" if self.quick else ""),
                          "value": value, "unit": unit, "baseline": baseline if base is not None else "",
                          "baseline_value": base, "ratio": None if ratio is None else round(ratio, 4),
                          "ratio_kind": kind if ratio is not None else "", "target": target})


def _raycast(r: _Rows) -> None:
    beams = _get(r.result, ("beams_per_frame",))
    r.add(f"scan one frame of the paper rig ({beams:,} beams)" if beams else "scan one frame of the paper rig",
          "scan_frame_ms", "ms", "per-beam loop", "per_beam_loop_ms", "speedup_vs_loop",
          target="<= 10 ms and >= 100x the loop")
    r.add("cast only, unique 2-D beams", "cast_only_ms", "ms", "per-beam loop, unique 2-D beams",
          "per_beam_loop_unique_beams_ms", "speedup_cast_vs_loop_unique_beams")


def _dogma(r: _Rows) -> None:
    for scale, target, ism_target in (("small", "<= 8 ms/step", "<= 3 ms/frame"), ("paper", "<= 50 ms/step", "<= 25 ms/frame")):
        res = r.result.get(scale) or {}
        grid = f"{res['grid']}, " if "grid" in res else ""
        parts = f"{res['particles']:.0e} particles".replace("e+0", "e") if "particles" in res else ""
        normals = f", {res['default_normals']}" if "default_normals" in res else ""
        r.add(f"{scale}: filter step ({grid}{parts}{normals})", (scale, "filter_ms_per_step"), "ms/step", "NumPy step",
              (scale, "numpy_ms_per_step"), (scale, "speedup_vs_numpy"), target=target)
        r.add(f"{scale}: filter step vs memory-bandwidth bound", (scale, "filter_ms_per_step"), "ms/step",
              "bytes moved / copy bandwidth", (scale, "bandwidth_bound_ms"), (scale, "ratio_to_bound"), kind="of baseline")
        default = res.get("default_normals", "box-muller")
        r.add(f"{scale}: filter step, box-muller-simd normals", (scale, "box_muller_simd_ms_per_step"), "ms/step",
              "Box–Muller", (scale, "box_muller_ms_per_step"), target=target if default == "box-muller-simd" else "")
        r.add(f"{scale}: filter step, inverse-cdf normals", (scale, "inverse_cdf_ms_per_step"), "ms/step",
              "Box–Muller", (scale, "box_muller_ms_per_step"))
        r.add(f"{scale}: inverse sensor model (measurement grid)", (scale, "measurement_grid_ms_per_frame"), "ms/frame",
              "original per-frame form", (scale, "reference_ism_ms_per_frame"), (scale, "ism_speedup"), target=ism_target)
        r.add(f"{scale}: inverse sensor model, CPU time (all threads)", (scale, "measurement_grid_cpu_ms"), "ms/frame",
              "original per-frame form", (scale, "reference_ism_cpu_ms"), (scale, "ism_cpu_speedup"))
        r.add(f"{scale}: filter step, CPU time (all threads)", (scale, "filter_cpu_ms_per_step"), "ms/step")
        r.add(f"{scale}: chunked counting sort by cell", (scale, "parallel_sort_ms"), "ms", "sequential sort",
              (scale, "sequential_sort_ms"))


def _dogma_accuracy(r: _Rows) -> None:
    r.add("velocity RMSE, visible moving road users", "velocity_rmse_all", "m/s")
    for cls in ("pedestrian", "cyclist", "car"):
        r.add(f"velocity RMSE, {cls}", ("velocity_rmse", cls, "rmse"), "m/s")
    r.add("static cells faster than 1 m/s at frame 10, mixture prior",
          ("static_cells_faster_than_1mps", "mixture (default)", "frame_10"), "share",
          "single wide prior (Nuss)", ("static_cells_faster_than_1mps", "single wide (Nuss)", "frame_10"),
          kind="of baseline")


def _store(r: _Rows) -> None:
    r.add("build, 2 Dask workers", "build_2_workers_frames_per_s", "frames/s", "build in 1 process",
          "build_serial_frames_per_s", better="higher")
    r.add("read one sequence from the store", "read_frames_per_s", "frames/s", "read the raw .npy",
          "read_npy_frames_per_s", kind="of baseline")
    r.add("torch loader, 2 workers", "loader_frames_per_s_2_workers", "frames/s", "proxy training step consumes",
          "training_consumes_frames_per_s", "loader_over_training", kind="of baseline", target=">= 10x the step")
    ratio = _get(r.result, ("compression_ratio",))
    r.add("size on disk", "bytes_per_frame", "KiB/frame", "raw arrays", "bytes_per_frame" if ratio else None,
          "compression_ratio", kind="smaller", scale=1 / 1024, base_scale=(ratio or 0) / 1024)


def _labels(r: _Rows) -> None:
    r.add("label generation", "labels_frames_per_s", "frames/s", "per-cell Python loop",
          "cell_rule_loop_frames_per_s", "speedup_vs_loop_cell_rule", better="higher", target=">= 200 frames/s")


def _targets(r: _Rows) -> None:
    r.add("target encoding (192x192 cells, 120 anchors, 10 boxes)", "encode_ms_per_frame", "ms/frame",
          "shapely per (cell, anchor)", "shapely_ms_per_frame", "speedup", target="<= 20 ms/frame")


def _metrics(r: _Rows) -> None:
    frames = _get(r.result, ("frames",))
    r.add(f"rotated IoU + greedy matching, {frames} frames" if frames else "rotated IoU + greedy matching",
          "match_s", "s", "shapely loop (scaled)", "shapely_loop_s_scaled", "speedup_vs_shapely_loop",
          target=">= 50x the loop")
    r.add("streaming AUC", "auc_streaming_s", "s", "sklearn roc_auc_score", "auc_sklearn_s")
    r.add("streaming AUC - sklearn AUC", "auc_abs_diff", "abs", target="<= 1e-3")
    r.add("AP + box RMSE", "ap_plus_box_rmse_s", "s", target="well under 10 s")
    r.add("distance AP (4 distances) + ATE/ASE/AOE", ("devkit", "ours_s"), "s", "nuScenes devkit",
          ("devkit", "devkit_s"), ("devkit", "speedup"), target=">= 50x the devkit")
    r.add("distance AP, TP errors - devkit", ("devkit", "max_abs_diff"), "abs", target="<= 1e-6")


def _scoring(r: _Rows) -> None:
    frames = _get(r.result, ("frames",))
    r.add(f"evaluate a {frames}-frame test split" if frames else "evaluate a test split", "seconds", "s",
          target="<= 10 s")
    r.add("bootstrap intervals within it", "bootstrap_s", "s", "evaluate without intervals", "without_intervals_s",
          kind="of baseline", target="<= 2 s added")


def _tracking(r: _Rows) -> None:
    for against in ("labels", "truth"):
        r.add(f"tracker + tracking scores, against the {against}", ("against", against, "tracking_and_scores_s"), "s",
              "detection scoring", ("against", against, "detection_scoring_s"),
              ("against", against, "ratio_tracking_to_detection"), kind="of baseline")


def _models(r: _Rows) -> None:
    crops = [k for k in (r.result.get("pipeline") or {})]
    for k in crops:
        r.add(f"data + targets pipeline ({k})", ("pipeline", k, "items_frames_per_s"), "frames/s",
              "reading windows alone", ("pipeline", k, "read_frames_per_s"), kind="of baseline")
        r.add(f"cnn training ({k})", ("cnn", f"train_{k}", "frames_per_s"), "frames/s", "data + targets pipeline",
              ("pipeline", k, "items_frames_per_s"), kind="of baseline", target="none (report)")
        r.add(f"convlstm training ({k})", ("convlstm", f"train_{k}", "frames_per_s"), "frames/s", "cnn",
              ("cnn", f"train_{k}", "frames_per_s"), kind="of baseline", target="none (report)")
    for k in ("online", "window"):
        r.add(f"cnn inference, {k}", ("cnn", f"infer_{k}", "ms_per_frame"), "ms/frame", target="none (report)")
        r.add(f"convlstm inference, {k}", ("convlstm", f"infer_{k}", "ms_per_frame"), "ms/frame", "cnn",
              ("cnn", f"infer_{k}", "ms_per_frame"), kind="of baseline", target="none (report)")
    for d in ("labels", "untrained"):
        r.add(f"decode a frame ({d} outputs)", ("convlstm", "infer_window", f"decode_{d}_ms_per_frame"), "ms/frame",
              "convlstm window inference", ("convlstm", "infer_window", "ms_per_frame"), kind="of baseline")
    for m in [f"train_{k}" for k in crops] + ["infer_online", "infer_window"]:
        r.add(f"convlstm peak memory, {m.replace('_', ' ')}", ("convlstm", m, "peak_mb"), "MB", "cnn",
              ("cnn", m, "peak_mb"), kind="of baseline")


def _loader(r: _Rows) -> None:
    for w in (0, 2):
        r.add(f"DataLoader of DogmaWindows, {w} workers", (f"loader_{w}_workers", "windows_per_s"), "windows/s",
              "raw zarr slices", ("raw_zarr", "windows_per_s"), kind="of baseline")


def _recorded(r: _Rows) -> None:
    for grid in ("small", "paper"):
        r.add(f"import-kitti of a raw drive ({grid} grid)", (grid, "import_frames_per_s"), "frames/s",
              "sensor model + filter alone", (grid, "filter_frames_per_s"), kind="of baseline", target="none (report)")


def _gpu_paper(r: _Rows) -> None:
    name = (r.result.get("machine") or {}).get("name", "")
    frames = r.result.get("frames", 8)
    on = f" on {name}" if name else ""
    for key, field, unit, what in (("forward_online", "ms_per_frame", "ms/frame", "forward, T=1 online"),
                                   ("forward_window", "ms_per_frame", "ms/frame", f"forward, T={frames} window"),
                                   ("train_step", "ms_per_step", "ms/step", f"training step, T={frames}"),
                                   ("train_step", "peak_mb", "MB", f"peak memory, training step T={frames}")):
        r.add(f"cnn {what}{on}", ("cnn", key, field), unit, target="none (report)")
        r.add(f"convlstm {what}{on}", ("convlstm", key, field), unit, "cnn", ("cnn", key, field), kind="of baseline",
              target="none (report)")


EXTRACTORS = {"raycast": _raycast, "dogma": _dogma, "dogma_accuracy": _dogma_accuracy, "store": _store,
              "labels": _labels, "targets": _targets, "metrics": _metrics, "scoring": _scoring, "tracking": _tracking,
              "models": _models, "loader": _loader, "gpu_paper": _gpu_paper,
              "recorded": _recorded}


def summary_rows(results: dict[str, dict]) -> list[dict]:
    """The headline rows of every result, in the suite's order (unknown benchmarks are skipped)."""
    rows: list[dict] = []
    for name in sorted(results, key=lambda n: list(EXTRACTORS).index(n) if n in EXTRACTORS else len(EXTRACTORS)):
        extract = EXTRACTORS.get(name)
        if extract is None or not isinstance(results[name], dict):
            continue
        try:
            extract(_Rows(name, results[name], rows))
        except (TypeError, KeyError, ValueError, AttributeError):
            continue  # a result of another shape: its rows so far stay, the rest is skipped
    return rows


def load_results(folder: str | Path) -> dict[str, dict]:
    """Every ``<name>.json`` of a results folder (``summary.json`` excluded)."""
    out = {}
    for path in sorted(Path(folder).glob("*.json")):
        if path.stem == "summary":
            continue
        try:
            out[path.stem] = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            continue
    return out


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    """This machine, as the runner records it beside every result."""
    info = {"cpu_model": cpu_model(), "processor": platform.processor() or platform.machine(), "cpus": os.cpu_count(),
            "python": platform.python_version(), "platform": platform.platform(),
            "date": time.strftime("%Y-%m-%d %H:%M %Z")}
    if hasattr(os, "getloadavg"):
        info["loadavg_1min_at_start"] = round(os.getloadavg()[0], 2)
    return info


def results_machine(results: dict[str, dict]) -> dict:
    """The machine the results came from: the fields they agree on, plus the highest start load."""
    machines = [r.get("machine") or {} for n, r in results.items() if n != "gpu_paper" and isinstance(r, dict)]
    out: dict = {}
    for key in ("cpu_model", "processor", "cpus", "python", "platform"):
        values = {m[key] for m in machines if key in m}
        if len(values) == 1:
            out[key] = values.pop()
        elif values:
            out[key] = "mixed: " + ", ".join(sorted(map(str, values)))
    dates = sorted(m["date"] for m in machines if "date" in m)
    if dates:
        out["dates"] = dates[0] if dates[0] == dates[-1] else f"{dates[0]} .. {dates[-1]}"
    loads = [m["loadavg_1min_at_start"] for m in machines if "loadavg_1min_at_start" in m]
    if loads:
        out["max_loadavg_1min_at_start"] = max(loads)
    if any(isinstance(r, dict) and r.get("quick") for r in results.values()):
        out["quick"] = "some results are --quick smoke runs"
    gpu = (results.get("gpu_paper") or {}).get("machine")
    if gpu:
        out["gpu"] = f"{gpu.get('name', '?')} ({gpu.get('device', '?')}, torch {gpu.get('torch', '?')})"
    return out


def describe_machine(machine: dict | str) -> str:
    if isinstance(machine, str):
        return machine
    parts = []
    cpu = machine.get("cpu_model") or machine.get("processor")
    if cpu:
        parts.append(f"{cpu}" + (f" ({machine['processor']})" if machine.get("processor") and machine["processor"] != cpu else ""))
    if machine.get("cpus"):
        parts.append(f"{machine['cpus']} CPUs")
    if machine.get("python"):
        parts.append(f"Python {machine['python']}")
    if machine.get("platform"):
        parts.append(str(machine["platform"]))
    if machine.get("dates"):
        parts.append(f"run {machine['dates']}")
    if "max_loadavg_1min_at_start" in machine:
        parts.append(f"load average at start up to {machine['max_loadavg_1min_at_start']}")
    if machine.get("gpu"):
        parts.append(f"GPU figures: {machine['gpu']}")
    if machine.get("quick"):
        parts.append(machine["quick"])
    return "; ".join(parts) or "unknown machine"


def fmt_number(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, str):
        return v
    a = abs(v)
    if a == 0:
        return "0"
    if a >= 1000:
        return f"{v:,.0f}"
    if a >= 100:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.1f}"
    if a >= 0.01:
        return f"{v:.3g}" if a < 1 else f"{v:.2f}"
    return f"{v:.2g}"


def fmt_ratio(row: dict) -> str:
    r = row.get("ratio")
    if r is None:
        return ""
    kind = row.get("ratio_kind")
    if kind in ("faster", "smaller") and 0 < r < 1:  # 0.8x faster reads badly
        return f"{fmt_number(1 / r)}x {'slower' if kind == 'faster' else 'larger'}"
    text = fmt_number(r)
    return {"faster": f"{text}x faster", "smaller": f"{text}x smaller"}.get(kind, f"{text}x baseline")


def _cells(row: dict) -> list[str]:
    return [row["benchmark"], row["figure"], fmt_number(row["value"]), row["unit"], row["baseline"] or "",
            fmt_number(row["baseline_value"]), fmt_ratio(row), row["target"] or ""]


def wide_console(width: int = 170):
    """A rich console; when piped or captured, wide enough for one line a row."""
    from rich.console import Console

    console = Console()
    return console if console.is_terminal else Console(width=max(console.width, width))


def print_table(rows: list[dict], machine: dict | str | None = None, title: str = "benchmark summary") -> None:
    from rich.table import Table

    table = Table(title=title, caption=describe_machine(machine) if machine else None)
    for h in HEADERS:
        table.add_column(h, justify="right" if h in ("value", "baseline value", "ratio") else "left",
                         overflow="fold")
    last = None
    for row in rows:
        cells = _cells(row)
        if row["benchmark"] == last:
            cells[0] = ""
        elif last is not None:
            table.add_section()
        last = row["benchmark"]
        table.add_row(*cells)
    wide_console().print(table)


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("<=", "≤").replace(">=", "≥")


def render_markdown(rows: list[dict], machine: dict | str) -> str:
    """The README's results section: the machine line and one Markdown table of the rows."""
    lines = [f"Machine: {_md(describe_machine(machine))}.", "",
             "| " + " | ".join(HEADERS) + " |", "|" + "|".join(["---"] * 2 + ["---:", "---", "---", "---:", "---:", "---"]) + "|"]
    for row in rows:
        lines.append("| " + " | ".join(_md(c) for c in _cells(row)) + " |")
    if not rows:
        lines.append("| (no results) |" + " |" * (len(HEADERS) - 1))
    return "\n".join(lines) + "\n"


def rewrite_readme(text: str, section: str) -> str:
    """``text`` with what lies between the results markers replaced by ``section`` (the markers are
    appended under a "Latest results" heading when missing)."""
    block = f"{START}\n{section.rstrip()}\n{END}"
    start, end = text.find(START), text.find(END)
    if start == -1 or end == -1 or end < start:
        return text.rstrip("\n") + f"\n\n## Latest results\n\n{block}\n"
    return text[:start] + block + text[end + len(END):]


def write_summary(results: dict[str, dict], folder: str | Path) -> tuple[list[dict], dict]:
    """Rows and machine of ``results``, written to ``folder/summary.json``."""
    rows, machine = summary_rows(results), results_machine(results)
    Path(folder, "summary.json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=2) + "\n")
    return rows, machine
