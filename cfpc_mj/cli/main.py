"""The `cfpc-bench` command line (typer + rich)."""

from __future__ import annotations

import contextlib
import json
import math
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import typer
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from cfpc_mj.analysis.metrics import Metrics, compute_metrics
from cfpc_mj.api import ControllerError
from cfpc_mj.cli.bench import bench_main, compare_main, sweep_main
from cfpc_mj.cli.console import console, err_console, fail
from cfpc_mj.cli.identify import register as _register_identify
from cfpc_mj.cli.leaderboard import register as _register_leaderboard
from cfpc_mj.cli.rtde import check_rt_priority_option
from cfpc_mj.cli.rtde import register as _register_rtde_commands
from cfpc_mj.cli.validate import register as _register_validate
from cfpc_mj.experiments.bench import DEFAULT_CONTROLLERS, DEFAULT_PROFILES, DEFAULT_SURFACES, SCENARIO_PARAMS
from cfpc_mj.scene.scenario import ScenarioError, apply_world, builtin_names, load_scenario

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Benchmark CFPC vs HFPC force control on a simulated UR5e grinding cell.")

EXIT_UNSTABLE = 3
EXIT_DEGRADED = 4
#: The run completed but never did the task: it never touched the part, or touched too late for the
#: traverse to begin (metrics.json status `no-contact`).
EXIT_NO_CONTACT = 5
#: The robot protective-stopped (force mode: a non-compliant axis beyond its deviation limit); trace kept.
EXIT_PROTECTIVE_STOP = 6


@contextlib.contextmanager
def notice_if_slow(message: str, after_s: float = 1.5, echo: Callable[[str], None] | None = None) -> Iterator[None]:
    """Print `message` (dim, stderr) if the block is still running after `after_s` seconds: the first
    import after an install compiles the numerical kernels (numba, ~10 s), which must not look like a hang."""
    echo = echo or (lambda msg: err_console.print(escape(msg), style="dim", highlight=False))
    timer = threading.Timer(after_s, echo, args=(message,))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def empty_argument(argv: Sequence[str]) -> str | None:
    """The option given an empty value (`--out ""`, `--out=`), or 'an argument' for an empty positional
    one; None if every value is non-empty. An empty path would silently mean the current folder."""
    for i, arg in enumerate(argv):
        name, eq, value = arg.partition("=")
        if arg.startswith("--") and eq and not value:
            return name
        if arg == "":
            prev = argv[i - 1] if i > 0 else ""
            return prev if prev.startswith("-") and "=" not in prev else "an argument"
    return None


def _out_dir(out: Path, option: str = "--out") -> Path:
    """The output folder, created and checked writable before any work (exit 2 with one line if not)."""
    from cfpc_mj.outputs import OutputError, check_out_dir

    try:
        return check_out_dir(out, option)
    except OutputError as exc:
        fail(str(exc))


def _option_error(exc: Exception, options: dict[str, str]) -> str:
    """One line for a pydantic error raised by applying command-line options to a scenario: the
    option (from `options`, field path -> option name) and pydantic's reason, without its dump."""
    from pydantic import ValidationError

    if not isinstance(exc, ValidationError):
        return str(exc)
    parts = []
    for e in exc.errors():
        loc = ".".join(str(x) for x in e["loc"])
        opt = next((o for f, o in options.items() if loc.startswith(f)), None)
        if opt is None:  # a model-level check (e.g. timing's integer ratio): name every option given
            opt = " / ".join(options.values())
        parts.append(f"{opt}: {e['msg'].removeprefix('Value error, ')}")
    return "; ".join(parts)


def metrics_table(m: Metrics, title: str) -> Table:
    table = Table(title=title)
    table.add_column("metric")
    table.add_column("value", justify="right")
    table.add_column("unit")
    units = {"overshoot_n": "N", "overshoot_pct": "%", "overshoot_measured_n": "N",
             "overshoot_measured_pct": "%", "peak_force_n": "N", "settling_time": "s",
             "steady_state_error": "N", "rmse": "N", "max_abs_error": "N", "oscillation_pp": "N",
             "tangential_rmse": "mm", "tangential_max": "mm", "rmse_traverse": "N", "max_abs_error_traverse": "N",
             "f_desired_at_contact": "N", "t_first_contact": "s", "contact_losses": ""}
    for key, val in m.__dict__.items():
        if key == "force_source":
            continue
        if key in ("tangential_rmse", "tangential_max") and isinstance(val, float):
            val = val * 1000
        txt = "n/a" if val is None or (isinstance(val, float) and math.isnan(val)) else (
            f"{val:.3f}" if isinstance(val, float) else str(val))
        table.add_row(key, txt, units.get(key, ""))
    return table


def world_label(s) -> str:
    """Which world a scenario is in, from its robot and sensor profiles."""
    if s.robot.profile == "ideal" and s.sensor.profile in (None, "nrs-6050-d80"):
        return "idealised (paper)"
    return f"{s.robot.world} + {s.sensor.world}"


@app.command("list")
def list_scenarios(long: bool = typer.Option(False, "--long", "-l", help="each scenario's description too")) -> None:
    """Show the built-in scenarios (full names always; --long adds the descriptions, one per line)."""
    from rich import box

    scenarios = [(name, load_scenario(name)) for name in builtin_names()]
    table = Table(title="built-in scenarios", box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("name", no_wrap=True, min_width=max(len(n) for n, _ in scenarios))
    table.add_column("surface", no_wrap=True)
    table.add_column("world")
    for col in ("k_e (N/m)", "offset (mm)", "rate (Hz)"):
        table.add_column(col, justify="right")
    for name, s in scenarios:
        table.add_row(name, s.surface.kind, world_label(s), f"{s.surface.k_e:.0f}",
                      f"{s.surface.offset * 1000:+.1f}", f"{s.timing.control_rate:.0f}")
    console.print(table)
    if long:
        for name, s in scenarios:
            console.print(f"[bold]{name}[/bold]: {escape(s.description)}")
    else:
        console.print("descriptions: cfpc-bench list --long")


def _controller_spec(controller: str, param: list[str] | None, config: Path | None,
                     selection: str | None = None, force_law: str | None = None):
    """The ControllerSpec the options name; --selection / --force-law recombine a built-in's parts."""
    import dataclasses

    from cfpc_mj.controllers.force_position import ForcePositionParams, ablation_name, compose
    from cfpc_mj.controllers.registry import parse_param_args, resolve

    spec = resolve(controller, parse_param_args(param), config)
    if selection or force_law:
        if spec.params_type is not ForcePositionParams:
            raise ControllerError("--selection / --force-law apply to the built-in HFPC/CFPC controllers only")
        p = compose(spec.params(), selection=selection, force_law=force_law)
        spec = dataclasses.replace(spec, name=ablation_name(p), defaults=p, overrides={})
    return spec


@app.command("controllers")
def list_controllers(names: list[str] | None = typer.Argument(None, help="only these (default: every one)")) -> None:
    """List every controller (built-ins, registered, plug-ins), or the NAMES given, with its parameters,
    units and defaults."""
    from cfpc_mj.controllers.registry import registered, resolve

    known = registered()
    unknown = [n for n in names or [] if n not in known and ":" not in n]
    if unknown:
        fail(f"unknown controller {unknown[0]!r}; registered: {', '.join(known)} (or module:Name, file.py:Name)")
    chosen = {n: known.get(n) for n in names} if names else known
    for name, spec in chosen.items():
        try:
            spec = resolve(name)
        except ControllerError as exc:
            console.print(f"[red]{name}: {exc}[/red]")
            continue
        table = Table(title=f"{name}  ({spec.source})  {spec.description}", title_justify="left")
        for col in ("parameter", "type", "default", "unit and meaning"):
            table.add_column(col)
        for row in spec.describe_params():
            table.add_row(*(escape(c) for c in row))  # "[s]" is a unit here, not rich markup
        console.print(table)
    console.print("Any other controller: --controller package.module:Name or --controller path/to/file.py:Name "
                  "(docs/controllers.md, 'Bring your own controller').")


@app.command()
def run(
    scenario: str = typer.Argument(..., help="built-in scenario name or path to a YAML file"),
    controller: str = typer.Option("cfpc", "--controller", "-c",
                                   help="a name (cfpc-bench controllers), module:Name or file.py:Name"),
    param: list[str] | None = typer.Option(None, "--param", "-p",
                                           help="controller parameter key=value (repeat)"),
    controller_config: Path | None = typer.Option(None, "--controller-config",
                                                  help="YAML file of controller parameters"),
    profile: str | None = typer.Option(None, help="desired-force profile of the scenario (e.g. constant, "
                                                  "variable; default: its own)"),
    seed: int | None = typer.Option(None, help="sensor-noise seed, >= 0 (default: the scenario's)"),
    duration: float | None = typer.Option(None, "--duration",
                                          help="simulated (or robot) s to run, (0, 600] (default: the scenario's)"),
    out: Path = typer.Option(Path("runs/latest"), help="output folder for metrics.json and the trace"),
    selection: str | None = typer.Option(None, help="ablation: override selection (binary|weighted)"),
    force_law: str | None = typer.Option(None, help="ablation: override force law (impedance|adaptive)"),
    rate: float | None = typer.Option(None, help="control rate (Hz), e.g. 125 like the paper's UR5"),
    rerun: bool = typer.Option(False, "--rerun", help="stream to the Rerun viewer (spawns one or uses the one "
                               "on port 9876); without a display it saves to --rrd or OUT/run.rrd"),
    rrd: Path | None = typer.Option(None, "--rrd", help="save a Rerun recording to this .rrd file (no viewer)"),
    backend_kind: str = typer.Option("sim", "--backend", help="sim | rtde (a real UR, or `cfpc-bench emulate`)"),
    host: str | None = typer.Option(None, help="robot address for --backend rtde"),
    dry_run: bool = typer.Option(False, "--dry-run", help="rtde: connect and stream state, never move"),
    rt_priority: int | None = typer.Option(None, "--rt-priority",
                                           help="rtde: run the control loop under SCHED_FIFO at this priority "
                                                "(1-99, e.g. 80; needs root or an rtprio limit)"),
    world: Path | None = typer.Option(None, "--world", help="world file (cfpc-bench identify's world.yaml): its "
                                                          "robot, sensor and part stiffness replace the scenario's"),
) -> None:
    """Run one scenario with one controller; print metrics; write metrics.json and the trace.

    The output folder is checked (creatable, writable) and locked before anything runs: a second run
    into a folder a live run holds is refused. Every file is written to a temporary name and renamed
    into place."""
    from cfpc_mj.outputs import OutLock, OutputError

    try:
        scn = load_scenario(scenario)
        if world is not None:
            scn = apply_world(scn, world)
    except ScenarioError as exc:
        fail(str(exc))
    if seed is not None and seed < 0:
        fail(f"--seed must be an integer >= 0, got {seed}")
    check_rt_priority_option(rt_priority, backend_kind)
    for name, val in (("--rate", rate), ("--duration", duration)):
        if val is not None and not (math.isfinite(val) and val > 0):
            fail(f"{name} must be a finite number > 0, got {val}")
    if profile is not None and profile not in scn.profiles:
        fail(f"unknown profile {profile!r}; scenario {scn.name!r} has: {', '.join(scn.profiles)}")
    if selection not in (None, "binary", "weighted"):
        fail(f"unknown selection {selection!r}; allowed: binary, weighted")
    if force_law not in (None, "impedance", "adaptive"):
        fail(f"unknown force law {force_law!r}; allowed: impedance, adaptive")
    changes: dict = {}
    timing = scn.timing.model_dump()
    if seed is not None:
        changes["seed"] = seed
    if rate is not None:
        changes["timing"] = timing = {**timing, "control_rate": rate}
    if duration is not None:
        changes["timing"] = {**timing, "duration": duration}
    if changes:
        given = {f: o for f, o, v in (("seed", "--seed", seed), ("timing.control_rate", "--rate", rate),
                                      ("timing.duration", "--duration", duration)) if v is not None}
        try:
            scn = type(scn).model_validate({**scn.model_dump(), **changes})
        except ValueError as exc:  # pydantic's ValidationError: one line naming the option
            fail(f"invalid option for scenario {scn.name!r}: {_option_error(exc, given)}")
    out = _out_dir(out)
    lock = OutLock(out)
    try:
        lock.acquire()  # before the robot connects or anything runs
    except OutputError as exc:
        fail(str(exc))
    try:
        _run_locked(scn, controller, param, controller_config, selection, force_law, profile, out, rerun, rrd,
                    backend_kind, host, dry_run, rt_priority)
    finally:
        lock.release()


def _run_locked(scn, controller: str, param: list[str] | None, controller_config: Path | None,
                selection: str | None, force_law: str | None, profile: str | None, out: Path, rerun: bool,
                rrd: Path | None, backend_kind: str, host: str | None, dry_run: bool,
                rt_priority: int | None = None) -> None:
    """The body of `run` once its output folder is checked and locked."""
    from cfpc_mj.backends.base import BackendError

    if backend_kind == "rtde" and host:  # a wrong host or a silent listener: say so at once (< 2 s)
        from cfpc_mj.backends.rtde import RTDEParams, probe

        try:
            probe(host, RTDEParams(host=host).connect_timeout)
        except BackendError as exc:
            fail(str(exc))
    # ~1.5 s of imports (filterpy, scipy, pinocchio), after the probe; ~10 s the first time (numba)
    with notice_if_slow("loading the simulation (the first run after an install compiles its numerical "
                        "kernels: ~10 s, once)"):
        from cfpc_mj.loop.runner import run as run_loop

    try:
        spec = _controller_spec(controller, param, controller_config, selection, force_law)
        spec.build()  # fail on a bad controller before anything moves
    except ControllerError as exc:
        fail(str(exc))

    from cfpc_mj.cli.rtde import open_backend

    observers = []
    try:
        backend = open_backend(backend_kind, scn, host, dry_run, rt_priority=rt_priority)  # None for sim
    except (ValueError, BackendError) as exc:
        fail(str(exc))
    if rerun or rrd:
        from cfpc_mj.backends.sim import SimBackend
        from cfpc_mj.viz.rerun_log import RerunRecorder

        backend = backend or SimBackend(scn)
        model = getattr(backend, "model", None) or SimBackend(scn).model  # RTDE: draw the nominal cell
        if rrd is not None:
            _out_dir(rrd.parent, "--rrd")
        observers.append(RerunRecorder("spawn" if rerun else "save", rrd or out / "run.rrd", None, model))
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TimeElapsedColumn(), console=err_console, transient=True) as bar:
        task = bar.add_task(f"{scn.name} / {spec.name} / {profile or scn.default_profile}", total=1.0)
        result = run_loop(scn, spec, profile, backend=backend, observers=observers,
                          progress=lambda x: bar.update(task, completed=x))
    result.trace.save(out)
    metrics = compute_metrics(result.trace, result.status)
    metrics.save(out)
    console.print(metrics_table(metrics, f"{scn.name} / {spec.name} / {result.trace.meta['profile']}"
                                         f"  (force: {metrics.force_source} contact force, 20 ms average)"))
    console.print(f"wrote {out / 'metrics.json'} and {out / 'trace.npz'}  "
                  f"({result.wall_time:.1f} s wall, {result.trace.n} ticks)")
    for ob in observers:
        if ob.rrd_path:
            console.print(f"wrote {ob.rrd_path}  (open with: cfpc-bench view {ob.rrd_path})")
    if result.status != "ok":
        tb = result.trace.meta.get("traceback")
        if tb:  # a controller that raised: where, in its own code (also in meta.json)
            err_console.print(escape(tb.rstrip()), style="dim", highlight=False)
        err_console.print(f"[bold red]run stopped ({result.status}):[/] {escape(result.reason)}; "
                          f"the trace so far is saved in {escape(str(out))}")
        raise typer.Exit(EXIT_PROTECTIVE_STOP if result.status == "protective-stop" else EXIT_UNSTABLE)
    if metrics.status == "no-contact" and not dry_run:  # a dry run never moves: no contact is its purpose
        err_console.print(f"[bold yellow]run completed, status no-contact:[/] {escape(metrics.status_reason)}")
        raise typer.Exit(EXIT_NO_CONTACT)
    if metrics.status == "degraded":
        err_console.print(f"[bold yellow]run degraded:[/] {escape(metrics.status_reason)}")
        raise typer.Exit(EXIT_DEGRADED)


@app.command()
def show(run_dir: Path = typer.Argument(..., help="folder written by `run`")) -> None:
    """Print the metrics of a saved run."""
    import dataclasses

    path = run_dir / "metrics.json"
    if not path.is_file():
        fail(f"no metrics.json in {run_dir}")
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        fail(f"{path} is not readable JSON ({' '.join(str(exc).split())}); rerun `cfpc-bench run` to rewrite it")
    names = {f.name for f in dataclasses.fields(Metrics)}
    required = {f.name for f in dataclasses.fields(Metrics) if f.default is dataclasses.MISSING}
    if not isinstance(raw, dict) or not required <= set(raw):
        missing = sorted(required - set(raw)) if isinstance(raw, dict) else []
        fail(f"{path} is not a metrics.json written by `cfpc-bench run` ("
             + (f"missing {', '.join(missing[:4])}" if missing else "not a JSON object") + ")")
    m = Metrics(**{k: v for k, v in raw.items() if k in names})
    if m.status != "ok":
        console.print(f"status: {m.status} {m.status_reason}")
    console.print(metrics_table(m, str(run_dir)))


@app.command()
def view(file: Path = typer.Argument(..., help="a .rrd recording")) -> None:
    """Open a saved Rerun recording (headless: print what it holds)."""
    from cfpc_mj.viz.rerun_log import view_rrd

    if file.is_dir() and (file / "run.rrd").is_file():
        file = file / "run.rrd"  # a run's folder: its recording
    if not file.is_file():
        hint = (f"{file} is a run folder without a recording: record one with `cfpc-bench run ... --rrd FILE` "
                "(or --rerun)" if file.is_dir() else f"no such recording: {file}")
        fail(hint)
    try:
        code = view_rrd(file)
    except (RuntimeError, OSError, ValueError) as exc:
        fail(f"{file} is not a readable Rerun recording (.rrd): {' '.join(str(exc).split())}")
    raise typer.Exit(code)


@app.command()
def plot(
    run_dirs: list[Path] = typer.Argument(..., help="run folders (trace.npz + meta.json)"),
    out: Path | None = typer.Option(None, "--out", "-o", help="folder for the PNGs [RUN_DIR/figures]"),
) -> None:
    """Write paper-style figures (force HFPC/CFPC, position, weights), overlaying the runs."""
    from cfpc_mj.loop.trace import Trace, TraceError
    from cfpc_mj.viz.plots import plot_runs

    for d in run_dirs:
        if not (d / "trace.npz").is_file():
            fail(f"no trace.npz in {d}")
        try:
            Trace.load(d)
        except TraceError as exc:
            fail(str(exc))
    dest = _out_dir(out or run_dirs[0] / "figures", "--out" if out else "the figures folder")
    for p in plot_runs(run_dirs, dest):
        console.print(str(p))


@app.command()
def bench(
    surfaces: list[str] | None = typer.Option(None, "--surfaces",
        help=f"scenario (repeat; default: {' '.join(DEFAULT_SURFACES)})"),
    controllers: list[str] | None = typer.Option(None, "--controllers",
        help=f"controller: name, module:Name or file.py:Name (repeat; default: {' '.join(DEFAULT_CONTROLLERS)})"),
    profiles: list[str] | None = typer.Option(None, "--profiles",
        help=f"profile (repeat; default: {' '.join(DEFAULT_PROFILES)})"),
    seeds: int = typer.Option(3, "--seeds", min=1, help="seeds 0..N-1 per cell"),
    jobs: int = typer.Option(2, "--jobs", "-j", min=1, help="worker processes (1: in this process)"),
    out: Path = typer.Option(Path("runs/bench"), "--out", help="folder for summary.json/.md, plots"),
    ray: str | None = typer.Option(None, "--ray", help="Ray address (auto, ray://host:10001, local)"),
    duration: float | None = typer.Option(None, "--duration", min=0.01,
        help="simulated s per case (default: the scenario's)"),
    param: list[str] | None = typer.Option(None, "--param", "-p",
        help="controller parameter: key=value for every controller, NAME.key=value for the one named NAME (repeat)"),
    controller_config: Path | None = typer.Option(None, "--controller-config", help="YAML of controller parameters"),
    resume: bool = typer.Option(False, "--resume", help="continue OUT/results.jsonl: run only the cases not in it"),
) -> None:
    """Run the benchmark matrix in parallel; write summary.json, summary.md and comparison.png."""
    out = _out_dir(out)
    raise typer.Exit(bench_main(surfaces, controllers, profiles, seeds, jobs, out, ray, duration,
                                _params(param), _path_str(controller_config), resume))


@app.command()
def compare(
    baseline: Path = typer.Argument(..., help="baseline summary.json (benchmarks/baseline.json)"),
    new: Path = typer.Argument(..., help="new summary.json"),
    tolerance: float | None = typer.Option(None, "--tolerance",
        help="relative; limit = old*(1+tol) + floor (default: the rules file's, 0.10)"),
    rules: Path | None = typer.Option(None, "--rules", help="gate rules YAML [benchmarks/gate.yaml]"),
) -> None:
    """Gate NEW against BASELINE; exit 1 on a regression, a missing cell or a broken rule."""
    raise typer.Exit(compare_main(baseline, new, tolerance, rules))


@app.command()
def sweep(
    param_name: str = typer.Argument(..., metavar="PARAM",
        help=f"a scenario field ({', '.join(SCENARIO_PARAMS)}) or any parameter of the controllers"),
    values: list[float] = typer.Argument(..., help="values to sweep"),
    surfaces: list[str] | None = typer.Option(None, "--surfaces", help="scenario (repeat; default: plane)"),
    controllers: list[str] | None = typer.Option(None, "--controllers",
        help=f"controller: name, module:Name or file.py:Name (repeat; default: {' '.join(DEFAULT_CONTROLLERS)})"),
    profiles: list[str] | None = typer.Option(None, "--profiles", help="profile (repeat; default: constant)"),
    seeds: int = typer.Option(1, "--seeds", min=1),
    jobs: int = typer.Option(2, "--jobs", "-j", min=1),
    out: Path = typer.Option(Path("runs/sweep"), "--out"),
    ray: str | None = typer.Option(None, "--ray", help="Ray address"),
    duration: float | None = typer.Option(None, "--duration", min=0.01, help="simulated s per case"),
    param: list[str] | None = typer.Option(None, "--param", "-p",
        help="fixed controller parameter: key=value (all), NAME.key=value (the one named NAME) (repeat)"),
    controller_config: Path | None = typer.Option(None, "--controller-config", help="YAML of controller parameters"),
    resume: bool = typer.Option(False, "--resume", help="continue OUT/results.jsonl: run only the cases not in it"),
) -> None:
    """Sweep one parameter over values (same pool / Ray as bench)."""
    out = _out_dir(out)
    raise typer.Exit(sweep_main(param_name, values, surfaces, controllers, profiles, seeds, jobs, out,
                                ray, duration, _params(param), _path_str(controller_config), resume))


def _params(items: list[str] | None) -> dict[str, str]:
    from cfpc_mj.controllers.registry import parse_param_args

    try:
        return parse_param_args(items)
    except ControllerError as exc:
        fail(str(exc))
    return {}


def _path_str(p: Path | None) -> str | None:
    return None if p is None else str(p)


@app.command()
def robustness(
    controllers: list[str] | None = typer.Option(None, "--controllers",
        help="controller spec (repeat; default: cfpc hfpc; any name of `cfpc-bench controllers`, module:Name, "
             "file.py:Name)"),
    scenarios: list[str] | None = typer.Option(None, "--scenarios",
        help="scenario name or YAML (repeat; default: plane slope curved stepped)"),
    sensors: list[str] | None = typer.Option(None, "--sensors",
        help="sensor profile, 'idealised', 'scenario' or a force-noise sigma in N (repeat; default: "
             "nrs-6050-d80 robotiq-ft300 ur-e-builtin)"),
    lags: list[int] | None = typer.Option(None, "--lags", help="sensor lag in control ticks (repeat; default: 1 3)"),
    robots: list[str] | None = typer.Option(None, "--robots",
        help="robot (servo) profile or 'scenario' (repeat; default: ideal ur5e)"),
    k_e: list[float] | None = typer.Option(
        None, "--k-e", help="true contact stiffness N/m, 0 = the scenario's (repeat; default: 2e4 8e4)"),
    speeds: list[float] | None = typer.Option(
        None, "--speeds", help="approach speed m/s, 0 = the scenario's (repeat; default: 0.01 0.02)"),
    seeds: int = typer.Option(6, "--seeds", help="seeds 0..N-1 per grid point"),
    profile: str = typer.Option("constant", "--profile", help="desired-force profile"),
    axes: list[str] | None = typer.Option(None, "--axes",
        help="heatmap axes X,Y (repeat; default: lag,sensor speed,robot k_e,scenario); dimensions: "
             "scenario sensor lag robot k_e speed"),
    dwell: float = typer.Option(1.0, "--dwell", help="s in contact before the traverse"),
    traverse: float = typer.Option(0.03, "--traverse", help="traverse length (m)"),
    start_height: float = typer.Option(0.01, "--start-height", help="start above the nominal surface (m)"),
    no_early_stop: bool = typer.Option(False, "--no-early-stop", help="run every episode to its end"),
    jobs: int = typer.Option(2, "--jobs", "-j", help="worker processes (1: in this process)"),
    out: Path = typer.Option(Path("runs/robustness"), "--out", help="folder for results.jsonl, maps, envelope"),
    ray: str | None = typer.Option(None, "--ray", help="Ray address (auto, ray://host:10001, local)"),
    resume: bool = typer.Option(False, "--resume", help="skip the runs already in OUT/results.jsonl"),
    param: list[str] | None = typer.Option(None, "--param", "-p",
        help="controller parameter key=value for every controller (repeat)"),
) -> None:
    """Robustness maps: failure rates of each controller over a grid of sensor, lag, servo, k_e, speed."""
    from cfpc_mj.experiments.robustness import (
        DEFAULT_CONTROLLERS,
        DEFAULT_K_E,
        DEFAULT_LAGS,
        DEFAULT_ROBOTS,
        DEFAULT_SENSORS,
        DEFAULT_SPEEDS,
        DEFAULT_SURFACES,
        Episode,
        Grid,
    )

    def pick(given, default):
        return tuple(default) if given is None else tuple(given)

    if seeds < 1:
        fail(f"--seeds must be >= 1, got {seeds}")
    if jobs < 1:
        fail(f"--jobs must be >= 1, got {jobs}")
    if not (dwell >= 0 and traverse > 0 and 0 < start_height <= 0.1):
        fail("--dwell must be >= 0 s, --traverse > 0 m and --start-height in (0, 0.1] m")
    grid = Grid(controllers=pick(controllers, DEFAULT_CONTROLLERS), scenarios=pick(scenarios, DEFAULT_SURFACES),
                sensors=pick(sensors, DEFAULT_SENSORS), lags=pick(lags, DEFAULT_LAGS),
                robots=pick(robots, DEFAULT_ROBOTS), k_e=pick(k_e, DEFAULT_K_E), speeds=pick(speeds, DEFAULT_SPEEDS),
                seeds=seeds, profile=profile, params=tuple(_params(param).items()),
                episode=Episode(start_height=start_height, dwell=dwell, traverse_length=traverse,
                                early_stop=not no_early_stop))
    out = _out_dir(out)
    from cfpc_mj.cli.robustness import robustness_main

    raise typer.Exit(robustness_main(grid, out, jobs, ray, resume, axes))


@app.command()
def report(
    out: Path = typer.Option(Path("report"), "--out", "-o", help="folder for report.md, fig/ and runs/"),
    jobs: int = typer.Option(2, "--jobs", "-j", min=1, help="worker processes"),
    quick: bool = typer.Option(False, "--quick", help="shrink every sweep (smoke test, < 1 min)"),
    controller: list[str] | None = typer.Option(
        None, "--controller", "-c",
        help="a candidate controller (repeatable; a name, module:Name or path/file.py:Name): adds a section "
             "of it against the baselines (bench's default controllers) on the report's surfaces in both worlds"),
    resume: bool = typer.Option(False, "--resume", help="run only the runs not yet in OUT/results.pkl "
                                "(an interrupted report with the same plan and candidates)"),
) -> None:
    """Reproduce the paper's evaluation: Markdown report with PNG figures and a claims table (and, with
    --controller, a "candidate against the baselines" section per candidate)."""
    from cfpc_mj.api import ControllerError
    from cfpc_mj.cli.report import report_main
    from cfpc_mj.controllers.registry import resolve

    for spec in controller or ():  # a bad candidate is refused before anything is created or run
        try:
            resolve(spec).build()
        except ControllerError as exc:
            fail(str(exc))
    out = _out_dir(out)
    raise typer.Exit(report_main(out, jobs, quick, tuple(controller or ()), resume=resume))


_register_rtde_commands(app)
_register_validate(app)
_register_identify(app)
_register_leaderboard(app)


def main() -> None:
    """The console script. After an interrupt (exit 130: every output is written and flushed) the
    process ends at once instead of tearing the interpreter down (MuJoCo, numba's LLVM: up to a
    second or two on a loaded machine), so that Ctrl-C / SIGTERM stop a command within 2 s."""
    import os
    import sys

    from cfpc_mj.errors import EXIT_USER_ERROR, CfpcError

    bad = empty_argument(sys.argv[1:])
    if bad is not None:  # `--out ""` would write into the current folder; `run ""` names no scenario
        err_console.print(f"[bold red]error:[/] {escape(bad)} was given an empty value; give a name or a path")
        sys.exit(EXIT_USER_ERROR)
    try:
        app(standalone_mode=True)
    except CfpcError as exc:  # the one place an error the commands did not explain becomes an exit code
        err_console.print(f"[bold red]error:[/] {escape(str(exc))}")
        sys.exit(exc.exit_code)
    except SystemExit as exc:
        if exc.code == 130:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(130)
        raise


if __name__ == "__main__":
    main()
