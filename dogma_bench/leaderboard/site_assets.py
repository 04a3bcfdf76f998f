"""The leaderboard site's style sheet and its two small inline scripts (no external files)."""

from __future__ import annotations

from dogma_bench.leaderboard.site_svg import BOTTOM, HEIGHT, LEFT, RIGHT, TOP, WIDTH

__all__ = ["CSS", "SORT_JS", "COMPARE_JS"]

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, Arial, sans-serif;
       margin: 0; color: #222; background: #fafafa; }
header { background: #23395d; color: #fff; padding: 0.8em 1.5em; }
header a { color: #fff; margin-right: 1.2em; text-decoration: none; }
header a.home { font-weight: bold; }
main { padding: 1em 1.5em 3em; max-width: 1400px; }
h1 { font-size: 1.5em; margin: 0.4em 0; }
h2 { font-size: 1.15em; margin-top: 1.6em; }
table { border-collapse: collapse; background: #fff; margin: 0.5em 0; }
th, td { border: 1px solid #ddd; padding: 0.3em 0.6em; text-align: left; white-space: nowrap; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
thead th { background: #eef1f6; }
table.sortable th { cursor: pointer; user-select: none; }
table.sortable th[aria-sort="ascending"]::after { content: " \\25B2"; font-size: 0.7em; }
table.sortable th[aria-sort="descending"]::after { content: " \\25BC"; font-size: 0.7em; }
td.best { background: #e3f4e1; }
td.older { color: #a33; font-style: italic; }
.tag { font-size: 0.75em; background: #ddd; border-radius: 3px; padding: 0.05em 0.4em; margin-left: 0.4em; }
.note { color: #555; max-width: 60em; }
code, pre { font-family: ui-monospace, Menlo, Consolas, monospace; font-size: 0.9em; }
pre { background: #f0f0f0; padding: 0.7em 1em; overflow-x: auto; }
dl.card { display: grid; grid-template-columns: max-content auto; gap: 0.25em 1.2em; }
dl.card dt { font-weight: bold; }
dl.card dd { margin: 0; word-break: break-all; }
.plots { display: flex; flex-wrap: wrap; gap: 1.5em; }
svg.plot { background: #fff; border: 1px solid #ddd; font-size: 11px; }
svg.plot .grid { stroke: #eee; }
svg.plot .frame { fill: none; stroke: #999; }
svg.plot .chance { stroke: #bbb; stroke-dasharray: 2 3; }
svg.plot .plot-title { font-size: 13px; font-weight: bold; }
.swatch { display: inline-block; width: 1.2em; height: 0.25em; vertical-align: middle; margin-right: 0.3em; }
td.better { color: #17772a; }
td.worse { color: #b3261e; }
select { font-size: 1em; margin-right: 1em; }
img.frame { max-width: min(100%, 800px); border: 1px solid #ddd; }
"""

# Click a header: sort by that column (best first for metric columns), click again: reverse.
# Cells carry their sort value in data-value; an empty value (a missing number) always sorts last.
SORT_JS = """
document.querySelectorAll("table.sortable").forEach(function (table) {
  var headers = table.tHead.rows[0].cells;
  Array.prototype.forEach.call(headers, function (th, col) {
    th.addEventListener("click", function () {
      var dir = th.dataset.dir ? (th.dataset.dir === "asc" ? "desc" : "asc") : (th.dataset.first || "asc");
      Array.prototype.forEach.call(headers, function (h) { delete h.dataset.dir; h.removeAttribute("aria-sort"); });
      th.dataset.dir = dir;
      th.setAttribute("aria-sort", dir === "asc" ? "ascending" : "descending");
      var numeric = th.dataset.type === "num";
      var body = table.tBodies[0];
      var rows = Array.prototype.slice.call(body.rows);
      rows.sort(function (a, b) {
        var x = a.cells[col].dataset.value, y = b.cells[col].dataset.value;
        if (x === "" || y === "") { return (x === "") - (y === ""); }
        var c = numeric ? Number(x) - Number(y) : x.localeCompare(y);
        return dir === "asc" ? c : -c;
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""

# The compare page: two <select>s pick entries from the embedded JSON; their curves are drawn as
# polylines into the two pre-drawn plots and their metrics listed with the difference B - A.
# Every text from an entry goes in through textContent, never as markup.
COMPARE_JS = """
(function () {
  var data = JSON.parse(document.getElementById("entries-data").textContent);
  var entries = data.entries;
  var colors = ["#1f77b4", "#e6550d"];
  var box = {left: %(left)d, top: %(top)d, w: %(box_w)d, h: %(box_h)d};
  var pick = [document.getElementById("pick-a"), document.getElementById("pick-b")];
  var SVG = "http://www.w3.org/2000/svg";
  function clamp(v) { return Math.min(Math.max(v, 0), 1); }
  function draw(plotId, curves) {
    var svg = document.getElementById(plotId);
    svg.querySelectorAll(".entry-curve").forEach(function (el) { el.remove(); });
    curves.forEach(function (c, i) {
      if (!c) { return; }
      var pts = [];
      c.x.forEach(function (x, k) {
        var y = c.y[k];
        if (x === null || y === null || y === undefined) { return; }  // a gap in the data
        pts.push((box.left + clamp(x) * box.w).toFixed(1) + "," + (box.top + (1 - clamp(y)) * box.h).toFixed(1));
      });
      var line = document.createElementNS(SVG, "polyline");
      line.setAttribute("class", "entry-curve");
      line.setAttribute("fill", "none");
      line.setAttribute("stroke", colors[i]);
      line.setAttribute("stroke-width", "2");
      line.setAttribute("points", pts.join(" "));
      svg.appendChild(line);
    });
  }
  function fmt(v, digits) { return v === null || v === undefined ? "\\u2013" : v.toFixed(digits); }
  function render() {
    var a = entries[pick[0].value], b = entries[pick[1].value];
    [a, b].forEach(function (e, i) {
      document.getElementById("name-" + i).textContent = e.model + " (" + e.team + ")";
    });
    draw("plot-pr", [a.curves.pr, b.curves.pr]);
    draw("plot-roc", [a.curves.roc, b.curves.roc]);
    var paired = data.paired[pick[0].value + "-" + pick[1].value], note = document.getElementById("paired");
    if (!paired || !paired.ap) {
      note.textContent = pick[0].value === pick[1].value ? "Pick two different entries." :
        "No paired bootstrap: the two entries were not scored on the same resamples.";
    } else {
      var ap = paired.ap, sign = function (v) { return (v > 0 ? "+" : "") + v.toFixed(3); };
      note.textContent = "Paired bootstrap over the " + paired.sequences + " test sequences (" + paired.resamples +
        " resamples, against the " + paired.against + "): AP of B \u2212 A = " + sign(ap.difference) + " [" +
        ap.interval[0].toFixed(3) + ", " + ap.interval[1].toFixed(3) + "]; B has the higher AP in " +
        (100 * ap.probability_b_better).toFixed(1) + " %% of the resamples" +
        (paired.auc ? "; the higher AUC in " + (100 * paired.auc.probability_b_better).toFixed(1) + " %%" : "") + ".";
    }
    var body = document.getElementById("deltas").tBodies[0];
    body.textContent = "";
    data.metrics.forEach(function (m) {
      var va = a.metrics[m.key], vb = b.metrics[m.key];
      var row = body.insertRow();
      row.insertCell().textContent = m.title;
      [va, vb].forEach(function (v) {
        var c = row.insertCell();
        c.className = "num";
        c.textContent = fmt(v, m.digits);
      });
      var d = row.insertCell();
      d.className = "num";
      if (va === null || vb === null || va === undefined || vb === undefined) { d.textContent = "\\u2013"; return; }
      var delta = vb - va;
      d.textContent = (delta > 0 ? "+" : "") + delta.toFixed(m.digits);
      if (delta !== 0) { d.className += ((delta > 0) === m.higher ? " better" : " worse"); }
    });
  }
  pick.forEach(function (sel, i) {
    entries.forEach(function (e, k) { sel.appendChild(new Option(e.model + " (" + e.team + ")", String(k))); });
    sel.value = String(Math.min(i, entries.length - 1));
    sel.addEventListener("change", render);
  });
  if (entries.length) { render(); }
})();
""" % {"left": LEFT, "top": TOP, "box_w": WIDTH - LEFT - RIGHT, "box_h": HEIGHT - TOP - BOTTOM}
