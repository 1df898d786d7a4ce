"""The robustness command's console side: check the grid, progress, the envelope's summary, exit codes
(the grid itself: cfpc_mj.experiments.robustness)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

from cfpc_mj.cli.bench import console, print_error, progress_run
from cfpc_mj.experiments.robustness import Grid, GridError, check_grid, parse_axes, rate_cell, read_records, run_grid


def robustness_main(grid: Grid, out: str | Path = "runs/robustness", jobs: int = 2, ray: str | None = None,
                    resume: bool = False, axes: Sequence[str] | None = None) -> int:
    """The robustness maps into `out`, holding the folder while it runs (see `_robustness_main`): a second
    command into a folder a live one holds exits 2 naming the holder; a dead holder's lock is taken."""
    from cfpc_mj.outputs import OutputError, hold_out_dir

    try:
        lock = hold_out_dir(out)
    except OutputError as exc:
        return print_error(str(exc))
    try:
        return run_robustness_command(grid=grid, out=out, jobs=jobs, ray=ray, resume=resume, axes=axes)
    finally:
        lock.release()


def run_robustness_command(grid: Grid, out: str | Path = "runs/robustness", jobs: int = 2, ray: str | None = None,
                    resume: bool = False, axes: Sequence[str] | None = None) -> int:
    """`cfpc-bench robustness`: check the grid, run it with a progress bar, write the maps. Exit code:
    0 when the grid completed (failures are what it measures), 2 for bad input (one line), 130 on
    Ctrl-C or SIGTERM (results.jsonl and the envelope of the finished cases are kept)."""
    from cfpc_mj.api import ControllerError
    from cfpc_mj.experiments.bench import RayUnavailable, require_ray
    from cfpc_mj.scene.scenario import ScenarioError

    out = Path(out)
    if jobs < 1:
        return print_error(f"--jobs must be >= 1, got {jobs}")
    try:
        pairs = parse_axes(axes)
        require_ray(ray)
        check_grid(grid, pairs)
    except (GridError, RayUnavailable, ScenarioError, ControllerError, ValueError) as exc:
        return print_error(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    con = console()
    cases = grid.cases()
    if resume:
        done = {r["key"] for r in read_records(out / "results.jsonl")}
        cases = [c for c in cases if c.key not in done]
        con.print(f"resume: {grid.size - len(cases)} of {grid.size} runs already in {out / 'results.jsonl'}")
    t0 = time.perf_counter()
    from cfpc_mj.experiments.pool import interrupt_on_sigterm

    try:
        with interrupt_on_sigterm():
            env = progress_run(cases, lambda cb: run_grid(grid, out, jobs, ray, resume, pairs, on_result=cb),
                                done=grid.size - len(cases))
    except GridError as exc:
        return print_error(str(exc))
    except KeyboardInterrupt:
        con.print(f"[yellow]interrupted: the finished runs are in {out / 'results.jsonl'} and envelope.md; "
                  "--resume runs the rest and draws the maps[/yellow]")
        return 130
    wall = time.perf_counter() - t0
    for lab, e in env.items():
        a = e["all"]
        causes = ", ".join(f"{c} {k}" for c, k in a["causes"].items() if k)
        con.print(f"{lab}: {a['failed']}/{a['n']} runs failed ({rate_cell(a)}){': ' + causes if causes else ''}")
    con.print(f"{grid.size} runs ({len(cases)} this session) in {wall:.0f} s wall, jobs={jobs}; wrote {out}/"
              "envelope.md, envelope.json, failure-*.png, results.jsonl")
    return 0
