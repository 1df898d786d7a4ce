"""The bench, sweep and compare commands' console side: progress, the summary table, errors, exit codes
(the matrix itself: cfpc_mj.experiments.bench)."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from cfpc_mj.analysis.gate import GateError, Tolerance, compare, default_rules_path, load_rules
from cfpc_mj.experiments.bench import (
    DEFAULT_CONTROLLERS,
    DEFAULT_PROFILES,
    DEFAULT_SEEDS,
    DEFAULT_SURFACES,
    RayUnavailable,
    ResumeError,
    bench,
    check_cases,
    fmt_cell,
    matrix,
    require_ray,
    resumable,
)
from cfpc_mj.experiments.case import Case, CaseResult
from cfpc_mj.experiments.store import ResultStore


def progress_run(cases: Sequence[Case], run: Callable[[Callable[[CaseResult], None]], dict],
                  done: int = 0) -> dict:
    """run(on_result) under a progress bar of len(cases) + done cases, done of them finished before."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(TextColumn("[bold]bench"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("{task.description}")) as prog:
        task = prog.add_task("", total=len(cases) + done, completed=done)

        def on_result(r: CaseResult) -> None:
            tag = "" if r.status == "ok" else f" [red]{r.status}[/red]"
            prog.update(task, advance=1, description=f"{r.case.key} {r.wall_time:.1f}s{tag}")

        return run(on_result)


def print_summary(summary: dict[str, Any], out: Path) -> None:
    from rich.table import Table

    con = console()
    table = Table(title=f"benchmark ({summary['meta'].get('n_cases')} cases, "
                        f"{summary['meta'].get('wall_time_s')} s wall, jobs={summary['meta'].get('jobs')})")
    for col in ("cell", "ok/n", "overshoot N", "overshoot %", "settling s", "rmse N"):
        table.add_column(col, no_wrap=True)
    for key, c in summary["cells"].items():
        m = c["metrics"]
        table.add_row(key, f"{c['n_ok']}/{c['n']}", fmt_cell(m["overshoot_n"]), fmt_cell(m["overshoot_pct"]),
                      fmt_cell(m["settling_time"]), fmt_cell(m["rmse"]))
    con.print(table)
    for key, c in summary["cells"].items():
        for f in c["failed"]:
            con.print(f"[red]{key} seed {f['seed']}: {f['status']}: {f['reason']}[/red]")
    con.print(f"wrote {out}/summary.json, summary.md, comparison.png, results.jsonl")


def print_error(msg: str) -> int:
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True, soft_wrap=True).print(f"[bold red]error:[/] {escape(msg)}")
    return 2


def run_and_report(cases: Sequence[Case], out: Path, jobs: int, ray: str | None, resume: bool = False) -> int:
    """Check every case's inputs, run them with a progress bar, print the summary. Exit code: 0 all
    ok, 1 some failed, 2 bad input (scenario, controller, parameter, a results.jsonl --resume cannot
    continue) or no Ray, 130 interrupted (Ctrl-C / SIGTERM: the finished cases are kept in
    results.jsonl, summary.json says interrupted, --resume runs the rest)."""
    from cfpc_mj.api import ControllerError
    from cfpc_mj.experiments.pool import interrupt_on_sigterm
    from cfpc_mj.scene.scenario import ScenarioError

    if not cases:
        return print_error("nothing to run (the matrix is empty: check --seeds and the lists given)")
    if jobs < 1:
        return print_error(f"--jobs must be >= 1, got {jobs}")
    n_before = 0
    try:
        require_ray(ray)
        check_cases(cases)
        if resume:
            n_before = len(resumable(ResultStore(out), cases)[1])
    except (RayUnavailable, ScenarioError, ControllerError, ValueError) as exc:
        return print_error(str(exc))
    from cfpc_mj.outputs import OutputError, hold_out_dir

    try:  # the folder is this command's while it runs: a second command into it is refused, not mixed in
        lock = hold_out_dir(out)
    except OutputError as exc:
        return print_error(str(exc))
    try:
        con = console()
        if resume:
            con.print(f"resume: {n_before} of {len(cases)} cases already in {out / 'results.jsonl'}")
        todo = len(cases) - n_before
        try:
            with interrupt_on_sigterm():
                summary = progress_run(cases[:todo], lambda cb: bench(cases, out, jobs=jobs, ray=ray, on_result=cb,
                                                                       resume=resume), done=n_before)
        except ResumeError as exc:
            return print_error(str(exc))
        except KeyboardInterrupt:
            meta = {}
            try:
                meta = json.loads((out / "summary.json").read_text())["meta"]
            except (OSError, ValueError, KeyError):
                pass
            con.print(f"[yellow]interrupted: {meta.get('n_done', '?')} of {len(cases)} cases finished, kept in "
                      f"{out / 'results.jsonl'} (summary.json marked interrupted); --resume runs the rest[/yellow]")
            return 130
        if summary["meta"].get("previous_results"):
            con.print(f"the previous results.jsonl of {out} is kept as {summary['meta']['previous_results']}")
        print_summary(summary, out)
        return 0 if summary["meta"]["n_failed"] == 0 else 1
    finally:
        lock.release()


def bench_main(surfaces: Sequence[str] | None = None, controllers: Sequence[str] | None = None,
               profiles: Sequence[str] | None = None, seeds: int = DEFAULT_SEEDS, jobs: int = 2,
               out: str | Path = "runs/bench", ray: str | None = None,
               duration: float | None = None, params: dict[str, Any] | None = None,
               controller_config: str | None = None, resume: bool = False) -> int:
    """`cfpc-bench bench`: run the matrix with a progress bar and print the summary table. Returns an
    exit code: 0 when every case ran ok, 1 when some failed (the summary is written either way), 2
    for bad input or --ray without Ray, 130 when interrupted. resume: continue OUT/results.jsonl."""
    try:
        cases = matrix(surfaces or DEFAULT_SURFACES, profiles or DEFAULT_PROFILES,
                       controllers or DEFAULT_CONTROLLERS, seeds, duration, params=params,
                       controller_config=controller_config)
    except ValueError as exc:
        return print_error(str(exc))
    return run_and_report(cases, Path(out), jobs, ray, resume)


def sweep_main(param: str, values: Sequence[float], surfaces: Sequence[str] | None = None,
               controllers: Sequence[str] | None = None, profiles: Sequence[str] | None = None,
               seeds: int = 1, jobs: int = 2, out: str | Path = "runs/sweep", ray: str | None = None,
               duration: float | None = None, params: dict[str, Any] | None = None,
               controller_config: str | None = None, resume: bool = False) -> int:
    """`cfpc-bench sweep PARAM VALUES...`: like bench_main over one swept parameter (a scenario field
    of SCENARIO_PARAMS, or a parameter of every swept controller, checked before anything runs)."""
    if any(not math.isfinite(v) for v in values):
        return print_error(f"sweep values must be finite numbers, got {list(values)}")
    try:
        cases = matrix(surfaces or ("plane",), profiles or ("constant",), controllers or DEFAULT_CONTROLLERS,
                       seeds, duration, param, values, params=params, controller_config=controller_config)
    except ValueError as exc:
        return print_error(str(exc))
    return run_and_report(cases, Path(out), jobs, ray, resume)


def compare_main(baseline: str | Path, new: str | Path, tolerance: float | None = None,
                 rules: str | Path | None = None) -> int:
    """`cfpc-bench compare BASELINE NEW [--tolerance REL] [--rules FILE]`: print the side-by-side
    table, the failures and every rule with its verdict (PASS / FAIL, cells checked); returns 0 (pass),
    1 (regression, missing cell, a rule broken or matching no cell), 2 (an unreadable summary or rules
    file). Rules: FILE, else benchmarks/gate.yaml of the checkout."""
    from rich.markup import escape
    from rich.table import Table

    con = console()
    if tolerance is not None and not (tolerance >= 0 and math.isfinite(tolerance)):
        return print_error(f"--tolerance must be a number >= 0, got {tolerance}")
    try:
        rules_path = Path(rules) if rules is not None else default_rules_path()
        tol = load_rules(rules_path, tolerance) if rules_path else Tolerance(rel=0.10 if tolerance is None
                                                                             else tolerance)
        ok, rows, msgs = compare(baseline, new, tol)
    except GateError as exc:
        return print_error(str(exc))
    table = Table(title=f"compare {baseline} -> {new} (limit = old x {1 + tol.rel:g} + floor; rules: "
                        f"{rules_path or 'none'})")
    for col in ("cell", "metric", "baseline", "new", "limit", "status"):
        table.add_column(col, no_wrap=True)
    colour = {"ok": "green", "improved": "cyan", "regressed": "red", "missing": "red"}
    for r in rows:
        table.add_row(r["cell"], r["metric"], _f3(r["old"]), _f3(r["new"]), _f3(r["limit"]),
                      f"[{colour[r['status']]}]{r['status']}[/]")
    con.print(table)
    for m in msgs:  # the failures, notes, then every rule with its verdict
        con.print(f"[red]{escape(m)}[/red]" if m.startswith("FAIL") else f"[green]{escape(m)}[/green]"
                  if m.startswith("PASS") else escape(m))
    con.print("[green]PASS[/green]" if ok else "[red]FAIL[/red]")
    return 0 if ok else 1


def console():
    """A rich console; 140 columns when not a terminal (CI logs) so cell names are not cut."""
    from rich.console import Console

    con = Console()
    return con if con.is_terminal else Console(width=140)


def _f3(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.3f}"
