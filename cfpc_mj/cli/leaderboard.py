"""`cfpc-bench tune` and `cfpc-bench leaderboard`: the fair protocol of issue 22 on the command line."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.markup import escape

from cfpc_mj.cli.console import console, err_console, fail


def tune(
    controller: str = typer.Argument(..., help="controller spec: a name, module:Name or file.py:Name"),
    budget: int = typer.Option(16, help="parameter sets tried (the defaults first), each on every tuning run"),
    splits: Path | None = typer.Option(None, help="protocol file (default: the checkout's benchmarks/splits.yaml)"),
    range_: list[str] | None = typer.Option(None, "--range", help="search range key=low:high (repeat)"),
    param: list[str] | None = typer.Option(None, "--param", "-p", help="fixed parameter key=value (repeat)"),
    seed: int = typer.Option(0, help="seed of the random search"),
    jobs: int = typer.Option(2, help="worker processes"),
    out: Path = typer.Option(Path("runs/tune"), help="folder for tuning.json and params.yaml"),
) -> None:
    """Tune a controller on the protocol's tuning split (a seeded random search of --budget parameter sets);
    the record says what it saw, and `leaderboard --tuned OUT` uses its best parameters."""
    from cfpc_mj.api import ControllerError
    from cfpc_mj.controllers.registry import parse_param_args
    from cfpc_mj.experiments.splits import SplitsError, load_splits
    from cfpc_mj.experiments.tuning import TuningError, parse_ranges
    from cfpc_mj.experiments.tuning import tune as run_tune
    from cfpc_mj.outputs import OutputError, hold_out_dir

    if jobs < 1:
        fail(f"--jobs must be >= 1, got {jobs}")
    try:
        split = load_splits(splits)
        ranges = parse_ranges(range_)
        fixed = parse_param_args(param)
    except (SplitsError, TuningError, ControllerError) as exc:
        fail(str(exc))
    try:
        lock = hold_out_dir(out)
    except OutputError as exc:
        fail(str(exc))
    try:
        n = budget * len(split.tuning_scenarios) * len(split.tuning_seeds)
        err_console.print(f"tuning {controller}: {budget} parameter sets x {len(split.tuning_scenarios)} "
                          f"scenario(s) x {len(split.tuning_seeds)} seeds = {n} runs on {jobs} worker(s)")
        try:
            rec = run_tune(controller, split, budget, out, jobs=jobs, seed=seed, ranges=ranges, params=fixed)
        except (TuningError, ControllerError) as exc:
            fail(str(exc))
    finally:
        lock.release()
    best = rec["candidates"][rec["best"]["candidate"]]
    console.print(f"best: candidate {best['candidate']} {best['params']} - {best['failed']}/{best['runs']} runs "
                  f"failed, overshoot {best['overshoot_pct']} %, settling {best['settling_time']} s")
    console.print(f"wrote {out / 'tuning.json'} and {out / 'params.yaml'}")


def leaderboard(
    controller: list[str] | None = typer.Option(None, "--controller", "-c",
                                                help="a candidate to place beside the built-ins (repeat)"),
    tuned: list[Path] | None = typer.Option(None, help="a tuning folder (or tuning.json) for the candidate of the "
                                                       "same position: its best parameters and its record"),
    tune_budget: int = typer.Option(0, "--tune", help="tune each candidate without --tuned first (`cfpc-bench "
                                                      "tune` with this budget, into OUT/tune-NAME); 0: its defaults"),
    only: bool = typer.Option(False, "--only", help="run the candidates only (no built-ins)"),
    splits: Path | None = typer.Option(None, help="protocol file (default: the checkout's benchmarks/splits.yaml)"),
    jobs: int = typer.Option(2, help="worker processes"),
    resume: bool = typer.Option(False, help="keep results.jsonl and run only what is missing"),
    recordings: bool = typer.Option(False, help="write a Rerun recording of seed 0 of every cell (rrd/)"),
    out: Path = typer.Option(Path("runs/leaderboard"), help="folder for the leaderboard"),
) -> None:
    """Run every controller on the protocol's test split and rank them with 95 % intervals; writes
    leaderboard.json, leaderboard.md and index.html (open it from the file system)."""
    from cfpc_mj.api import ControllerError
    from cfpc_mj.experiments.bench import ResumeError
    from cfpc_mj.experiments.leaderboard import Entrant, check_entrants, default_entrants, run_leaderboard
    from cfpc_mj.experiments.splits import SplitsError, load_splits
    from cfpc_mj.experiments.tuning import TuningError, load_record
    from cfpc_mj.outputs import OutputError, hold_out_dir

    if jobs < 1:
        fail(f"--jobs must be >= 1, got {jobs}")
    cands, tuned = list(controller or []), list(tuned or [])
    if len(tuned) > len(cands):
        fail(f"--tuned given {len(tuned)} times for {len(cands)} --controller(s)")
    try:
        split = load_splits(splits)
        entrants = [] if only else default_entrants()
        for i, spec in enumerate(cands):
            rec = load_record(tuned[i]) if i < len(tuned) else {}
            if rec and rec.get("controller") not in (None, spec):
                raise TuningError(f"--tuned {tuned[i]} was written for {rec['controller']!r}, not {spec!r}")
            entrants.append(Entrant(spec, dict(rec.get("best", {}).get("params", {})) if rec else {}, rec, True))
    except (SplitsError, TuningError) as exc:
        fail(str(exc))
    if not entrants:
        fail("no controller to run (--only without --controller)")
    if tune_budget < 0:
        fail(f"--tune must be >= 0, got {tune_budget}")

    try:
        check_entrants(entrants, split)
    except ControllerError as exc:
        fail(str(exc))
    for e in entrants:
        if e.candidate and e.refused:  # a user's controller tuned on what it is to be tested on: refused
            fail(f"--controller {e.spec} is refused: {e.refused} (tune it on the tuning split: cfpc-bench tune)")
    try:
        lock = hold_out_dir(out)
    except OutputError as exc:
        fail(str(exc))
    try:
        if tune_budget:  # inside the lock: the tuning folders are this command's too
            from cfpc_mj.experiments.leaderboard import tune_candidates

            try:
                tune_candidates([e for e in entrants if e.candidate and not e.record], split, tune_budget, out, jobs)
            except (TuningError, ControllerError) as exc:
                fail(str(exc))
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(TextColumn("[bold]leaderboard"), BarColumn(), TextColumn("{task.completed}/{task.total}"),
                      TimeElapsedColumn(), console=err_console, transient=True) as bar:
            task = bar.add_task("runs", total=0)
            data = run_leaderboard(entrants, split, out, jobs=jobs, resume=resume, recordings=recordings,
                                   on_start=lambda todo, done: bar.update(task, total=todo),
                                   on_result=lambda r: bar.advance(task))
    except (ControllerError, ResumeError) as exc:
        fail(str(exc))
    except KeyboardInterrupt:
        err_console.print(f"interrupted: finished runs are in {out / 'results.jsonl'}; rerun with --resume")
        raise typer.Exit(130) from None
    finally:
        lock.release()
    for name, why in data.get("refused", {}).items():
        err_console.print(f"[yellow]not ranked:[/] {escape(name)}: {escape(why)}")
    for w, t in data["worlds"].items():
        top = [r["controller"] for r in t["rows"] if r["rank"] == 1]
        console.print(f"{w}: rank 1 = {', '.join(top)}")
    console.print(f"wrote {out / 'leaderboard.json'}, leaderboard.md and index.html "
                  f"({data['n_runs']} runs, {data['n_resumed']} resumed, {data['wall_time_s']:.0f} s)")


def register(app: typer.Typer) -> None:
    """Add `tune` and `leaderboard` to the cfpc-bench app."""
    app.command("tune")(tune)
    app.command("leaderboard")(leaderboard)


__all__ = ["leaderboard", "register", "tune"]
