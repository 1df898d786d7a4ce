"""The leaderboard as a static page and as Markdown, from the dict `cfpc-bench leaderboard` saves
(`leaderboard.json`, format version 1; see cfpc_mj.experiments.leaderboard).

`write_page(data, out)` writes, into the folder `out`:
  index.html               one self-contained page (inline CSS and a few lines of vanilla JS, nothing
                           fetched from the network: it works opened from the file system)
  fig/front-<world>.png    per world, overshoot (%) against settling time (s): one point per controller
                           at its means, with the confidence intervals as error bars
  fig/heatmap-<slug>.png   per controller, which runs failed: scenario x seed, one panel per world, the
                           cause written in each failed cell
The page holds the protocol (splits, seeds, confidence level, what a failure is, the rank rule), a
table per world (sortable by a click on a column header: numbers by their mean, n/a always last), and a
section per controller: its description, law, reference, parameters, source, tuning record, failure
heatmap, and every run with a link to its Rerun recording (`.rrd`, resolved from `out`) and the command
that opens it. Every text from the data is HTML-escaped. The figures are written first and the page last,
each atomically, so the page never points at a figure not yet there.

`write_markdown(data)` is the compact version for the README (`leaderboard.md`): one table per world with
rank, controller, failure rate, overshoot, settling time and RMSE, each as mean [lo, hi].
"""

from __future__ import annotations

import html
import json
import math
import re
import shlex
import textwrap
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Rectangle

from cfpc_mj.errors import CfpcError
from cfpc_mj.outputs import atomic_savefig, atomic_write_text, check_out_dir

#: The format version of leaderboard.json this module reads.
FORMAT_VERSION = 1
DPI = 120
CELL_PT = 7.5  # font size of the heatmap's cell labels
#: Aggregated metrics of a world's row, in table order: key -> (column header, unit kind).
ROW_METRICS: dict[str, tuple[str, str]] = {
    "failure_rate": ("Failure rate", "fraction"),
    "overshoot_pct": ("Overshoot (%)", "number"),
    "peak_force_n": ("Peak force (N)", "number"),
    "settling_time": ("Settling time (s)", "number"),
    "rmse": ("RMSE", "number"),
    "contact_losses": ("Contact losses", "number"),
}
#: Per-run metrics of a cell, in table order.
CELL_METRICS: dict[str, str] = {
    "overshoot_pct": "Overshoot (%)",
    "peak_force_n": "Peak force (N)",
    "settling_time": "Settling time (s)",
    "rmse": "RMSE",
    "contact_losses": "Contact losses",
}
#: The columns of leaderboard.md.
MARKDOWN_METRICS = ("failure_rate", "overshoot_pct", "settling_time", "rmse")
WORLD_TITLES = {"idealised": "Idealised world", "ur5e": "UR5e world"}
NA = "n/a"
# colours: colour-blind-safe pair (Okabe-Ito bluish green / vermillion), grey for a cell with no run
OK_COLOUR, FAIL_COLOUR, NONE_COLOUR = "#a6dcc6", "#d55e00", "#e6e6e6"


class LeaderboardDataError(CfpcError, ValueError):
    """The leaderboard dict cannot be rendered; the message names the field."""


# --------------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------------
def _e(value: Any) -> str:
    """HTML-escaped text of `value` ('' for None)."""
    return html.escape("" if value is None else str(value), quote=True)


def _num(value: Any) -> float | None:
    """A finite float, or None (None, NaN, inf, a bool or anything that is not a number)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    v = float(value)
    return v if math.isfinite(v) else None


def fmt_number(value: Any) -> str:
    """A number in at most 3 significant digits, no exponent for ordinary sizes; n/a when undefined."""
    v = _num(value)
    if v is None:
        return NA
    if v == 0:
        return "0"
    if abs(v) >= 1000:
        return f"{v:.0f}"
    if abs(v) < 1e-3:
        return f"{v:.2e}"
    return f"{v:.3g}"


def fmt_percent(fraction: Any) -> str:
    """A fraction (0..1) as a percentage with at most one decimal ('4.8%', '14%'); n/a when undefined."""
    v = _num(fraction)
    if v is None:
        return NA
    text = f"{100 * v:.1f}"
    return (text[:-2] if text.endswith(".0") else text) + "%"


def _stat(stat: Any) -> tuple[float | None, float | None, float | None]:
    """(mean, lo, hi) of a metric's {"mean", "lo", "hi"} (a bare number is a mean without interval)."""
    if isinstance(stat, dict):
        return _num(stat.get("mean")), _num(stat.get("lo")), _num(stat.get("hi"))
    return _num(stat), None, None


def fmt_interval(stat: Any, kind: str = "number") -> tuple[str, str]:
    """('mean', '[lo, hi]') texts of a metric; ('n/a', '') when its mean is undefined, and the interval
    '' when it has no bounds."""
    fmt = fmt_percent if kind == "fraction" else fmt_number
    mean, lo, hi = _stat(stat)
    if mean is None:
        return NA, ""
    if lo is None and hi is None:
        return fmt(mean), ""
    return fmt(mean), f"[{fmt(lo)}, {fmt(hi)}]"


def _slugs(names: Iterable[str]) -> dict[str, str]:
    """A file- and id-safe slug per name, unique among them (lowercase letters, digits, '-', '_')."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for name in names:
        base = re.sub(r"[^a-z0-9_-]+", "-", str(name).lower()).strip("-") or "x"
        slug, n = base, 2
        while slug in used:
            slug, n = f"{base}-{n}", n + 1
        used.add(slug)
        out[name] = slug
    return out


def _join(values: Any) -> str:
    if isinstance(values, list | tuple):
        return ", ".join(str(v) for v in values)
    return "" if values is None else str(values)


def _value_text(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, dict | list | tuple):
        return json.dumps(value, sort_keys=False, default=str)
    return "null" if value is None else str(value)


# --------------------------------------------------------------------------------------------------
# Reading the dict
# --------------------------------------------------------------------------------------------------
class _Board:
    """The leaderboard dict, checked and indexed for rendering."""

    def __init__(self, data: Any) -> None:
        if not isinstance(data, dict):
            raise LeaderboardDataError(f"leaderboard data: expected a dict, got {type(data).__name__}")
        version = data.get("version", FORMAT_VERSION)
        if version != FORMAT_VERSION:
            raise LeaderboardDataError(f"leaderboard data: format version {version!r} is not the one this "
                                       f"cfpc-bench reads ({FORMAT_VERSION}); rerun `cfpc-bench leaderboard`")
        self.data = data
        self.protocol: dict[str, Any] = data.get("protocol") or {}
        worlds = data.get("worlds")
        if not isinstance(worlds, dict):
            raise LeaderboardDataError("leaderboard data: 'worlds' must be a dict of world name -> {rows, cells}")
        self.worlds: dict[str, dict[str, Any]] = {}
        for name, world in worlds.items():
            if not isinstance(world, dict):
                raise LeaderboardDataError(f"leaderboard data: worlds.{name} must be a dict with 'rows' and 'cells'")
            rows = [r for r in world.get("rows") or [] if isinstance(r, dict)]
            cells = [c for c in world.get("cells") or [] if isinstance(c, dict)]
            for i, r in enumerate(rows):
                if "controller" not in r:
                    raise LeaderboardDataError(f"leaderboard data: worlds.{name}.rows[{i}] has no 'controller'")
            rows.sort(key=lambda r: (_num(r.get("rank")) is None, _num(r.get("rank")) or 0))
            self.worlds[str(name)] = {"rows": rows, "cells": cells}
        controllers = data.get("controllers") or {}
        if not isinstance(controllers, dict):
            raise LeaderboardDataError("leaderboard data: 'controllers' must be a dict of name -> description")
        self.controllers: dict[str, dict[str, Any]] = {str(k): (v if isinstance(v, dict) else {})
                                                       for k, v in controllers.items()}
        for world in self.worlds.values():  # a controller ranked but not described still gets its section
            for r in world["rows"]:
                self.controllers.setdefault(str(r["controller"]), {})
            for c in world["cells"]:
                if c.get("controller") is not None:
                    self.controllers.setdefault(str(c["controller"]), {})
        self.slug = _slugs(self.controllers)
        self.world_slug = _slugs(self.worlds)

    def label(self, name: str) -> str:
        return str(self.controllers.get(name, {}).get("label") or name)

    def candidate(self, name: str) -> bool:
        return bool(self.controllers.get(name, {}).get("candidate"))

    def world_title(self, world: str) -> str:
        return WORLD_TITLES.get(world, f"World {world}")

    def row_metrics(self, world: str) -> list[tuple[str, str, str]]:
        """(key, header, kind) of the aggregated metrics the world's rows hold, known ones first."""
        rows = self.worlds[world]["rows"]
        present = {k for r in rows for k, v in r.items() if isinstance(v, dict) and "mean" in v}
        out = [(k, h, kind) for k, (h, kind) in ROW_METRICS.items() if k in present]
        extra = sorted(present - set(ROW_METRICS))
        return out + [(k, k.replace("_", " ").capitalize(), "number") for k in extra]

    def scenarios(self, world: str) -> list[str]:
        """The world's scenarios: the protocol's, in its order, then any other that a cell names."""
        spec = ((self.protocol.get("test_split") or {}).get("scenarios") or {})
        names = [str(s) for s in (spec.get(world) or [])] if isinstance(spec, dict) else []
        for c in self.worlds[world]["cells"]:
            s = str(c.get("scenario"))
            if s not in names:
                names.append(s)
        return names

    def seeds(self, world: str | None = None) -> list[Any]:
        seeds = list((self.protocol.get("test_split") or {}).get("seeds") or [])
        worlds = [world] if world else list(self.worlds)
        for w in worlds:
            for c in self.worlds[w]["cells"]:
                if c.get("seed") not in seeds:
                    seeds.append(c.get("seed"))
        return seeds

    def cells_of(self, name: str, world: str) -> list[dict[str, Any]]:
        return [c for c in self.worlds[world]["cells"] if str(c.get("controller")) == name]

    def ci_text(self) -> str:
        ci = _num(self.protocol.get("ci"))
        n = self.protocol.get("bootstrap")
        level = f"{fmt_percent(ci)} confidence interval" if ci is not None else "confidence interval"
        return f"{level} (bootstrap, {n} resamples)" if n else level


# --------------------------------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------------------------------
def _tex(text: Any) -> str:
    """Text for matplotlib as written: a '$' is shown, not taken as the start of mathtext."""
    return str(text).replace("$", r"\$")


def _err(mean: float, lo: float | None, hi: float | None) -> tuple[float, float]:
    return (max(mean - lo, 0.0) if lo is not None else 0.0, max(hi - mean, 0.0) if hi is not None else 0.0)


def front_figure(board: _Board, world: str) -> tuple[Figure, list[str]]:
    """Overshoot (%) against settling time (s) of the world's controllers, with their intervals; and the
    labels of the controllers left out for want of both means."""
    fig = Figure(figsize=(6.5, 4.2), dpi=DPI, layout="constrained")
    ax = fig.add_subplot()
    left_out: list[str] = []
    plotted = 0
    colours = [f"C{i}" for i in range(10)]
    for i, row in enumerate(board.worlds[world]["rows"]):
        name = str(row["controller"])
        xm, xlo, xhi = _stat(row.get("settling_time"))
        ym, ylo, yhi = _stat(row.get("overshoot_pct"))
        if xm is None or ym is None:
            left_out.append(board.label(name))
            continue
        xe, ye = _err(xm, xlo, xhi), _err(ym, ylo, yhi)
        cand = board.candidate(name)
        colour = colours[i % len(colours)]
        ax.errorbar([xm], [ym], xerr=[[xe[0]], [xe[1]]], yerr=[[ye[0]], [ye[1]]], fmt="D" if cand else "o",
                    color=colour, ms=8, capsize=4, elinewidth=1.2, mec="black" if cand else colour)
        text = _tex(board.label(name)) + (" (candidate)" if cand else "")
        ax.annotate(text, (xm, ym), xytext=(7, 7), textcoords="offset points", fontsize=10, color="black",
                    bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": colour, "alpha": 0.85})
        plotted += 1
    ax.set_xlabel("settling time (s), mean and CI")
    ax.set_ylabel("overshoot (%), mean and CI")
    ax.set_title(f"{_tex(board.world_title(world))}: overshoot vs settling time (lower left is better)", fontsize=11)
    ax.grid(True, alpha=0.3)
    if not plotted:
        ax.text(0.5, 0.5, "no controller has a defined overshoot and settling time", ha="center", va="center",
                transform=ax.transAxes, color="0.4")
        ax.set_xticks([])
        ax.set_yticks([])
    else:
        ax.margins(0.15)
    if left_out:
        # an outside legend: constrained layout keeps room for it under the axis label
        fig.legend([Line2D([], [], linestyle="none")], ["not shown (no defined mean): " + _tex(", ".join(left_out))],
                   loc="outside lower left", frameon=False, fontsize=8, handlelength=0, handletextpad=0,
                   labelcolor="0.35")
    return fig, left_out


def _cause_text(cell: dict[str, Any], width: int) -> str:
    """The cell's cause in at most two lines of `width` characters (cut with an ellipsis; the page's
    table of runs has it whole)."""
    cause = str(cell.get("cause") or cell.get("status") or "failed")
    lines = textwrap.wrap(cause, width=width) or ["failed"]
    if len(lines) > 2:
        lines = lines[:2]
        lines[-1] = lines[-1][: max(width - 1, 1)] + "…"
    return _tex("\n".join(lines))


def heatmap_figure(board: _Board, name: str) -> Figure:
    """Which of the controller's runs failed: one panel per world, scenario (rows) x seed (columns);
    failed cells in vermillion with their cause, ok cells in green, grey where there was no run."""
    worlds = list(board.worlds)
    seeds = board.seeds()
    n_seeds = max(len(seeds), 1)
    heights = [max(len(board.scenarios(w)), 1) for w in worlds] or [1]
    width = min(1.6 + 1.5 * n_seeds, 16.0)
    fig = Figure(figsize=(width, 0.9 + sum(0.4 * h + 0.5 for h in heights)), dpi=DPI, layout="constrained")
    fig.suptitle(f"{_tex(board.label(name))}: failed runs per scenario and seed", fontsize=11)
    axes = fig.subplots(len(worlds) or 1, 1, squeeze=False, gridspec_kw={"height_ratios": heights})[:, 0]
    col_in = (width - 1.6) / n_seeds  # inches of a seed column
    wrap = max(int(0.9 * col_in * 72 / (CELL_PT * 0.55)), 8)  # characters of a cell's label that fit in it
    no_run = False
    for ax, world in zip(axes, worlds, strict=False):
        scen = board.scenarios(world)
        by_key = {(str(c.get("scenario")), c.get("seed")): c for c in board.cells_of(name, world)}
        for r, s in enumerate(scen):
            for k, seed in enumerate(seeds):
                cell = by_key.get((s, seed))
                if cell is None:
                    colour, text, tc = NONE_COLOUR, "no run", "0.45"
                    no_run = True
                elif cell.get("failed"):
                    colour, text, tc = FAIL_COLOUR, _cause_text(cell, wrap), "white"
                else:
                    colour, text, tc = OK_COLOUR, "ok", "#1b4d3e"
                ax.add_patch(_rect(k, r, colour))
                ax.text(k + 0.5, r + 0.5, text, ha="center", va="center", fontsize=CELL_PT, color=tc)
        ax.set_xlim(0, n_seeds)
        ax.set_ylim(max(len(scen), 1), 0)
        ax.set_xticks([k + 0.5 for k in range(len(seeds))], [_tex(f"seed {s}") for s in seeds], fontsize=9)
        ax.set_yticks([r + 0.5 for r in range(len(scen))], [_tex(s) for s in scen], fontsize=9)
        ax.tick_params(length=0)
        ax.xaxis.tick_top()
        ax.set_title(_tex(board.world_title(world)), fontsize=10, loc="left")
        for spine in ax.spines.values():
            spine.set_visible(False)
    handles = [Patch(color=OK_COLOUR, label="ok"), Patch(color=FAIL_COLOUR, label="failed (cause written)")]
    if no_run:
        handles.append(Patch(color=NONE_COLOUR, label="no run"))
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=8, frameon=False)
    return fig


def _rect(x: float, y: float, colour: str) -> Rectangle:
    return Rectangle((x + 0.03, y + 0.05), 0.94, 0.9, facecolor=colour, edgecolor="white", linewidth=1.5)


def _save(fig: Figure, path: Path) -> Path:
    return atomic_savefig(fig, path, dpi=DPI)


# --------------------------------------------------------------------------------------------------
# The page
# --------------------------------------------------------------------------------------------------
CSS = """
:root { --fg: #1d2329; --muted: #5b6670; --line: #d5dbe1; --head: #eef2f5; --accent: #0b5cad; }
* { box-sizing: border-box; }
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", Roboto, "DejaVu Sans", sans-serif; color: var(--fg);
       margin: 0 auto; padding: 1.2rem 1.5rem 3rem; max-width: 1180px; }
h1 { font-size: 1.7rem; margin: 0.2rem 0 0.2rem; }
h2 { font-size: 1.35rem; margin: 2.2rem 0 0.6rem; padding-bottom: 0.25rem; border-bottom: 2px solid var(--line); }
h3 { font-size: 1.15rem; margin: 1.6rem 0 0.4rem; }
h4 { font-size: 0.95rem; margin: 1rem 0 0.3rem; color: var(--muted); text-transform: uppercase;
     letter-spacing: 0.03em; }
a { color: var(--accent); }
.meta, .note { color: var(--muted); font-size: 0.88rem; }
nav { margin: 0.6rem 0 0; font-size: 0.92rem; }
nav a { margin-right: 1rem; }
code, pre { font-family: ui-monospace, "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: 0.85rem; }
pre.law { background: #f6f8fa; border: 1px solid var(--line); border-radius: 4px; padding: 0.6rem 0.8rem;
          white-space: pre-wrap; overflow-wrap: anywhere; margin: 0.2rem 0; }
dl.facts { display: grid; grid-template-columns: max-content 1fr; gap: 0.25rem 1rem; margin: 0.4rem 0; }
dl.facts dt { font-weight: 600; }
dl.facts dd { margin: 0; overflow-wrap: anywhere; }
table { border-collapse: collapse; margin: 0.4rem 0 0.6rem; font-size: 0.9rem; }
th, td { border: 1px solid var(--line); padding: 0.3rem 0.55rem; vertical-align: top; text-align: left; }
thead th { background: var(--head); font-weight: 600; vertical-align: bottom; }
td.num, th.num { text-align: right; font-variant-numeric: tabular-nums; }
td.num { white-space: nowrap; }
td .ci { display: block; color: var(--muted); font-size: 0.8rem; }
td.na { color: var(--muted); }
.scroll { overflow-x: auto; }
table.board { min-width: 100%; }
table.board tbody tr:nth-child(even), table.runs tbody tr:nth-child(even) { background: #fafbfc; }
th[data-type] { cursor: pointer; user-select: none; }
th[data-type]:hover, th[data-type]:focus { background: #dde5ec; outline: none; }
th[data-type]::after { content: " \\2195"; color: #9aa5ae; font-weight: normal; }
th[aria-sort="ascending"]::after { content: " \\25B2"; color: var(--accent); }
th[aria-sort="descending"]::after { content: " \\25BC"; color: var(--accent); }
.badge { display: inline-block; font-size: 0.72rem; font-weight: 600; padding: 0.05rem 0.45rem; margin-left: 0.4rem;
         border-radius: 0.7rem; background: #fff1d6; color: #7a4b00; border: 1px solid #e9c27a;
         vertical-align: middle; text-transform: uppercase; letter-spacing: 0.03em; }
.key { color: var(--muted); font-weight: normal; font-size: 0.8rem; margin-left: 0.4rem; }
tr.failed td.status { color: #a33a00; font-weight: 600; }
figure { margin: 0.6rem 0; }
figure img { max-width: 100%; height: auto; border: 1px solid var(--line); }
figcaption { color: var(--muted); font-size: 0.85rem; }
section.controller { border-top: 1px solid var(--line); margin-top: 1.6rem; }
h2 + section.controller { border-top: none; margin-top: 0; }
h2 + section.controller > h3 { margin-top: 0.8rem; }
.columns { display: grid; grid-template-columns: minmax(300px, 1fr) minmax(0, max-content); gap: 0 2rem;
           align-items: start; }
.columns figure img { max-width: min(100%, 760px); }
@media (max-width: 900px) { .columns { grid-template-columns: minmax(0, 1fr); } }
figure.front img { max-width: min(100%, 780px); }
details { margin: 0.6rem 0; }
details h4 { text-transform: none; letter-spacing: 0; font-size: 1rem; }
table.runs { width: 100%; }
table.board th:first-child { white-space: nowrap; }
summary { cursor: pointer; font-weight: 600; }
.cmd { display: block; margin-top: 0.15rem; white-space: nowrap; color: var(--muted); }
"""

#: Sorting of the tables with a class `sortable`: a click (or Enter / Space) on a header that has a
#: data-type ("number" or "text") sorts the body rows by the cells' data-sort, ascending first, then
#: descending; an empty data-sort (n/a) goes last both ways, ties keep the page's order.
JS = """
(function () {
  "use strict";
  function key(row, col) {
    var v = row.cells[col].getAttribute("data-sort");
    return v === null ? "" : v;
  }
  function sortBy(table, th, col) {
    var asc = th.getAttribute("aria-sort") !== "ascending";
    var numeric = th.getAttribute("data-type") === "number";
    var heads = table.tHead.rows[0].cells;
    for (var i = 0; i < heads.length; i++) {
      if (heads[i].hasAttribute("data-type")) { heads[i].setAttribute("aria-sort", "none"); }
    }
    th.setAttribute("aria-sort", asc ? "ascending" : "descending");
    var body = table.tBodies[0];
    var rows = Array.prototype.slice.call(body.rows);
    rows.sort(function (a, b) {
      var x = key(a, col), y = key(b, col);
      var order = Number(a.getAttribute("data-order")) - Number(b.getAttribute("data-order"));
      if (x === "" || y === "") { return x === y ? order : (x === "" ? 1 : -1); }
      var c = numeric ? Number(x) - Number(y) : x.localeCompare(y);
      return (asc ? c : -c) || order;
    });
    rows.forEach(function (r) { body.appendChild(r); });
  }
  var tables = document.querySelectorAll("table.sortable");
  Array.prototype.forEach.call(tables, function (table) {
    Array.prototype.forEach.call(table.tBodies[0].rows, function (r, i) { r.setAttribute("data-order", i); });
    Array.prototype.forEach.call(table.tHead.rows[0].cells, function (th, col) {
      if (!th.hasAttribute("data-type")) { return; }
      th.tabIndex = 0;
      th.addEventListener("click", function () { sortBy(table, th, col); });
      th.addEventListener("keydown", function (ev) {
        if (ev.key === "Enter" || ev.key === " ") { ev.preventDefault(); sortBy(table, th, col); }
      });
    });
  });
})();
"""


def _sort_attr(value: float | None) -> str:
    return "" if value is None else repr(float(value))


def _metric_td(stat: Any, kind: str) -> str:
    mean_text, ci_text = fmt_interval(stat, kind)
    mean = _stat(stat)[0]
    cls = "num na" if mean is None else "num"
    ci = f'<span class="ci">{_e(ci_text)}</span>' if ci_text else ""
    return f'<td class="{cls}" data-sort="{_sort_attr(mean)}">{_e(mean_text)}{ci}</td>'


def _world_table(board: _Board, world: str) -> str:
    rows = board.worlds[world]["rows"]
    metrics = board.row_metrics(world)
    ranks = [_num(r.get("rank")) for r in rows]
    tied = {x for x in ranks if x is not None and ranks.count(x) > 1}
    ci = _e(board.ci_text())
    head = ['<th class="num" data-type="number" aria-sort="ascending" title="rank (equal numbers: a tie)">Rank</th>',
            '<th data-type="text">Controller</th>']
    head += [f'<th class="num" data-type="number" title="mean [{ci}]">{_e(h)}</th>' for _, h, _ in metrics]
    head.append('<th class="num" data-type="number" title="runs (of which failed)">Runs</th>')
    body = []
    for row in rows:
        name = str(row["controller"])
        rank = _num(row.get("rank"))
        rank_text = NA if rank is None else (fmt_number(rank) + ("=" if rank in tied else ""))
        badge = '<span class="badge">candidate</span>' if board.candidate(name) else ""
        label = board.label(name)
        tie = ' title="tied"' if rank in tied else ""
        cells = [f'<td class="num{" na" if rank is None else ""}" data-sort="{_sort_attr(rank)}"{tie}>'
                 f"{_e(rank_text)}</td>",
                 f'<td data-sort="{_e(label.lower())}"><a href="#ctrl-{board.slug[name]}">{_e(label)}</a>{badge}</td>']
        cells += [_metric_td(row.get(k), kind) for k, _, kind in metrics]
        n_runs, n_failed = _num(row.get("n_runs")), _num(row.get("n_failed"))
        runs = fmt_number(n_runs) if n_runs is not None else NA
        failed = f'<span class="ci">{fmt_number(n_failed)} failed</span>' if n_failed is not None else ""
        cells.append(f'<td class="num" data-sort="{_sort_attr(n_runs)}">{_e(runs)}{failed}</td>')
        body.append(f'<tr data-controller="{_e(name)}">' + "".join(cells) + "</tr>")
    if not body:
        body.append(f'<tr><td colspan="{len(head)}" class="na">no controller was run in this world</td></tr>')
    return (f'<div class="scroll"><table class="board sortable" id="table-{board.world_slug[world]}">'
            f'<thead><tr>{"".join(head)}</tr></thead><tbody>{"".join(body)}</tbody></table></div>'
            f'<p class="note">Each cell: the mean over runs and below it [lo, hi], the {ci}. '
            f"A failed run counts in the failure rate; see the protocol for whether it counts in the other "
            f"metrics. Click a column header to sort (again to reverse); n/a sorts last.</p>")


def _protocol(board: _Board) -> str:
    p = board.protocol
    test = p.get("test_split") or {}
    tune = p.get("tuning_split") or {}
    facts: list[tuple[str, str]] = []
    scen = test.get("scenarios")
    if isinstance(scen, dict):
        for world, names in scen.items():
            facts.append((f"Test scenarios ({board.world_title(str(world))})", _join(names)))
    elif scen is not None:
        facts.append(("Test scenarios", _join(scen)))
    facts.append(("Test seeds", _join(test.get("seeds"))))
    for k, v in test.items():
        if k not in ("scenarios", "seeds"):
            facts.append((f"Test {k.replace('_', ' ')}", _value_text(v)))
    facts.append(("Tuning scenarios", _join(tune.get("scenarios"))))
    facts.append(("Tuning seeds", _join(tune.get("seeds"))))
    for k, v in tune.items():
        if k not in ("scenarios", "seeds"):
            facts.append((f"Tuning {k.replace('_', ' ')}", _value_text(v)))
    facts.append(("Intervals", board.ci_text()))
    facts.append(("Failure", _value_text(p.get("failure", NA))))
    facts.append(("Rank rule", _value_text(p.get("rank_rule", NA))))
    known = {"test_split", "tuning_split", "ci", "bootstrap", "failure", "rank_rule"}
    facts += [(k.replace("_", " ").capitalize(), _value_text(v)) for k, v in p.items() if k not in known]
    items = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in facts)
    return ('<section id="protocol"><h2>Protocol</h2>'
            "<p>Every controller is tuned on the tuning split only and ranked on the test split, "
            "whose scenarios and seeds no controller was tuned on.</p>"
            f'<dl class="facts">{items}</dl></section>')


def _kv_table(pairs: Iterable[tuple[str, Any]], cls: str, heads: Sequence[str]) -> str:
    rows = "".join(f"<tr><td><code>{_e(k)}</code></td><td>{_e(_value_text(v))}</td></tr>" for k, v in pairs)
    head = "".join(f"<th>{_e(h)}</th>" for h in heads)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>'


def _recording(rrd: str, out: Path) -> tuple[Path, bool] | None:
    """Where a cell's recording is: (path relative to `out`, True) when it is inside `out` (the page's
    folder), (absolute path, False) when elsewhere, None when there is no such file. A relative path is
    taken from `out` first (the format's own), then from the working folder (a path written as
    out/rrd/...)."""
    path = Path(rrd)
    for target in [path] if path.is_absolute() else [out / path, path]:
        if target.is_file():
            target = target.resolve()
            try:
                return target.relative_to(out.resolve()), True
            except ValueError:
                return target, False
    return None


def _rrd_td(rrd: Any, out: Path) -> str:
    if not rrd:
        return '<td class="na">none</td>'
    found = _recording(str(rrd), out)
    if found is None:
        return f'<td class="na">{_e(rrd)} (not found)</td>'
    path, inside = found
    href = quote(path.as_posix()) if inside else path.as_uri()
    cmd = f"cfpc-bench view {shlex.quote(path.as_posix())}"
    where = "run from the folder of this page" if inside else "the recording is outside the folder of this page"
    return (f'<td><a href="{_e(href)}">{_e(path.name)}</a>'
            f'<code class="cmd" title="{_e(where)}">{_e(cmd)}</code></td>')


def _runs_table(board: _Board, name: str, out: Path) -> str:
    parts = []
    total = 0
    for world in board.worlds:
        cells = board.cells_of(name, world)
        if not cells:
            continue
        total += len(cells)
        keys = [k for k in CELL_METRICS if any(k in c for c in cells)]
        head = ["Scenario", "Seed", "Status", "Cause", *(CELL_METRICS[k] for k in keys), "Recording"]
        rows = []
        scen, seeds = board.scenarios(world), board.seeds(world)
        for c in sorted(cells, key=lambda c: (scen.index(str(c.get("scenario"))), seeds.index(c.get("seed")))):
            failed = bool(c.get("failed"))
            tds = [f"<td>{_e(c.get('scenario'))}</td>", f'<td class="num">{_e(c.get("seed"))}</td>',
                   f'<td class="status">{_e(c.get("status") or ("failed" if failed else "ok"))}</td>',
                   f"<td>{_e(c.get('cause') or '')}</td>"]
            tds += [f'<td class="num{" na" if _num(c.get(k)) is None else ""}">{_e(fmt_number(c.get(k)))}</td>'
                    for k in keys]
            tds.append(_rrd_td(c.get("rrd"), out))
            rows.append(f'<tr class="{"failed" if failed else "ok"}">{"".join(tds)}</tr>')
        numeric = {"Seed", *CELL_METRICS.values()}
        ths = "".join(f'<th class="num">{_e(h)}</th>' if h in numeric else f"<th>{_e(h)}</th>" for h in head)
        parts.append(f'<h4>{_e(board.world_title(world))}</h4><div class="scroll"><table class="runs">'
                     f"<thead><tr>{ths}</tr></thead><tbody>{''.join(rows)}</tbody></table></div>")
    if not parts:
        return '<p class="note">No runs.</p>'
    return (f"<details><summary>Every run ({total}) and its recording</summary>"
            '<p class="note">A recording opens with the command below it, run from the folder of this page '
            "(it holds the <code>rrd/</code> folder).</p>" + "".join(parts) + "</details>")


def _controller(board: _Board, name: str, out: Path) -> str:
    c = board.controllers.get(name, {})
    slug = board.slug[name]
    badge = '<span class="badge">candidate</span>' if board.candidate(name) else ""
    facts = [("Source", c.get("source") or NA), ("Reference", c.get("reference") or NA)]
    tuning = c.get("tuning")
    facts.append(("Tuning", "defaults, not tuned" if not tuning else "tuned (record below)"))
    items = "".join(f"<dt>{_e(k)}</dt><dd>{_e(v)}</dd>" for k, v in facts)
    html_parts = [f'<section class="controller" id="ctrl-{slug}">',
                  f'<h3>{_e(board.label(name))}{badge}<span class="key">{_e(name)}</span></h3>']
    if c.get("description"):
        html_parts.append(f'<p class="desc">{_e(c["description"])}</p>')
    html_parts.append(f'<div class="columns"><div><dl class="facts">{items}</dl>')
    if c.get("law"):
        html_parts.append(f'<h4>Law</h4><pre class="law">{_e(c["law"])}</pre>')
    params = c.get("params")
    html_parts.append("<h4>Parameters</h4>")
    if isinstance(params, dict) and params:
        html_parts.append(_kv_table(params.items(), "params", ("parameter", "value")))
    else:
        html_parts.append('<p class="note">none</p>')
    if isinstance(tuning, dict) and tuning:
        html_parts.append("<h4>Tuning record</h4>")
        order = ["split", "scenarios", "seeds", "budget", "objective"]
        keys = [k for k in order if k in tuning] + [k for k in tuning if k not in order]
        html_parts.append(_kv_table(((k, _join(tuning[k]) if isinstance(tuning[k], list) else tuning[k])
                                     for k in keys), "tuning", ("field", "value")))
    elif tuning:
        html_parts.append(f"<h4>Tuning record</h4><p>{_e(_value_text(tuning))}</p>")
    html_parts.append("</div><div><h4>Failures</h4>"
                      f'<figure><img src="fig/heatmap-{slug}.png" alt="{_e(board.label(name))}: failed runs per '
                      f'scenario and seed"><figcaption>Scenario x seed per world; a failed cell gives the cause.'
                      "</figcaption></figure></div></div>")
    html_parts.append(_runs_table(board, name, out))
    html_parts.append("</section>")
    return "".join(html_parts)


def render_page(board: _Board, out: Path, left_out: dict[str, list[str]]) -> str:
    """The page's HTML (figures are expected in out/fig)."""
    d = board.data
    meta = " · ".join(x for x in (f"created {_e(d['created'])}" if d.get("created") else "",
                                  f"git {_e(d['git'])}" if d.get("git") else "",
                                  f"format version {_e(d.get('version', FORMAT_VERSION))}") if x)
    nav = ['<a href="#protocol">Protocol</a>']
    nav += [f'<a href="#world-{board.world_slug[w]}">{_e(board.world_title(w))}</a>' for w in board.worlds]
    nav.append('<a href="#controllers">Controllers</a>')
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             '<link rel="icon" href="data:,">',
             "<title>cfpc-bench leaderboard</title>", f"<style>{CSS}</style></head><body>",
             "<header><h1>cfpc-bench leaderboard</h1>",
             f'<p class="meta">{meta}</p><nav>{"".join(nav)}</nav></header>',
             _protocol(board)]
    for w in board.worlds:
        ws = board.world_slug[w]
        note = ""
        if left_out.get(w):
            note = f" Not shown, for want of a defined mean: {_e(', '.join(left_out[w]))}."
        parts.append(f'<section id="world-{ws}" class="world"><h2>{_e(board.world_title(w))}</h2>'
                     + _world_table(board, w)
                     + f'<figure class="front"><img src="fig/front-{ws}.png" '
                       f'alt="{_e(board.world_title(w))}: overshoot against settling time"><figcaption>'
                       "Overshoot against settling time, one point per controller at "
                       f"its means, error bars the intervals; lower left is better.{note}</figcaption></figure>"
                     + "</section>")
    parts.append('<section id="controllers"><h2>Controllers</h2>')
    parts += [_controller(board, name, out) for name in board.controllers]
    parts.append("</section>")
    parts.append('<footer class="note"><p>Written by <code>cfpc-bench leaderboard</code> from '
                 "<code>leaderboard.json</code>.</p></footer>")
    parts.append(f"<script>{JS}</script></body></html>")
    return "\n".join(parts) + "\n"


def write_page(data: dict, out: Path) -> Path:
    """Write `out/index.html` and its figures `out/fig/*.png` from the leaderboard dict; returns the page's
    path. Raises LeaderboardDataError when the dict is not a leaderboard of format version 1, OutputError
    when `out` cannot be written."""
    board = _Board(data)
    out = check_out_dir(out)
    fig_dir = out / "fig"
    left_out: dict[str, list[str]] = {}
    for world in board.worlds:
        fig, left_out[world] = front_figure(board, world)
        _save(fig, fig_dir / f"front-{board.world_slug[world]}.png")
    for name in board.controllers:
        _save(heatmap_figure(board, name), fig_dir / f"heatmap-{board.slug[name]}.png")
    return atomic_write_text(out / "index.html", render_page(board, out, left_out))


# --------------------------------------------------------------------------------------------------
# Markdown
# --------------------------------------------------------------------------------------------------
def _md(text: Any) -> str:
    """Text for a Markdown table cell: pipes escaped, line breaks flattened."""
    return " ".join(str(text).split()).replace("|", "\\|")


def write_markdown(data: dict) -> str:
    """`leaderboard.md`: per world a table of rank, controller, failure rate, overshoot, settling time
    and RMSE, each metric as 'mean [lo, hi]' (n/a when undefined)."""
    board = _Board(data)
    d = board.data
    test = board.protocol.get("test_split") or {}
    lines = ["# Leaderboard", ""]
    about = [f"test seeds {_join(test.get('seeds'))}" if test.get("seeds") else "", board.ci_text(),
             f"created {d['created']}" if d.get("created") else "", f"git {d['git']}" if d.get("git") else ""]
    lines += [_md("; ".join(a for a in about if a)) + ".", ""]
    if board.protocol.get("rank_rule"):
        lines += [f"Rank: {_md(board.protocol['rank_rule'])}", ""]
    for world in board.worlds:
        rows = board.worlds[world]["rows"]
        ranks = [_num(r.get("rank")) for r in rows]
        lines += [f"## {_md(board.world_title(world))}", ""]
        heads = ["Rank", "Controller"] + [ROW_METRICS[k][0] for k in MARKDOWN_METRICS]
        lines.append("| " + " | ".join(heads) + " |")
        lines.append("|---:|---|" + "---:|" * len(MARKDOWN_METRICS))
        for row, rank in zip(rows, ranks, strict=True):
            name = str(row["controller"])
            rank_text = NA if rank is None else fmt_number(rank) + ("=" if ranks.count(rank) > 1 else "")
            label = board.label(name) + (" (candidate)" if board.candidate(name) else "")
            vals = []
            for k in MARKDOWN_METRICS:
                mean, ci = fmt_interval(row.get(k), ROW_METRICS[k][1])
                vals.append(f"{mean} {ci}".strip())
            lines.append("| " + " | ".join([rank_text, _md(label), *map(_md, vals)]) + " |")
        if not rows:
            lines.append("| " + " | ".join([NA, "no controller run"] + [""] * len(MARKDOWN_METRICS)) + " |")
        lines.append("")
    return "\n".join(lines)
