"""CLI pieces for the hardware path: `cfpc-bench emulate`, `cfpc-bench replay`, and the backend choice
of `cfpc-bench run --backend rtde --host IP`. `register(app)` adds the two commands to the typer app."""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from cfpc_mj.backends.base import BackendError
from cfpc_mj.cli.console import console, err_console, fail
from cfpc_mj.rtde.realtime import check_priority


def parse_version(text: str) -> tuple[int, int, int, int]:
    """'5.15.0.11' (1 to 4 dot-separated non-negative integers, missing parts 0) as a 4-tuple.
    Raises ValueError with a message naming --version."""
    parts = text.strip().split(".")
    if not 1 <= len(parts) <= 4 or not all(p.isdigit() for p in parts):
        raise ValueError(f"--version {text!r}: expected a controller version like 5.15.0.11 or 3.15.8 "
                         "(1 to 4 non-negative integers separated by dots)")
    nums = [int(p) for p in parts] + [0, 0, 0]
    return nums[0], nums[1], nums[2], nums[3]

BACKENDS = ("sim", "rtde")


def open_backend(kind: str, scn, host: str | None, dry_run: bool = False, wrench_source: str = "auto",
                 rt_priority: int | None = None):
    """None for the simulator (the runner builds its own SimBackend), an RTDEBackend for `rtde` (its control loop
    under SCHED_FIFO at `rt_priority` if given). Raises ValueError for bad options and BackendError (clear
    message, < 2 s) when the robot is not reachable."""
    if kind not in BACKENDS:
        raise ValueError(f"unknown backend {kind!r}; allowed: {', '.join(BACKENDS)}")
    if kind == "sim":
        if host or dry_run or rt_priority is not None:
            raise ValueError("--host, --dry-run and --rt-priority only apply to --backend rtde")
        return None
    if not host:
        raise ValueError("--backend rtde needs --host ROBOT_IP (127.0.0.1 for `cfpc-bench emulate`)")
    if rt_priority is not None:
        check_priority(rt_priority)
    if wrench_source not in ("auto", "ft_raw", "tcp_force"):
        raise ValueError(f"unknown wrench source {wrench_source!r}; allowed: auto, ft_raw, tcp_force")
    from cfpc_mj.backends.rtde import from_scenario

    # a dry run says on the console where the arm is and what a real run would do first (issue 25)
    echo = (lambda msg: err_console.print(f"[bold]{escape(msg)}[/]")) if dry_run else None
    backend = from_scenario(scn, host, dry_run=dry_run, wrench_source=wrench_source, echo=echo,
                            rt_priority=rt_priority)
    warn_if_time_shared(backend, rt_priority)
    return backend


def check_rt_priority_option(rt_priority: int | None, backend_kind: str | None = None) -> None:
    """Exit 2 (via `fail`) when --rt-priority is given with a backend other than rtde, or outside 1-99.
    `backend_kind` None: the command has no backend choice (`emulate`)."""
    if rt_priority is None:
        return
    if backend_kind is not None and backend_kind != "rtde":
        fail("--rt-priority applies to --backend rtde only")
    try:
        check_priority(rt_priority)
    except ValueError as exc:
        fail(str(exc))


def warn_if_time_shared(backend, rt_priority: int | None) -> None:
    """A console warning when --rt-priority was asked for and refused: the run goes on, time-shared."""
    if rt_priority is not None and backend.rt_priority is None:
        err_console.print(f"[yellow]warning:[/] {escape(backend.scheduling)}")


def emulate(
    host: str = typer.Option("127.0.0.1", help="loopback address to serve on (127.x.y.z)"),
    scenario: str = typer.Option("plane", help="scenario whose surface the simulated arm touches"),
    version: str = typer.Option("5.15.0.11", help="controller version to report (3.x = CB3, 125 Hz)"),
    lifetime: float | None = typer.Option(None, help="exit after this many s"),
    drop_after: float | None = typer.Option(None, help="fault: drop the link this many s after the first servoJ"),
    late_after: float | None = typer.Option(None, help="fault: stop streaming data at this time..."),
    late_gap: float = typer.Option(0.3, help="... for this many s"),
    spike_after: float | None = typer.Option(None, help="fault: add a force spike at this time"),
    spike_force: float = typer.Option(300.0, help="size of the spike (N)"),
    silent: bool = typer.Option(False, help="fault: accept connections and never answer"),
    world: Path | None = typer.Option(None, help="a hidden world file (robot, sensor, part stiffness) for the "
                                                 "simulated cell, e.g. to test `cfpc-bench identify`"),
    rt_priority: int | None = typer.Option(None, "--rt-priority",
                                           help="run the emulated control box under SCHED_FIFO at this priority "
                                                "(1-99; a real one is a computer of its own): keeps its clock on "
                                                "a busy machine"),
) -> None:
    """Serve a simulated UR on RTDE/dashboard/script ports (30004/29999/30003) for `run --backend rtde`."""
    from cfpc_mj.emulator.server import EmulatorConfig, Faults, serve

    try:
        parsed = parse_version(version)
    except ValueError as exc:
        fail(str(exc))
    check_rt_priority_option(rt_priority)
    for name, val, low in (("--lifetime", lifetime, "> 0"), ("--drop-after", drop_after, ">= 0"),
                           ("--late-after", late_after, ">= 0"), ("--late-gap", late_gap, "> 0"),
                           ("--spike-after", spike_after, ">= 0"), ("--spike-force", spike_force, ">= 0")):
        if val is None:
            continue
        if not math.isfinite(val) or val < 0 or (low == "> 0" and val == 0):
            fail(f"{name} must be a finite number {low} (s; N for --spike-force), got {val}")
    if scenario.endswith((".yaml", ".yml")) or "/" in scenario:
        pass  # a path: load_scenario below names it if it is wrong
    from cfpc_mj.scene.scenario import ScenarioError, apply_world, load_scenario

    try:
        scn = load_scenario(scenario)
    except ScenarioError as exc:
        fail(f"--scenario: {exc}")
    if world is not None:
        try:
            apply_world(scn, world)
        except ScenarioError as exc:
            fail(f"--world: {exc}")
    cfg = EmulatorConfig(host=host, version=parsed, scenario=scenario, lifetime=lifetime,
                         world=str(world) if world is not None else None, rt_priority=rt_priority,
                         faults=Faults(drop_after=drop_after, late_after=late_after, late_gap=late_gap,
                                       spike_after=spike_after, spike_force=spike_force, silent=silent))
    try:
        code = serve(cfg, echo=console.print)
    except ValueError as exc:
        fail(str(exc))
    raise typer.Exit(code)


def replay(
    trace: Path = typer.Argument(..., help="run folder (or trace.npz) written by `run`"),
    f_lim: float | None = typer.Option(None, help="weight regulator f_lim (N); default: as recorded"),
    lam: float | None = typer.Option(None, help="weight regulator lambda; default: as recorded"),
    bandwidth: float | None = typer.Option(None, help="Kalman filter bandwidth (Hz); default: as recorded"),
    meas_std: float | None = typer.Option(None, help="Kalman force measurement std (N); default: as recorded"),
    out: Path | None = typer.Option(None, help="write the replayed trace here"),
) -> None:
    """Re-run the estimator (and a CFPC trace's weight regulator) offline on a recorded wrench (tune on real data)."""
    from cfpc_mj.analysis import replay as rp
    from cfpc_mj.loop.trace import Trace, TraceError
    from cfpc_mj.outputs import OutputError, check_out_dir

    if not (trace.is_file() or (trace / "trace.npz").is_file()):
        fail(f"no trace.npz at {trace}")
    for name, val in (("--f-lim", f_lim), ("--lam", lam), ("--bandwidth", bandwidth), ("--meas-std", meas_std)):
        if val is not None and not (math.isfinite(val) and val > 0):
            fail(f"{name} must be a finite number > 0, got {val}")
    if out is not None:
        try:
            check_out_dir(out)
        except OutputError as exc:
            fail(str(exc))
    try:
        src = Trace.load(trace)
        _, _, kalman, _ = rp._recorded(src)
        params = rp.ReplayParams(f_lim=f_lim, lam=lam, kalman=rp.kalman_with(kalman, bandwidth, meas_std))
    except TraceError as exc:
        fail(str(exc))
    except (KeyError, ValueError, IndexError, TypeError) as exc:
        fail(f"{trace} cannot be replayed: it is not a complete trace of a cfpc-bench run ({type(exc).__name__}: "
             f"{exc})")
    try:
        new = rp.replay(src, params)
    except ValueError as exc:  # e.g. regulator options on a trace without a weight regulator
        fail(str(exc))
    except (KeyError, IndexError, TypeError) as exc:
        fail(f"{trace} cannot be replayed: it is not a complete trace of a cfpc-bench run ({type(exc).__name__}: "
             f"{exc})")
    if out is not None:
        new.save(out)
    summary = rp.compare(src, new)
    rep = new.meta["replay"]
    weights = (f"f_lim {rep['f_lim']:g} N, lam {rep['lam']:g}" if rep["weights"] == "recomputed"
               else f"weights as recorded: controller {src.meta.get('controller', {}).get('name', '?')!r} "
                    "has no weight regulator")
    table = Table(title=f"replay of {trace}  ({weights})")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for k, v in summary.items():
        table.add_row(k, f"{v:.4g}", escape(rp.COMPARE_UNITS.get(k, "")))
    console.print(table)
    if out is not None:
        console.print(f"wrote {out / 'trace.npz'}")


def register(app: typer.Typer) -> None:
    """Add `emulate` and `replay` to the cfpc-bench app."""
    app.command("emulate")(emulate)
    app.command("replay")(replay)


__all__ = ["BACKENDS", "BackendError", "emulate", "open_backend", "register", "replay"]
