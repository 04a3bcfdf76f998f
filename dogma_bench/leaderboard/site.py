"""The leaderboard as a static web site: ``index.html``, one page per entry, ``compare.html``, ``dataset.html``.

The site needs no server and nothing from the network (styles, scripts and plots are inline). The same
entries give byte-identical files. Every text that comes from a submission is HTML-escaped, and a link
is only a link when it starts with ``http://`` or ``https://``.

``data_info`` (optional, see :func:`dogma_bench.leaderboard.site_data.dataset_info`) describes the data set:

- ``name``: recipe name; ``fingerprint``: the store's fingerprint;
- ``splits``: ``{split: number of sequences}``; ``frames``: number of frames (optional);
- ``classes``: ``{class: {"tracks": n, "boxes": n}}``;
- ``picture_png``: path of a PNG picture of one frame (copied into the site); ``picture_caption``: its caption.
"""

from __future__ import annotations

import json
import math
import shutil
from html import escape
from pathlib import Path

from dogma_bench.evaluate.columns import SITE, columns_for, format_value
from dogma_bench.leaderboard.entries import BENCHMARK_SMALL, _slug, is_comparable, load_entries, older_version_first
from dogma_bench.leaderboard.site_assets import COMPARE_JS, CSS, SORT_JS
from dogma_bench.leaderboard.site_svg import Series, svg_plot
from dogma_bench.numbers import format_number, is_number
from dogma_bench.paper import paper_curves
from dogma_bench.protocol import PROTOCOL_VERSION, is_current_protocol
from dogma_bench.store.versions import find_version, version_label

BENCHMARK_SMALL_FINGERPRINTS = BENCHMARK_SMALL.fingerprints

__all__ = ["build_site", "entry_slugs", "TABLE_COLUMNS"]

# the site's columns: the registry's (dogma_bench/evaluate/columns.py); a metric column has a "better"
TABLE_COLUMNS = columns_for(SITE)
METRIC_COLUMNS = [c for c in TABLE_COLUMNS if c.better is not None]

PAPER_LABELS = {"precision_recall_convlstm": "paper: ConvLSTM (real Ulm data)",
                "precision_recall_cnn": "paper: CNN (real Ulm data)",
                "roc_convlstm": "paper: ConvLSTM (real Ulm data)"}
PAPER_COLORS = {"precision_recall_convlstm": "#555555", "precision_recall_cnn": "#999999", "roc_convlstm": "#555555"}

REPRODUCE = """\
# 1. build the benchmark data set (deterministic: check its fingerprint)
dogma-bench build datasets/benchmark-small.toml --out benchmark-small.zarr
# 2. score the prediction set PRED (the model's predictions on the test split)
dogma-bench evaluate PRED --data benchmark-small.zarr --split test --out report/
# 3. add it to the leaderboard (recomputes every number; regenerates README.md and the site)
dogma-bench leaderboard add PRED --data benchmark-small.zarr{baseline}"""


# ---------------------------------------------------------------- small helpers

def _metric(entry: dict, key: str):
    return (entry.get("metrics") or {}).get(key)


def _text(value) -> str:
    """Any value as escaped text (quotes too, so it is safe inside attributes)."""
    return escape("" if value is None else str(value), quote=True)


def _link(url, label=None) -> str:
    """``<a href>`` for an http(s) address; anything else is shown as plain escaped text."""
    text = _text(label if label is not None else url)
    if isinstance(url, str) and url.strip().lower().startswith(("http://", "https://")):
        return f'<a href="{_text(url.strip())}">{text}</a>'
    return text


def _num(value, digits: int) -> str:
    return format_number(value, digits, missing="\u2013")


def _shown(entry: dict, column) -> str:
    """The column's value, with its bootstrap interval where there is one: ``0.262 [0.21, 0.31]``."""
    value, interval = column.of_entry(entry)
    if not is_number(value):
        return "\u2013"
    if not (interval and all(is_number(v) for v in interval)):
        interval = None
    return column.format(value, interval)


def _value(entry: dict, column):
    return column.of_entry(entry)[0]


def _rank_key(entry: dict):
    """Best AP first, then AUC, then name (the README's order)."""
    ap, auc = _metric(entry, "ap"), _metric(entry, "auc")
    return (-(ap if is_number(ap) else -math.inf), -(auc if is_number(auc) else -math.inf),
            str(entry.get("model", "")), str(entry.get("team", "")))


def entry_slugs(entries: list[dict]) -> list[str]:
    """A unique file name (without ``.html``) per entry, ``<team>--<model>`` like the entry's JSON."""
    seen: dict[str, int] = {}
    slugs = []
    for e in entries:
        base = f"{_slug(str(e.get('team', '')))}--{_slug(str(e.get('model', '')))}"
        seen[base] = seen.get(base, 0) + 1
        slugs.append(base if seen[base] == 1 else f"{base}-{seen[base]}")
    return slugs


def _best_values(entries: list[dict]) -> dict[str, float]:
    best = {}
    for c in METRIC_COLUMNS:
        values = [_value(e, c) for e in entries if is_number(_value(e, c))]
        if values:
            best[c.key] = max(values) if c.better == "high" else min(values)
    return best


def _page(title: str, body: str, root: str = "", script: str = "") -> str:
    """A whole HTML page; ``root`` is the way back to the site's top folder (``""`` or ``"../"``)."""
    nav = (f'<a class="home" href="{root}index.html">dogma-bench leaderboard</a>'
           f'<a href="{root}compare.html">Compare</a><a href="{root}dataset.html">Data set</a>')
    tail = f"<script>{script}</script>\n" if script else ""
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>{_text(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
            f"<header>{nav}</header>\n<main>\n{body}\n</main>\n{tail}</body>\n</html>\n")


def _table(headers: list[str], rows: list[list[str]], numeric: set[int] = frozenset()) -> str:
    """A plain table; the cells are already escaped markup."""
    head = "".join(f"<th>{h}</th>" for h in headers)
    body = "\n".join("<tr>" + "".join(f'<td class="num">{c}</td>' if i in numeric else f"<td>{c}</td>"
                                      for i, c in enumerate(r)) + "</tr>" for r in rows)
    return f"<table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table>"


# ---------------------------------------------------------------- index.html

def _index_cell(entry: dict, slug: str, column, best: dict) -> str:
    key, better = column.key, column.better
    value = _value(entry, column)
    if key == "model":
        tag = ' <span class="tag">baseline</span>' if entry.get("baseline") else ""
        return f'<td data-value="{_text(value)}"><a href="entries/{slug}.html">{_text(value)}</a>{tag}</td>'
    if key == "data_fingerprint":  # the published version (marked where older) or the short fingerprint
        older = ' class="older"' if value not in BENCHMARK_SMALL_FINGERPRINTS else ""
        if find_version(value) is not None:
            return f'<td data-value="{_text(value)}"{older}><span title="{_text(value)}">{_text(version_label(value))}</span></td>'
        short = _text(str(value or "")[:12]) + ("\u2026" if value and len(str(value)) > 12 else "")
        return f'<td data-value="{_text(value)}"{older}><code title="{_text(value)}">{short}</code></td>'
    if key == "protocol_version":  # scored under an older protocol (or none recorded): marked, like older data
        if is_current_protocol(value):
            return f'<td data-value="{_text(value)}">{_text(value)}</td>'
        shown = "older: " + (_text(value) if value is not None else "unknown")
        return (f'<td data-value="{_text(value)}" class="older" title="scored under another protocol than '
                f'{PROTOCOL_VERSION}: rescore it">{shown}</td>')
    if better is None:
        return f'<td data-value="{_text(value)}">{_text(value)}</td>'
    if not is_number(value):
        return '<td class="num" data-value="">\u2013</td>'
    shown = _text(_shown(entry, column))
    if key in best and value == best[key]:
        return f'<td class="num best" data-value="{value!r}"><strong>{shown}</strong></td>'
    return f'<td class="num" data-value="{value!r}">{shown}</td>'


def _index_table(table_id: str, rows: list[tuple[dict, str]], best: dict[str, float]) -> str:
    heads = []
    for c in TABLE_COLUMNS:
        kind = "text" if c.better is None else "num"
        first = {"high": "desc", "low": "asc"}.get(c.better, "asc")
        heads.append(f'<th data-key="{c.key}" data-type="{kind}" data-first="{first}" title="click to sort">'
                     f'{_text(c.title)}</th>')
    body = ["<tr>" + "".join(_index_cell(e, s, c, best) for c in TABLE_COLUMNS) + "</tr>" for e, s in rows]
    return (f'<table class="sortable" id="{table_id}">\n<thead><tr>{"".join(heads)}</tr></thead>\n'
            f"<tbody>\n" + "\n".join(body) + "\n</tbody>\n</table>")


def _index_page(entries: list[dict], slugs: list[str]) -> str:
    """The ranked table of the comparable entries (current data set version and protocol), best
    values marked among them; the others below in a table of their own, newest version first."""
    ranked = [(e, s) for e, s in zip(entries, slugs) if is_comparable(e)]
    older = sorted(((e, s) for e, s in zip(entries, slugs) if not is_comparable(e)),
                   key=lambda pair: (older_version_first(pair[0]), _rank_key(pair[0])))
    if ranked:
        table = _index_table("leaderboard", ranked, _best_values([e for e, _ in ranked]))
    elif older:
        table = (f"<p>No entry scored on {_text(BENCHMARK_SMALL.label)} under scoring protocol {PROTOCOL_VERSION} yet: "
                 "<code>dogma-bench leaderboard rescore</code> renews the older ones below.</p>")
    else:
        table = ("<p>No entries yet: add one with "
                 "<code>dogma-bench leaderboard add PRED --data benchmark-small.zarr</code>.</p>")
    if older:
        table += ('\n<h2 id="older-versions">Older versions</h2>\n<p class="note">Scored on an older version of the data '
                  "set, on another data set, or under an older scoring protocol: not comparable with the table above "
                  "and not ranked with it (no best values marked); <code>dogma-bench leaderboard rescore</code> on "
                  f"{_text(BENCHMARK_SMALL.label)} renews them.</p>\n" + _index_table("older", older, {}))
    body = f"""<h1>dogma-bench leaderboard</h1>
<p class="note">Object tracking on Dynamic Occupancy Grid Maps, benchmark-small data set, test split. Every number is
recomputed from the submitted predictions by <code>dogma-bench leaderboard add</code>. Ranked by AP against the
simulator's <strong>truth</strong> (the headline); the <em>paper protocol</em> columns score the same predictions
against the automatic labels, as the paper did. In brackets: 95&nbsp;% bootstrap intervals over the test sequences
(1000 seeded resamples); the Compare page says how likely one entry beats another. Click a column header to sort
(click again to reverse); the best value of each column is <strong>bold</strong> (highest AP, AUC and recall; lowest
errors and time). <span class="tag">baseline</span> marks the baselines shipped with the toolkit. Scoring protocol
{PROTOCOL_VERSION} (<code>docs/scoring-protocol.md</code>); an entry scored on an older data set or under an older
protocol is marked <em>older</em> and listed apart, below the ranking: it is not comparable until
<code>dogma-bench leaderboard rescore</code> renews it.</p>
{table}"""
    return _page("dogma-bench leaderboard", body, script=SORT_JS if entries else "")


# ---------------------------------------------------------------- entries/<slug>.html

def _paper_series(paper: dict, names: tuple[str, ...]) -> list[Series]:
    out = []
    for name in names:
        if name in paper and len(paper[name]):
            xy = paper[name]
            out.append(Series(PAPER_LABELS[name], xy[:, 0].tolist(), xy[:, 1].tolist(), PAPER_COLORS[name], faint=True))
    return out


def _curve_plots(curves_by_label: list[tuple[str, dict, str]], paper: dict, ids: tuple[str, str] = ("", "")) -> str:
    """The PR and ROC plots: the given curves over the paper's, drawn faintly."""
    pr = [Series(label, (c.get("pr") or {}).get("x", []), (c.get("pr") or {}).get("y", []), color)
          for label, c, color in curves_by_label]
    roc = [Series(label, (c.get("roc") or {}).get("x", []), (c.get("roc") or {}).get("y", []), color)
           for label, c, color in curves_by_label]
    pr_svg = svg_plot("Precision-recall (boxes)", "recall", "precision",
                      pr + _paper_series(paper, ("precision_recall_convlstm", "precision_recall_cnn")))
    roc_svg = svg_plot("ROC (dynamic cells)", "false positive rate", "true positive rate",
                       roc + _paper_series(paper, ("roc_convlstm",)), diagonal=True)
    if ids[0]:
        pr_svg = pr_svg.replace('<svg class="plot"', f'<svg id="{ids[0]}" class="plot"', 1)
        roc_svg = roc_svg.replace('<svg class="plot"', f'<svg id="{ids[1]}" class="plot"', 1)
    note = ("<p class=\"note\">Dashed, pale curves: the paper's published curves (Engel et al., ITSC 2018) on the "
            "real Ulm data, for reference only (a different data set).</p>") if paper else ""
    return f'<div class="plots">\n{pr_svg}\n{roc_svg}\n</div>\n{note}'


_BREAKDOWN_ORDER = ["ap", "recall", "truth_boxes", "rmse.width", "rmse.length", "rmse.position", "rmse.orientation_deg"]
_BREAKDOWN_TITLES = {"ap": "AP", "recall": "Recall", "truth_boxes": "Truth boxes", "rmse.width": "Width RMSE [m]",
                     "rmse.length": "Length RMSE [m]", "rmse.position": "Position RMSE [m]",
                     "rmse.orientation_deg": "Orientation RMSE [deg]"}


def _flatten(row: dict, prefix: str = "") -> dict:
    flat = {}
    for k, v in row.items():
        if isinstance(v, dict):
            flat.update(_flatten(v, f"{prefix}{k}."))
        else:
            flat[f"{prefix}{k}"] = v
    return flat


def _cell(key: str, value) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return _text(value) if value is not None else "\u2013"
    if isinstance(value, int):
        return str(value)
    return _num(value, 1 if key.endswith("orientation_deg") else 3 if "rmse" in key else 4)


def _breakdown(title: str, groups) -> str:
    """One breakdown (by class, range or visibility) as a table: a row per group, a column per number."""
    if not isinstance(groups, dict) or not groups:
        return f"<h2>{_text(title)}</h2>\n<p>not reported</p>"
    flat = {name: _flatten(row) if isinstance(row, dict) else {"value": row} for name, row in groups.items()}
    keys = sorted({k for row in flat.values() for k in row},
                  key=lambda k: (_BREAKDOWN_ORDER.index(k) if k in _BREAKDOWN_ORDER else len(_BREAKDOWN_ORDER), k))
    headers = [""] + [_text(_BREAKDOWN_TITLES.get(k, k)) for k in keys]
    rows = [[_text(name)] + [_cell(k, row.get(k)) for k in keys] for name, row in flat.items()]
    return f"<h2>{_text(title)}</h2>\n" + _table(headers, rows, numeric=set(range(1, len(headers))))


def _distance_rows(distance) -> dict | None:
    """The nuScenes view of an entry (``docs/scoring-protocol.md``) as breakdown rows."""
    if not isinstance(distance, dict):
        return None
    rows = {f"AP at {d} m": v for d, v in (distance.get("ap") or {}).items()}
    rows.update({"mean AP": distance.get("map"), "ATE [m]": distance.get("ate"), "ASE (1 - IoU)": distance.get("ase"),
                 "AOE [deg]": distance.get("aoe_deg")})
    return rows


_GAIN_ROWS = (("ap", "AP"), ("occluded_recall", "Occluded recall"), ("occlusion_survival", "Occlusion survival"),
              ("auc", "AUC (static / dynamic cells)"))


def _memory_gain(gain) -> str:
    """The entry's memory gain (online minus the state reset before every frame), where it has one."""
    if not isinstance(gain, dict) or not gain:
        return ""
    rows = []
    for key, title in _GAIN_ROWS:
        block = gain.get(key) if isinstance(gain.get(key), dict) else {}
        interval = block.get("gain_interval")
        interval = interval if isinstance(interval, list) and len(interval) == 2 and all(is_number(v) for v in interval) else None
        shown = format_value(block.get("gain"), interval) if is_number(block.get("gain")) else "\u2013"
        share = block.get("probability_positive")
        rows.append([_text(title), _num(block.get("online"), 3), _num(block.get("reset"), 3), _text(shown),
                     _text(f"{100 * share:.0f} %") if is_number(share) else "\u2013"])
    return ("<h2>Memory gain</h2>\n<p class=\"note\">The scores online (state carried through each sequence) minus those "
            "of the same checkpoint with its state reset before every frame (<code>dogma-bench predict "
            "--reset-state-every 1</code>); in brackets the paired 95&nbsp;% bootstrap interval of the difference over "
            "the test sequences.</p>\n"
            + _table(["", "online", "reset every frame", "gain", "online higher in"], rows, numeric={1, 2, 3, 4}) + "\n")


def _model_card(entry: dict) -> str:
    items = [("Model", _text(entry.get("model"))), ("Team", _text(entry.get("team"))),
             ("Date", _text(entry.get("date"))), ("Code", _link(entry.get("code"))),
             ("Hardware", _text(entry.get("hardware"))),
             ("ms per frame", _num(entry.get("ms_per_frame"), 1)),
             ("Baseline", "yes (shipped with the toolkit)" if entry.get("baseline") else "no"),
             ("Data set fingerprint", f"<code>{_text(entry.get('data_fingerprint'))}</code>"),
             ("Split", _text(entry.get("split"))), ("Scored against", _text(entry.get("against"))),
             ("Scoring protocol", _text(entry.get("protocol_version", "unknown"))
              + ("" if is_current_protocol(entry.get("protocol_version")) else
                 f" (older than {PROTOCOL_VERSION}: not comparable until rescored)")),
             ("Checkpoint sha256", f"<code>{_text(entry.get('checkpoint_sha256'))}</code>"),
             ("Predictions sha256", f"<code>{_text(entry.get('predictions_sha256'))}</code>")]
    return '<dl class="card">\n' + "\n".join(f"<dt>{k}</dt><dd>{v}</dd>" for k, v in items) + "\n</dl>"


def _entry_page(entry: dict, paper: dict) -> str:
    m = entry.get("metrics") or {}
    summary = _table([_text(c.title) for c in METRIC_COLUMNS],
                     [[_text(_shown(entry, c)) for c in METRIC_COLUMNS]],
                     numeric=set(range(len(METRIC_COLUMNS))))
    counts = _table(["Truth boxes", "Predicted boxes"],
                    [[_cell("n", m.get("truth_boxes")), _cell("n", m.get("predicted_boxes"))]], numeric={0, 1})
    tracks = m.get("tracks")
    tracks_html = (_table(["", "value"], [[_text(k), _cell(k, v)] for k, v in sorted(tracks.items())], numeric={1})
                   if isinstance(tracks, dict) and tracks else "<p>not reported</p>")
    baseline = " --baseline" if entry.get("baseline") else ""
    tag = ' <span class="tag">baseline</span>' if entry.get("baseline") else ""
    body = f"""<h1>{_text(entry.get("model"))}{tag}</h1>
<p class="note">by {_text(entry.get("team"))}, {_text(entry.get("date"))}; scored on the
{_text(entry.get("split"))} split against the <strong>{_text(entry.get("against"))}</strong>
(<code>labels</code>: the data set's labels; <code>truth</code>: the simulator's ground truth).</p>
{summary}
{counts}
<h2>Curves</h2>
{_curve_plots([(str(entry.get("model", "")), entry.get("curves") or {}, "#1f77b4")], paper)}
{_breakdown("By class", m.get("by_class"))}
{_breakdown("By range", m.get("by_range"))}
{_breakdown("By visibility", m.get("by_visibility"))}
{_breakdown("nuScenes style: matched by centre distance", _distance_rows(m.get("distance")))}
{_memory_gain(m.get("memory_gain"))}<h2>Tracks</h2>
{tracks_html}
<h2>Model card</h2>
{_model_card(entry)}
<h2>Reproduce</h2>
<pre>{_text(REPRODUCE.format(baseline=baseline))}</pre>
<p class="note">PRED is this entry's prediction set: its content has sha256
<code>{_text(entry.get("predictions_sha256"))}</code>; the model's checkpoint has sha256
<code>{_text(entry.get("checkpoint_sha256"))}</code>.</p>"""
    return _page(f"{entry.get('model', '')} - dogma-bench leaderboard", body, root="../")


# ---------------------------------------------------------------- compare.html

def _embedded_json(value) -> str:
    """JSON that is safe inside ``<script>``: no ``<``, ``>`` or ``&`` can close the element."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _finite_curve(curve) -> dict | None:
    """A curve's points with every missing or non-finite number as null (JSON has no NaN)."""
    if not isinstance(curve, dict):
        return None
    return {axis: [v if is_number(v) else None for v in curve.get(axis) or []] for axis in ("x", "y")}


def _compare_page(entries: list[dict], paper: dict) -> str:
    if len(entries) < 1:
        return _page("Compare - dogma-bench leaderboard", "<h1>Compare</h1>\n<p>No entries yet.</p>")
    data = {
        "entries": [{"model": str(e.get("model", "")), "team": str(e.get("team", "")),
                     "metrics": {c.key: _value(e, c) if is_number(_value(e, c)) else None for c in METRIC_COLUMNS},
                     "curves": {k: _finite_curve((e.get("curves") or {}).get(k)) for k in ("pr", "roc")}}
                    for e in entries],
        "metrics": [{"key": c.key, "title": c.title, "digits": c.digits, "higher": c.better == "high"}
                    for c in METRIC_COLUMNS],
        "paired": _paired(entries),
    }
    body = f"""<h1>Compare two entries</h1>
<p><label>A <select id="pick-a"></select></label> <label>B <select id="pick-b"></select></label></p>
<p><span class="swatch" style="background:#1f77b4"></span>A: <span id="name-0"></span>
&nbsp; <span class="swatch" style="background:#e6550d"></span>B: <span id="name-1"></span></p>
{_curve_plots([], paper, ids=("plot-pr", "plot-roc"))}
<h2>Is B better than A?</h2>
<p id="paired" class="note"></p>
<h2>Metrics (difference B &minus; A; green: B is better)</h2>
<table id="deltas">
<thead><tr><th>Metric</th><th>A</th><th>B</th><th>B &minus; A</th></tr></thead>
<tbody></tbody>
</table>
<script type="application/json" id="entries-data">{_embedded_json(data)}</script>"""
    return _page("Compare - dogma-bench leaderboard", body, script=COMPARE_JS)


def _paired(entries: list[dict]) -> dict:
    """Paired bootstrap of AP and AUC for every ordered pair of entries scored on the same
    resamples (same seed, sequences and count): ``{"i-j": {"ap": {...}, "auc": {...}}}`` with
    :func:`~dogma_bench.metrics.bootstrap.paired_difference`'s fields, B = entry j, A = entry i."""
    from dogma_bench.metrics.bootstrap import paired_difference

    def plan(e):
        b = (e.get("metrics") or {}).get("bootstrap") or {}
        return (b.get("seed"), b.get("resamples"), b.get("sequences"), str(e.get("against")), b.get("level")), b

    out = {}
    for i, a in enumerate(entries):
        for j, b in enumerate(entries):
            (key_a, boot_a), (key_b, boot_b) = plan(a), plan(b)
            if i == j or key_a != key_b or not boot_a.get("ap") or not boot_b.get("ap"):
                continue
            pair = {}
            for metric in ("ap", "auc"):
                if boot_a.get(metric) and boot_b.get(metric) and len(boot_a[metric]) == len(boot_b[metric]):
                    r = paired_difference([v if v is not None else math.nan for v in boot_a[metric]],
                                          [v if v is not None else math.nan for v in boot_b[metric]],
                                          level=boot_a.get("level") or 0.95, units=boot_a.get("sequences"))
                    pair[metric] = {k: (round(v, 6) if isinstance(v, float) else
                                        [round(x, 6) for x in v] if isinstance(v, list) else v) for k, v in r.items()}
            pair["sequences"], pair["resamples"] = boot_a.get("sequences"), boot_a.get("resamples")
            pair["against"] = str(a.get("against"))
            out[f"{i}-{j}"] = pair
    return out


# ---------------------------------------------------------------- dataset.html

def _dataset_page(entries: list[dict], data_info: dict | None, picture: str | None) -> str:
    if data_info is None:
        fingerprints = sorted({str(e.get("data_fingerprint")) for e in entries if e.get("data_fingerprint")})
        splits = sorted({str(e.get("split")) for e in entries if e.get("split")})
        body = f"""<h1>Data set</h1>
<p>The entries were scored on the data set with fingerprint{"s" if len(fingerprints) > 1 else ""}
{", ".join(f"<code>{_text(f)}</code> ({_text(version_label(f))})" for f in fingerprints) or "(none yet)"},
split {", ".join(_text(s) for s in splits) or "(none yet)"}.</p>
<p class="note">Split sizes, class counts and a picture of a frame need the store: build the site with
<code>dogma-bench leaderboard site --out SITE/ --data benchmark-small.zarr</code>.</p>"""
        return _page("Data set - dogma-bench leaderboard", body)
    splits = data_info.get("splits") or {}
    classes = data_info.get("classes") or {}
    split_table = _table(["Split", "Sequences"], [[_text(k), _cell("n", v)] for k, v in splits.items()], numeric={1})
    class_rows = [[_text(k)] + ([_cell("n", v.get("tracks")), _cell("n", v.get("boxes"))] if isinstance(v, dict)
                                else ["\u2013", _cell("n", v)]) for k, v in classes.items()]
    class_table = _table(["Class", "Tracks", "Boxes"], class_rows, numeric={1, 2})
    frames = f"<p>{_cell('n', data_info['frames'])} frames in all.</p>" if data_info.get("frames") is not None else ""
    figure = ""
    if picture:
        caption = _text(data_info.get("picture_caption") or "one frame of the data set")
        figure = (f'<h2>A frame</h2>\n<figure><img class="frame" src="{picture}" alt="{caption}">'
                  f"<figcaption>{caption}</figcaption></figure>")
    body = f"""<h1>Data set: {_text(data_info.get("name"))}</h1>
<p>Fingerprint <code>{_text(data_info.get("fingerprint"))}</code> ({_text(version_label(data_info.get("fingerprint")))})</p>
{frames}
<h2>Splits</h2>
{split_table}
<h2>Objects per class</h2>
{class_table}
{figure}"""
    return _page("Data set - dogma-bench leaderboard", body)


# ---------------------------------------------------------------- the site

def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(text.encode("utf-8"))


def build_site(board: Path, out: Path, data_info: dict | None = None) -> Path:
    """Render the leaderboard in ``board`` (its ``entries/*.json``) as a static site in ``out``; returns ``out``."""
    board, out = Path(board), Path(out)
    entries = sorted(load_entries(board), key=_rank_key)
    slugs = entry_slugs(entries)
    paper = paper_curves()
    out.mkdir(parents=True, exist_ok=True)
    _write(out / "index.html", _index_page(entries, slugs))
    pages = out / "entries"
    pages.mkdir(exist_ok=True)
    for stale in pages.glob("*.html"):
        if stale.stem not in slugs:
            stale.unlink()
    for entry, slug in zip(entries, slugs):
        _write(pages / f"{slug}.html", _entry_page(entry, paper))
    _write(out / "compare.html", _compare_page(entries, paper))
    picture = None
    if data_info and data_info.get("picture_png") and Path(data_info["picture_png"]).is_file():
        picture = "dataset-frame.png"
        if Path(data_info["picture_png"]).resolve() != (out / picture).resolve():
            shutil.copyfile(data_info["picture_png"], out / picture)
    _write(out / "dataset.html", _dataset_page(entries, data_info, picture))
    return out
