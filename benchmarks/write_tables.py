"""Write the docs' results tables from the committed data, never by hand.

    python benchmarks/write_tables.py          # rewrite the tables in place
    python benchmarks/write_tables.py --check  # exit 1 (naming the table) when a committed table is stale

Each table lives between `<!-- NAME:start -->` and `<!-- NAME:end -->` in its page and is generated from one
committed JSON file:
- `force-mode-validation` (docs/ur-force-mode.md): benchmarks/force_mode_fit.json, written by
  benchmarks/identify_force_mode_cell.py: each recorded case of the real UR10e against the simulated cell.
- `force-mode-tuning` (docs/ur-force-mode.md): benchmarks/ur_force_mode_tuning.json, written by
  benchmarks/tune_ur_force_mode.py: the best settings of the search behind ur-force-mode-tuned.
- `force-mode-predictions` (docs/ur-force-mode.md): benchmarks/force_mode_predictions.json, written by
  benchmarks/predict_force_mode.py: the cells' predictions for the experiment's other cases.
- `results-table` (README.md): benchmarks/baseline.json (`cfpc-bench bench`, copied as docs/bench.md
  says): profile constant, one row per scenario, one column per controller (the matrix's order,
  bench.DEFAULT_SURFACES / DEFAULT_CONTROLLERS), each cell mean overshoot · largest peak · seeds ok.
- `results-full` (docs/results.md): benchmarks/baseline.json: every cell of profile constant, every column.
- `speed-table`, `speed-targets`, `speed-ceiling` (docs/speed.md): benchmarks/speed.json
  (benchmarks/bench_speed.py); `speed-matrix` (docs/speed.md): benchmarks/baseline.json's meta (the default
  matrix's size and wall time).
- `world-profiles`, `world-profiles-summary` (docs/world-profiles.md): benchmarks/baseline.json: the cells of
  the `-ur5e` scenarios of bench.DEFAULT_SURFACES, profile constant, every controller.
- `surfaces-controllers` (docs/surfaces.md): benchmarks/baseline.json: the cells of complex, casting and
  blade, profile constant, every controller.
- `facets-blade`, `facets-casting` (docs/surfaces.md): benchmarks/facets.json (benchmarks/bench_facets.py).
- `speed-vs` (docs/speed.md): benchmarks/speed_vs.json (benchmarks/bench_speed_vs.py).
- `gym-speed` (docs/gym.md): benchmarks/gym_speed.json (benchmarks/bench_gym.py).
- `ray-speed` (docs/ray.md): benchmarks/ray_speed.json (benchmarks/bench_ray.py).
- `robustness-headline`, `robustness-run` (docs/robustness.md): benchmarks/robustness/envelope.json
  (`cfpc-bench robustness`): the envelope, and the run's size and wall time (its meta).
- `false-triggers` (docs/robustness.md): benchmarks/false_triggers.json (benchmarks/bench_false_triggers.py),
  at today's detector setting.
- `noise-lag-must-hold` (docs/robustness.md): benchmarks/noise-lag/must-hold.json
  (benchmarks/bench_noise_lag_grid.py); `noise-lag-run` (docs/robustness.md): benchmarks/noise-lag/envelope.json
  (the same run's grid, size and wall time).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

from cfpc_mj.experiments.bench import DEFAULT_CONTROLLERS, DEFAULT_SURFACES

ROOT = Path(__file__).resolve().parent.parent


def _n(x: object, fmt: str) -> str:
    return "n/a" if x is None else format(x, fmt)


def _ratio(a: object, b: object) -> str:
    return f"{b / a - 1:+.0%}" if isinstance(a, (int, float)) and isinstance(b, (int, float)) and a else "n/a"


def force_mode_validation(data: dict) -> str:
    lines = ["| recorded case | peak real (N) | sim | diff | f_dom real (Hz) | sim | diff | hold std real (N) | sim |"
             " within 40 % / 30 % |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in data["runs"]:
        R, S, C = r["real"], r["sim"], r["checks"]
        ok = ("yes" if C["peak_N"]["ok"] else "**no**") + " / " + ("yes" if C["f_dom_Hz"]["ok"] else "**no**")
        lines.append(f"| {r['case'].removesuffix('.npz')} | {_n(R['peak_N'], '.0f')} | {_n(S['peak_N'], '.0f')} | "
                     f"{_ratio(R['peak_N'], S['peak_N'])} | {_n(R['f_dom_Hz'], '.2f')} | {_n(S['f_dom_Hz'], '.2f')} | "
                     f"{_ratio(R['f_dom_Hz'], S['f_dom_Hz'])} | {_n(R['hold_std_N'], '.1f')} | "
                     f"{_n(S['hold_std_N'], '.1f')} | {ok} |")
    fam = ", ".join(f"{f}: k_e {data['k_e'][f]:g} N/m, c_e {data['c_e'][f]:g} N s/m" for f in data["k_e"])
    lines += ["", f"Identified: K0 = {data['k0_lin']:g} (m/s)/(N s); {fam}."]
    return "\n".join(lines)


def force_mode_tuning(data: dict) -> str:
    lines = ["| gain scaling | damping | z speed limit (m/s) | seeds not ok | overshoot (N) | settling (s) | RMSE (N) |"
             " peak (N) |", "|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in data["rows"][:8]:
        lines.append(f"| {r['gain_scaling']:g} | {r['damping']:g} | {r['speed_limit']:g} | {r['not_ok']}/{r['runs']} | "
                     f"{_n(r['overshoot_n'], '.2f')} | {_n(r['settling_time'], '.2f')} | {_n(r['rmse'], '.2f')} | "
                     f"{_n(r['peak_force_n'], '.1f')} |")
    return "\n".join(lines) + f"\n\nThe best 8 of {len(data['rows'])} settings, ranked by {', '.join(data['rank_by'])}."


def force_mode_predictions(data: dict) -> str:
    lines = ["| case (not in the calibration set) | run | peak (N) | f_dom (Hz) | hold mean (N) | hold std (N) |"
             " time without contact 0.5-5 s |", "|---|---|---:|---:|---:|---:|---:|"]
    for r in data["cases"]:
        s = r["sim"]
        lines.append(f"| {r['case']} | {r['status']} | {_n(s['peak_N'], '.0f')} | {_n(s['f_dom_Hz'], '.2f')} | "
                     f"{_n(s['hold_mean_N'], '.1f')} | {_n(s['hold_std_N'], '.1f')} | {_n(s['lost_frac'], '.0%')} |")
    return "\n".join(lines)


def _in_order(names: Iterable[str], order: Sequence[str]) -> list[str]:
    """The names found in the data: those of `order` (the matrix's) first in its order, then any other as found."""
    found = list(dict.fromkeys(names))
    return [n for n in order if n in found] + [n for n in found if n not in order]


def _vals(cell: dict, metric: str) -> list[float]:
    return [v for v in cell["metrics"].get(metric, {}).get("values", []) if v is not None]


def _mean(cell: dict, metric: str) -> float | None:
    return cell["metrics"].get(metric, {}).get("mean")


def _max(cell: dict, metric: str) -> float | None:
    v = _vals(cell, metric)
    return max(v) if v else None


def _sum(cell: dict, metric: str) -> float | None:
    v = _vals(cell, metric)
    return sum(v) if v else None


def _cells(data: dict, profile: str = "constant") -> tuple[list[str], list[str], dict[tuple[str, str], dict]]:
    """A baseline's cells of one profile (no swept parameter): scenarios and controllers in the matrix's order."""
    by = {(c["surface"], c["controller"]): c for c in data["cells"].values()
          if c["profile"] == profile and c.get("param") is None}
    return (_in_order((s for s, _ in by), DEFAULT_SURFACES), _in_order((c for _, c in by), DEFAULT_CONTROLLERS), by)


def _not_ok(cell: dict) -> str:
    """'' when every seed is ok, else '**k/n ok**' and how many seeds were not measured at all (unstable, ...)."""
    if cell["n_ok"] == cell["n"]:
        return ""
    other: dict[str, int] = {}
    for f in cell["failed"]:
        if f["status"] != "degraded":
            other[f["status"]] = other.get(f["status"], 0) + 1
    extra = ", ".join(f"{k} {s}" for s, k in other.items())
    return f"**{cell['n_ok']}/{cell['n']} ok**" + (f" ({extra})" if extra else "")


def results_table(data: dict) -> str:
    surfaces, ctrls, by = _cells(data)
    lines = ["| scenario | " + " | ".join(ctrls) + " |", "|---|" + "---|" * len(ctrls)]
    for s in surfaces:
        row = []
        for c in ctrls:
            cell = by.get((s, c))
            if cell is None:
                row.append("–")
                continue
            os_, peak = _mean(cell, "overshoot_pct"), _max(cell, "peak_force_n")
            parts = [] if os_ is None and peak is None else [f"{_n(os_, '.1f')} % · {_n(peak, '.1f')} N"]
            parts += [_not_ok(cell)] if _not_ok(cell) else []
            row.append(" · ".join(parts))
        lines.append(f"| {s} | " + " | ".join(row) + " |")
    return "\n".join(lines)


def results_full(data: dict) -> str:
    surfaces, ctrls, by = _cells(data)
    lines = ["| scenario | controller | ok / seeds | overshoot true (%) | peak (N) | settling (s) |"
             " RMSE after settling (N) | contact losses | largest tangential error (mm) |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for s in surfaces:
        for c in ctrls:
            cell = by.get((s, c))
            if cell is None:
                continue
            ok = f"{cell['n_ok']}/{cell['n']}"
            tan = _max(cell, "tangential_max")
            tan_mm = None if tan is None else tan * 1e3
            lines.append(f"| {s} | {c} | {ok if cell['n_ok'] == cell['n'] else '**' + ok + '**'} | "
                         f"{_n(_mean(cell, 'overshoot_pct'), '.1f')} | {_n(_max(cell, 'peak_force_n'), '.1f')} | "
                         f"{_n(_mean(cell, 'settling_time'), '.2f')} | {_n(_mean(cell, 'rmse'), '.2f')} | "
                         f"{_n(_sum(cell, 'contact_losses'), '.0f')} | {_n(tan_mm, '.1f')} |")
    return "\n".join(lines)


def _settling(cell: dict) -> str:
    """Mean settling time of the seeds that settled, and how many did when not all."""
    n = len(_vals(cell, "settling_time"))
    return _n(_mean(cell, "settling_time") if n else None, ".2f") + ("" if n == cell["n"] else f" ({n}/{cell['n']})")


def _cell_table(data: dict, surfaces: Sequence[str]) -> str:
    """The constant-profile cells of `surfaces` (in that order), every controller (the matrix's order)."""
    _, ctrls, by = _cells(data)
    lines = ["| scenario | controller | ok / seeds | overshoot true (%) | peak (N) | settling (s; seeds settled) |"
             " RMSE (N) | contact losses |", "|---|---|---|---:|---:|---:|---:|---:|"]
    for s in surfaces:
        for c in ctrls:
            cell = by.get((s, c))
            if cell is None:
                continue
            ok = f"{cell['n_ok']}/{cell['n']}" if cell["n_ok"] == cell["n"] else _not_ok(cell).replace(" ok**", "**")
            lines.append(f"| {s} | {c} | {ok} | {_n(_mean(cell, 'overshoot_pct'), '.1f')} | "
                         f"{_n(_max(cell, 'peak_force_n'), '.1f')} | {_settling(cell)} | "
                         f"{_n(_mean(cell, 'rmse'), '.2f')} | {_n(_sum(cell, 'contact_losses'), '.0f')} |")
    return "\n".join(lines)


def _ur5e_surfaces(data: dict) -> list[str]:
    return [s for s in _cells(data)[0] if s.endswith("-ur5e")]


def world_profiles(data: dict) -> str:
    return _cell_table(data, _ur5e_surfaces(data))


def world_profiles_summary(data: dict) -> str:
    """Per controller, over the -ur5e scenarios: seeds ok, the range of the scenarios' mean overshoot, the
    largest peak and where, contact losses, and the seeds that did not complete (unstable, ...)."""
    surfaces = _ur5e_surfaces(data)
    _, ctrls, by = _cells(data)
    lines = []
    for c in ctrls:
        cells = [(s, by[(s, c)]) for s in surfaces if (s, c) in by]
        if not cells:
            continue
        n_ok, n = sum(x["n_ok"] for _, x in cells), sum(x["n"] for _, x in cells)
        os_ = [v for _, x in cells if (v := _mean(x, "overshoot_pct")) is not None]
        peaks = [(v, s) for s, x in cells if (v := _max(x, "peak_force_n")) is not None]
        losses = sum(_sum(x, "contact_losses") or 0 for _, x in cells)
        other: dict[str, int] = {}
        for _, x in cells:
            for f in x["failed"]:
                if f["status"] != "degraded":
                    other[f["status"]] = other.get(f["status"], 0) + 1
        parts = [f"{n_ok}/{n} seeds ok"]
        if os_:
            parts.append(f"mean overshoot {min(os_):.1f}–{max(os_):.1f} % by scenario")
        if peaks:
            pk, where = max(peaks)
            parts.append(f"largest peak {pk:.1f} N ({where})")
        parts.append(f"contact losses {losses:.0f}")
        parts += [f"{k} {st}" for st, k in other.items()]
        lines.append(f"- **{c}**: " + "; ".join(parts) + ".")
    return "\n".join(lines)


#: The free-form and file scenarios docs/surfaces.md shows from the default matrix.
_FREEFORM_SURFACES = ("complex", "casting", "blade")


def surfaces_controllers(data: dict) -> str:
    return _cell_table(data, [s for s in _cells(data)[0] if s in _FREEFORM_SURFACES])


def speed_matrix(data: dict) -> str:
    m = data["meta"]
    jobs = f"`--jobs {m['jobs']}`" + (f", Ray {m['ray']}" if m.get("ray") else "")
    return (f"The default matrix (`benchmarks/baseline.json`'s run): {m['n_cases']} cases in "
            f"{m['wall_time_s']:.0f} s wall with {jobs} ({m['wall_time_s'] / m['n_cases']:.2f} s a case"
            + (f"; {m['n_resumed']} resumed" if m.get("n_resumed") else "") + ").")


def _sag(um: float) -> str:
    return f"{um:.1f}" if um < 10 else f"{um:.0f}"


def _facets(runs: dict[str, list[dict]], key: str, label: str, sag: bool) -> str:
    """One facets table: a column per resolution but the first (the fine reference, ripple 0 by definition)."""
    first = next(iter(runs.values()))[1:]
    cols = [r[key] for r in first]
    lines = [f"| {label} | " + " | ".join(f"{x:g}" for x in cols) + " |", "|---|" + "---|" * len(cols)]
    if sag:
        lines.append("| chord sag Δ²/(8R), R = 0.35 m (um) | " + " | ".join(_sag(r["chord_sag_um"]) for r in first)
                     + " |")
    for ctrl, rs in runs.items():
        by = {r[key]: r for r in rs}
        lines.append(f"| ripple, {ctrl} (N rms) | "
                     + " | ".join(_n(by[x]["ripple_rms_n"] if x in by else None, ".3f") for x in cols) + " |")
    return "\n".join(lines)


def facets_blade(data: dict) -> str:
    return _facets(data["blade"], "facet_mm", "blade facet (mm)", sag=True)


def facets_casting(data: dict) -> str:
    return _facets(data["casting"], "spacing_mm", "casting spacing (mm)", sag=False)


#: speed.json's stages (us_per_tick), with what the table says of the first two.
_STAGE_LABELS = {"physics_mj_step": "physics_mj_step (n_sub steps + sensor model)",
                 "physics_friction": "physics_friction (the simulator's friction model, once a tick)"}


def speed_table(data: dict) -> str:
    rs = data["results"]

    def row(label: str, f: Callable[[dict], str]) -> str:
        return f"| {label} | " + " | ".join(f(r) for r in rs) + " |"

    lines = ["| µs per control tick | " + " | ".join(f"{r['control_rate']:g} Hz" for r in rs) + " |",
             "|---|" + "---|" * len(rs)]
    for stage in dict.fromkeys(k for r in rs for k in r["us_per_tick"]):
        lines.append(row(_STAGE_LABELS.get(stage, stage), lambda r, s=stage: _n(r["us_per_tick"].get(s), ".0f")))
    lines += [
        row("physics total / control side total", lambda r: f"{r['physics_us']:.0f} / {r['control_us']:.0f}"),
        row("**control side / physics**", lambda r: f"**{r['control_over_physics']:.2f}**"),
        row("**real-time factor of the full loop**", lambda r: f"**{r['rtf']:.0f}x**"),
        row("bare `mj_step`, free space (µs/step; real-time factor)",
            lambda r: f"{r['bare_mj_step_us']:.1f}; {r['bare_rtf']:.0f}x"),
        row("full loop / bare `mj_step`", lambda r: f"{r['full_over_bare']:.1f}"),
        row("bare `mj_step` in contact (µs/step)", lambda r: f"{r['contact_mj_step_us']:.1f}"),
        row("physics-only ceiling (real-time factor with a free control side)",
            lambda r: f"{r['physics_ceiling_rtf']:.0f}x"),
        row("what 50x leaves per tick beyond `mj_step` (µs)", lambda r: f"{r['budget_50x_us']:.0f}"),
        row("controller API: Observation + Command + the loop's checks + channel writes (µs)",
            lambda r: f"{r['api_us']['total']:.2f}"),
        row("**controller API's share of the tick** (issue 10: at most 5%)",
            lambda r: f"**{r['api_fraction']:.1%}**"),
    ]
    return "\n".join(lines)


def speed_targets(data: dict) -> str:
    t, rs = data["targets"], data["results"]

    def verdict(ok: bool) -> str:
        return "met" if ok else "**not met**"

    cop = "; ".join(f"{r['control_over_physics']:.2f} at {r['control_rate']:g} Hz "
                    f"({verdict(r['control_over_physics'] <= t['control_over_physics_max'])})" for r in rs)
    fast = [r for r in rs if r["control_rate"] == 500]
    rtf = "; ".join(f"{r['rtf']:.0f}x ({verdict(r['rtf'] >= t['rtf_500hz_min'])})" for r in fast) or "n/a"
    return (f"The targets in this run (`targets` in `benchmarks/speed.json`): control side at most "
            f"{t['control_over_physics_max']:g}x the physics: {cop}. At least {t['rtf_500hz_min']:g}x real time "
            f"at 500 Hz: {rtf}.")


def speed_ceiling(data: dict) -> str:
    rs = data["results"]

    def each(f: Callable[[dict], object], fmt: str, unit: str = "") -> str:
        return ", ".join(f"{format(f(r), fmt)}{unit} at {r['control_rate']:g} Hz" for r in rs)

    vs_step = each(lambda r: r["control_us"] / r["us_per_tick"]["physics_mj_step"], ".2f", "x")
    return (f"In this run MuJoCo's own step on this model in contact (`mj_step`, physics dt "
            f"{data['physics_dt'] * 1e3:g} ms) costs {each(lambda r: r['contact_mj_step_us'], '.1f', ' µs')}, "
            f"{each(lambda r: r['n_sub'], 'd', ' steps a tick')}: that caps the loop at "
            f"{each(lambda r: r['physics_ceiling_rtf'], '.0f', 'x')} with nothing else running, and "
            f"{data['targets']['rtf_500hz_min']:g}x real time leaves "
            f"{each(lambda r: r['budget_50x_us'], '.0f', ' µs a tick')} for everything else. The friction model "
            f"counts as physics above; against `mj_step` alone the control side is {vs_step}.")


def speed_vs(data: dict) -> str:
    """benchmarks/speed_vs.json (benchmarks/bench_speed_vs.py): this revision against the one before force mode."""
    lines = ["| controller | rate | tick / mj_step | ratio | API µs a tick | ratio | control / physics ratio "
             "| tick µs (not judged) | ratio | fastest rounds |", "|---|---|---|---|---|---|---|---|---|---|"]
    for c, by_rate in data["summary"].items():
        for rate, row in by_rate.items():
            ts, api, cp, tick = row["tick_over_mj_step"], row["api_us"], row["control_over_physics"], row["tick_us"]
            lines.append(f"| {c} | {rate} Hz | {ts['old']:.2f} → {ts['new']:.2f} | **{ts['ratio']:.3f}** | "
                         f"{api['old']:.2f} → {api['new']:.2f} | **{api['ratio']:.3f}** | {cp['ratio']:.3f} | "
                         f"{tick['old']:.0f} → {tick['new']:.0f} | {tick['ratio']:.3f} | {tick['ratio_min']:.3f} |")
    verdict = ("every judged ratio within the 5 % budget" if not data["regressions"]
               else "over the 5 % budget: " + "; ".join(data["regressions"]))
    return (f"`{data['head'][:7]}` against `{data['against'][:7]}` (the revision before the force-mode API), "
            f"{data['scenario']}, {data['rounds']} alternating rounds, medians (ratio new / old, bold: judged; "
            f"the last column the ratio of the fastest rounds' tick), Python {data['python']}, run "
            f"{data['created'][:10]}: **{verdict}**.\n\n" + "\n".join(lines))


def gym_speed(data: dict) -> str:
    reps = data["reps"]
    ratios, ticks = [r["ratio"] for r in reps], [r["run_tick"] for r in reps]
    return (f"Measured here ({data['scenario']}, {data['control_rate']:g} Hz, {data['duration']:g} s, "
            f"{len(reps)} repetitions, median, on a shared and loaded 2-core machine; gymnasium "
            f"{data['gymnasium']}): **env.step / run tick = {data['ratio_median']:.2f}x** (target ≤ "
            f"{data['target']:g}x); through `gymnasium.make` (its OrderEnforcing and PassiveEnvChecker wrappers) "
            f"{data['ratio_made_median']:.2f}x. Per repetition the ratio ranged {min(ratios):.2f}–{max(ratios):.2f}x "
            f"(a run tick {min(ticks):.0f}–{max(ticks):.0f} µs).")


def ray_speed(data: dict) -> str:
    runs = data["runs"]

    def rng(key: str, fmt: str) -> Callable[[str], str]:
        return lambda w: "–".join(format(f(r[key] for r in runs[w]), fmt) for f in (min, max))

    loads = [r[k] for w in runs for r in runs[w] for k in ("load_before", "load_after")]
    rows = [("steady-state cost per case (s, median: a slot's time between two cases not spent running one)",
             lambda w: f"**{data['steady_overhead_per_case_s'][w]:.3f}**"),
            (f"wall time of the {data['cases']} cases (s, range)", rng("wall_s", ".0f")),
            ("cases per second (median)", lambda w: f"{data['cases_per_s'][w]:.2f}"),
            ("a case's own run time in the workers (s, range of the runs' means)", rng("mean_case_wall_s", ".1f")),
            ("start (driver, upload, workers, imports) to the first result (s, range)", rng("first_result_s", ".0f"))]
    lines = [f"| {len(runs['pool'])} runs each | pool (`--jobs {data['pool_jobs']}`) | Ray ({data['ray_nodes']}) |",
             "|---|---|---|"] + [f"| {label} | {f('pool')} | {f('ray')} |" for label, f in rows]
    more = (data["steady_overhead_per_case_s"]["ray"] - data["steady_overhead_per_case_s"]["pool"]) * 1e3
    lines += ["", f"Ray's steady-state cost: {more:+.0f} ms per case, **{data['ray_steady_overhead_pct_of_case']:g} % "
              f"of a default case** ({data['mean_case_wall_s']:.1f} s at that load; the issue's limit is 10 %); load "
              f"average {min(loads):.0f}–{max(loads):.0f}; metrics identical in all "
              f"{sum(len(v) for v in runs.values())} runs: {'yes' if data['metrics_identical'] else '**no**'}."]
    return "\n".join(lines)


#: The envelope rows the headline shows: (dimension, value as envelope.json writes it, label).
_HEADLINE_ROWS = (("sensor", "nrs-6050-d80", "nrs-6050-d80 (the paper's sensor)"),
                  ("sensor", "robotiq-ft300", "robotiq-ft300"), ("sensor", "ur-e-builtin", "ur-e-builtin"),
                  ("robot", "ur5e", "robot ur5e (servoJ latency)"), ("k_e", "80000 N/m", "k_e 8e4 N/m"),
                  ("speed", "20 mm/s", "20 mm/s approach"), ("scenario", "stepped", "stepped surface"))


def robustness_headline(data: dict) -> str:
    env = data["envelope"]
    ctrls = [c for c in data["grid"]["controllers"] if c in env]  # the grid's order

    def rate(x: dict) -> str:
        return f"{x['rate']:.1%}".replace("%", " %")

    lines = ["| | " + " | ".join(ctrls) + " |", "|---|" + "---|" * len(ctrls),
             "| all (runs) | " + " | ".join(f"{rate(env[c]['all'])} ({env[c]['all']['n']})" for c in ctrls) + " |",
             "| first cause: peak over 1.5 f_d / overshoot over 2 % | "
             + " | ".join(f"{env[c]['all']['causes']['peak']} / {env[c]['all']['causes']['overshoot']}" for c in ctrls)
             + " |",
             "| first cause: contact lost / no contact / unstable / error | "
             + " | ".join(" / ".join(str(env[c]["all"]["causes"][k]) for k in ("contact_lost", "no_contact", "unstable",
                                                                                "error")) for c in ctrls) + " |"]
    for dim, value, label in _HEADLINE_ROWS:
        if all(value in env[c]["by"].get(dim, {}) for c in ctrls):
            lines.append(f"| {label} | " + " | ".join(rate(env[c]["by"][dim][value]) for c in ctrls) + " |")
    return "\n".join(lines)


def _run_meta(m: dict) -> str:
    jobs = f"`--jobs {m['jobs']}`" + (f", Ray {m['ray']}" if m.get("ray") else "")
    return f"{m['wall_time_s']:.0f} s wall ({m['wall_time_s'] / 60:.1f} min) with {jobs}" + (
        " (**interrupted**)" if m.get("interrupted") else "")


def robustness_run(data: dict) -> str:
    m = data["meta"]
    done = (f"{m['n_run_now']} runs run now and {m['n_resumed']} resumed ({m['n_cases']} in all)"
            if m.get("n_resumed") else f"{m['n_cases']} runs")
    return f"The run behind these files (`envelope.json`'s meta): {done}, {_run_meta(m)}."


def noise_lag_run(data: dict) -> str:
    g, m = data["grid"], data["meta"]
    dims = " × ".join([f"{len(g['controllers'])} controllers", f"{len(g['scenarios'])} scenarios",
                       f"{len(g['sensors'])} noise σ", f"{len(g['lags'])} lags", f"{len(g['seeds'])} seeds"])
    done = f"{m['n_cases']} runs" + (f" ({m['n_resumed']} resumed)" if m.get("n_resumed") else "")
    return f"The run (`benchmarks/noise-lag/envelope.json`'s meta): {done} ({dims}), {_run_meta(m)}."


def false_triggers(data: dict) -> str:
    hold, hours = data["today"]["hold_ticks"], data["free_space_s"] / 3600
    lines = ["| sensor | threshold | filtered σ | largest free-space f_meas (margin) | false triggers / h |"
             " delay median / max |", "|---|---|---|---|---|---|"]
    for name, s in data["sensors"].items():
        t = next(x for x in s["settings"] if x["factor"] == 1.0 and x["hold"] == hold)
        ms = [_n(None if t[k] is None else t[k] * 1e3, ".0f") for k in ("delay_median", "delay_max")]
        lines.append(f"| {name} | {s['threshold_today_n']:.2f} N | {s['filtered_noise_std_n']:.3f} N | "
                     f"{s['largest_free_space_f_meas_n']:.2f} N ({s['margin_n']:+.2f} N, "
                     f"{s['margin_sigmas']:+.1f} σ) | {t['false_triggers'] / hours:g} | {ms[0]} / {ms[1]} ms |")
    return "\n".join(lines) + (f"\n\nToday's detector: {hold}-tick hold at 1x `runner.contact_threshold(scn)`; "
                               f"{data['free_space_s'] / 3600:g} h of free space per profile ({data['episodes']} "
                               f"episodes of {data['episode_s']:g} s: the zeroing hold, then "
                               f"{data['free_space_approach_s']:g} s of approach), {data['wall_s']:.0f} s wall.")


def noise_lag_must_hold(data: dict) -> str:
    pairs = [k.split("/", 1) for k in data]
    ctrls = _in_order((c for c, _ in pairs), DEFAULT_CONTROLLERS)
    surfaces = _in_order((s for _, s in pairs), DEFAULT_SURFACES)

    def cell(r: dict | None) -> str:
        if r is None:
            return "–"
        checks = (("peak_over", "over 1.5 f_d"), ("contact_lost", "lost contact"), ("unstable", "unstable"))
        bad = [f"{r[k]}/{r['runs']} {what}" for k, what in checks if r[k]]
        return (", ".join(bad) or "pass") + f" (≤ {r['max_peak_n']:.1f} N; lag ≤ {r['max_lag_mm']:.1f} mm)"

    lines = ["| controller | " + " | ".join(surfaces) + " |", "|---|" + "---|" * len(surfaces)]
    lines += [f"| {c} | " + " | ".join(cell(data.get(f"{c}/{s}")) for s in surfaces) + " |" for c in ctrls]
    return "\n".join(lines)


def leaderboard_tables(data: dict) -> str:
    """The committed leaderboard's tables, as `cfpc-bench leaderboard` writes leaderboard.md."""
    from cfpc_mj.experiments.leaderboard import markdown

    return markdown(data).rstrip("\n")


def leaderboard_summary(data: dict) -> str:
    """README's "who wins where": per world who ranks first and on what, how many the data cannot separate
    from it on failures, the spread of failure rates, and what is not ranked."""
    def pct(iv: dict) -> str:
        return "n/a" if iv["mean"] is None else f"{iv['mean'] * 100:.0f} %"

    lines = []
    for w, t in data["worlds"].items():
        rows = t["rows"]
        top = [r for r in rows if r["rank"] == 1]
        names = ", ".join(f"**{r['controller']}**" for r in top)
        fails = [r["failure_rate"]["mean"] for r in rows if r["failure_rate"]["mean"] is not None]
        # the others whose failure-rate interval overlaps a leader's: the marginal rates do not order them
        overlap = [r["controller"] for r in rows if r not in top and r["failure_rate"]["lo"] is not None
                   and any(t0["failure_rate"]["hi"] is not None
                           and r["failure_rate"]["lo"] <= t0["failure_rate"]["hi"] for t0 in top)]
        causes: dict[str, int] = {}
        for c in t["cells"]:
            if c["failed"]:
                causes[c["cause"] or c["status"]] = causes.get(c["cause"] or c["status"], 0) + 1
        n_failed = sum(causes.values())
        cause, n_cause = max(causes.items(), key=lambda kv: kv[1]) if causes else ("none", 0)
        lead = top[0]
        lines.append(
            f"- **{w}** ({len(data['protocol']['test_split']['scenarios'][w])} scenarios x "
            f"{len(data['protocol']['test_split']['seeds'])} seeds, {len(rows)} controllers): rank 1 {names}: "
            f"{pct(lead['failure_rate'])} of its runs failed, overshoot {_n(lead['overshoot_pct']['mean'], '.2f')} %, "
            f"RMSE {_n(lead['rmse']['mean'], '.2f')} N. Failure rates range {min(fails) * 100:.0f}-"
            f"{max(fails) * 100:.0f} %; most failed runs fail on {cause} ({n_cause} of {n_failed}). The "
            f"failure-rate intervals of {len(overlap)} others overlap the leader's: the ranks compare paired "
            "differences on the same runs, and tie what those do not separate.")
    if data.get("refused"):
        lines.append("- Not ranked: " + "; ".join(f"{k} ({v})" for k, v in data["refused"].items()) + ".")
    return "\n".join(lines)


TABLES: dict[str, tuple[str, str, Callable[[dict], str]]] = {
    "leaderboard-tables": ("docs/leaderboard.md", "benchmarks/leaderboard/leaderboard.json", leaderboard_tables),
    "leaderboard-summary": ("README.md", "benchmarks/leaderboard/leaderboard.json", leaderboard_summary),
    "force-mode-validation": ("docs/ur-force-mode.md", "benchmarks/force_mode_fit.json", force_mode_validation),
    "force-mode-tuning": ("docs/ur-force-mode.md", "benchmarks/ur_force_mode_tuning.json", force_mode_tuning),
    "force-mode-predictions": ("docs/ur-force-mode.md", "benchmarks/force_mode_predictions.json",
                               force_mode_predictions),
    "results-table": ("README.md", "benchmarks/baseline.json", results_table),
    "results-full": ("docs/results.md", "benchmarks/baseline.json", results_full),
    "speed-table": ("docs/speed.md", "benchmarks/speed.json", speed_table),
    "speed-targets": ("docs/speed.md", "benchmarks/speed.json", speed_targets),
    "speed-ceiling": ("docs/speed.md", "benchmarks/speed.json", speed_ceiling),
    "speed-matrix": ("docs/speed.md", "benchmarks/baseline.json", speed_matrix),
    "speed-vs": ("docs/speed.md", "benchmarks/speed_vs.json", speed_vs),
    "world-profiles": ("docs/world-profiles.md", "benchmarks/baseline.json", world_profiles),
    "world-profiles-summary": ("docs/world-profiles.md", "benchmarks/baseline.json", world_profiles_summary),
    "surfaces-controllers": ("docs/surfaces.md", "benchmarks/baseline.json", surfaces_controllers),
    "facets-blade": ("docs/surfaces.md", "benchmarks/facets.json", facets_blade),
    "facets-casting": ("docs/surfaces.md", "benchmarks/facets.json", facets_casting),
    "gym-speed": ("docs/gym.md", "benchmarks/gym_speed.json", gym_speed),
    "ray-speed": ("docs/ray.md", "benchmarks/ray_speed.json", ray_speed),
    "robustness-headline": ("docs/robustness.md", "benchmarks/robustness/envelope.json", robustness_headline),
    "robustness-run": ("docs/robustness.md", "benchmarks/robustness/envelope.json", robustness_run),
    "false-triggers": ("docs/robustness.md", "benchmarks/false_triggers.json", false_triggers),
    "noise-lag-must-hold": ("docs/robustness.md", "benchmarks/noise-lag/must-hold.json", noise_lag_must_hold),
    "noise-lag-run": ("docs/robustness.md", "benchmarks/noise-lag/envelope.json", noise_lag_run),
}


def render(page_text: str, name: str, table: str) -> str:
    pat = re.compile(rf"(<!-- {re.escape(name)}:start -->\n)(?:.*?\n)?(<!-- {re.escape(name)}:end -->)", re.S)
    if not pat.search(page_text):
        raise SystemExit(f"write_tables: no <!-- {name}:start/end --> markers in its page")
    return pat.sub(lambda m: m[1] + table + "\n" + m[2], page_text)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="only check; exit 1 when a table is stale")
    a = ap.parse_args()
    stale = []
    for name, (page, data, fn) in TABLES.items():
        path = ROOT / page
        text = path.read_text()
        new = render(text, name, fn(json.loads((ROOT / data).read_text())))
        if new != text:
            stale.append(f"{name} in {page} (from {data})")
            if not a.check:
                path.write_text(new)
    if a.check and stale:
        print("stale tables (run python benchmarks/write_tables.py): " + "; ".join(stale), file=sys.stderr)
        return 1
    print("tables " + ("up to date" if not stale else "rewritten: " + "; ".join(stale)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
