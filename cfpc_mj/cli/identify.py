"""`cfpc-bench identify`: measure the cell (a real UR, the emulator, or the simulation) and write its world profile
(world.yaml, identify.md, plots, raw recordings). The procedure: cfpc_mj.experiments.identify; docs/identify.md."""

from __future__ import annotations

import math
from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from cfpc_mj.cli.console import console, err_console, fail
from cfpc_mj.cli.rtde import check_rt_priority_option, warn_if_time_shared

#: Exit codes: 0 done, 2 bad input (nothing moved), 3 the robot or simulation stopped (what was measured
#: is kept), 130 interrupted (Ctrl-C; what was measured is kept).
EXIT_INTERRUPTED = 130


def parse_box(text: str, p0) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """--box-mm: one number (half-width around the start TCP, mm) or six (x0,y0,z0,x1,y1,z1: the box's
    corners in the base frame, mm). Raises ValueError naming the option."""
    parts = [s for s in text.replace(" ", ",").split(",") if s]
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        raise ValueError(f"--box-mm {text!r}: expected one number (half-width, mm) or six "
                         "(x0,y0,z0,x1,y1,z1 in mm, base frame)") from None
    if not all(math.isfinite(v) for v in vals) or len(vals) not in (1, 6):
        raise ValueError(f"--box-mm {text!r}: expected one number (half-width, mm) or six "
                         "(x0,y0,z0,x1,y1,z1 in mm, base frame)")
    if len(vals) == 1:
        if vals[0] <= 0:
            raise ValueError(f"--box-mm must be > 0, got {vals[0]:g}")
        h = vals[0] * 1e-3
        return tuple(float(x) for x in p0 - h), tuple(float(x) for x in p0 + h)  # type: ignore[return-value]
    lo, hi = [v * 1e-3 for v in vals[:3]], [v * 1e-3 for v in vals[3:]]
    if any(b <= a for a, b in zip(lo, hi, strict=True)):
        raise ValueError(f"--box-mm {text!r}: each upper corner coordinate must exceed the lower one")
    return tuple(lo), tuple(hi)  # type: ignore[return-value]


def identify(
    out: Path = typer.Option(..., "--out", help="folder for world.yaml, identify.md, the plots and recordings"),
    backend_kind: str = typer.Option("sim", "--backend", help="sim | rtde (a real UR, or `cfpc-bench emulate`)"),
    host: str | None = typer.Option(None, help="robot address for --backend rtde"),
    scenario: str = typer.Option("plane", "--scenario", "-s",
                                 help="the scenario whose start pose, servoJ settings and nominal part identify uses"),
    dry_run: bool = typer.Option(False, "--dry-run", help="print the plan (rtde: and where the arm is); move nothing"),
    touch: bool = typer.Option(False, "--touch", help="also a guarded touch onto the part (stiffness, surface)"),
    box_mm: str = typer.Option("40", "--box-mm",
                               help="TCP box no command may leave: a half-width around the start TCP (mm), or "
                                    "x0,y0,z0,x1,y1,z1 (mm, base frame); with --touch the default reaches down to "
                                    "the touch's deepest point"),
    max_joint_speed: float = typer.Option(0.5, "--max-joint-speed", help="largest joint speed of any command (rad/s)"),
    rest_s: float = typer.Option(4.0, "--rest-s", help="s of sensor at rest"),
    chirp_s: float = typer.Option(8.0, "--chirp-s", help="s of the joint chirp"),
    amplitude_mrad: float = typer.Option(2.0, "--amplitude-mrad", help="joint step and chirp amplitude (mrad)"),
    touch_force: float = typer.Option(10.0, "--touch-force", help="touch: stop at this contact force (N)"),
    touch_speed_mm: float = typer.Option(2.0, "--touch-speed-mm", help="touch: slow approach speed (mm/s)"),
    touch_fast_mm: float = typer.Option(10.0, "--touch-fast-mm",
                                        help="touch: approach speed down to the clearance (mm/s; guarded too)"),
    touch_clearance_mm: float = typer.Option(5.0, "--touch-clearance-mm",
                                             help="touch: the slow approach starts this far above the nominal "
                                                  "surface (mm)"),
    poses: bool = typer.Option(True, "--poses/--no-poses",
                               help="hold the tool at a few tilted poses: its mass and centre of mass (gravity "
                                    "compensation) and the sensor's bias"),
    pose_tilt_deg: float = typer.Option(30.0, "--pose-tilt-deg",
                                        help="poses: tilt of the tool about the TCP (deg, 5-45), after lifting the "
                                             "TCP 15 mm along the tool axis"),
    sim_world: Path | None = typer.Option(None, "--sim-world",
                                          help="sim only: the world the simulated cell is in (a world file, "
                                               "unknown to identify; to test identify)"),
    seed: int | None = typer.Option(None, help="sim: sensor-noise seed (default: the scenario's)"),
    rt_priority: int | None = typer.Option(None, "--rt-priority",
                                           help="rtde: run the control loop under SCHED_FIFO at this priority "
                                                "(1-99, e.g. 80; needs root or an rtprio limit)"),
) -> None:
    """Measure the cell's servo response, sensor and tool load (and, with --touch, the part) and write a world profile
    for it: OUT/world.yaml (`robot:` / `sensor:` any scenario can name: `robot: {profile: OUT/world.yaml}`),
    OUT/identify.md with each figure's confidence and plots, OUT/*.npz the raw recordings. Every command goes
    through the backend's safety layer; Ctrl-C or a stopped robot ends it and keeps what was measured."""
    from cfpc_mj.backends.base import BackendError
    from cfpc_mj.experiments import identify as idf
    from cfpc_mj.outputs import OutputError, check_out_dir, hold_out_dir
    from cfpc_mj.scene.scenario import ScenarioError, apply_world, load_scenario

    if backend_kind not in ("sim", "rtde"):
        fail(f"unknown backend {backend_kind!r}; allowed: sim, rtde")
    if backend_kind == "rtde" and not host:
        fail("--backend rtde needs --host ROBOT_IP (127.0.0.1 for `cfpc-bench emulate`)")
    if backend_kind == "sim" and host:
        fail("--host applies to --backend rtde only")
    if backend_kind == "rtde" and (sim_world is not None or seed is not None):
        fail("--sim-world and --seed apply to --backend sim only")
    check_rt_priority_option(rt_priority, backend_kind)
    for name, val, lo in (("--max-joint-speed", max_joint_speed, 0.0), ("--rest-s", rest_s, 0.5),
                          ("--chirp-s", chirp_s, 2.0), ("--amplitude-mrad", amplitude_mrad, 0.0),
                          ("--touch-force", touch_force, 0.0), ("--touch-speed-mm", touch_speed_mm, 0.0),
                          ("--touch-fast-mm", touch_fast_mm, 0.0), ("--pose-tilt-deg", pose_tilt_deg, 0.0),
                          ("--touch-clearance-mm", touch_clearance_mm, -1e-12)):
        if not (math.isfinite(val) and val > lo):
            fail(f"{name} must be a finite number > {lo:g}, got {val}")
    if max_joint_speed > 1.5 or amplitude_mrad > 10 or touch_speed_mm > 10 or touch_fast_mm > 50 or touch_force > 50:
        fail("identify is gentle by construction: --max-joint-speed <= 1.5 rad/s, --amplitude-mrad <= 10, "
             "--touch-speed-mm <= 10, --touch-fast-mm <= 50, --touch-force <= 50 N")
    try:
        scn = load_scenario(scenario)
        sim_scn = apply_world(scn, sim_world) if sim_world is not None else scn
    except ScenarioError as exc:
        fail(str(exc))
    if seed is not None:
        if seed < 0:
            fail(f"--seed must be an integer >= 0, got {seed}")
        sim_scn = type(sim_scn).model_validate({**sim_scn.model_dump(), "seed": seed})
    if backend_kind == "rtde":  # a wrong host or a silent listener: one line before anything else (< 2 s)
        from cfpc_mj.backends.rtde import RTDEParams, probe

        try:
            probe(host, RTDEParams(host=host).connect_timeout)  # type: ignore[arg-type]
        except BackendError as exc:
            fail(str(exc))
    from cfpc_mj.robot.kinematics import kinematics_for

    kin = kinematics_for(scn)
    dt = 1.0 / scn.timing.control_rate
    q0 = idf.start_pose(scn, kin)
    p0, _ = kin.tcp_pose(q0)
    try:
        lo, hi = parse_box(box_mm, p0)
    except ValueError as exc:
        fail(str(exc))
    cfg = idf.IdentifyConfig(rest_s=rest_s, chirp_s=chirp_s, step_mrad=amplitude_mrad, chirp_mrad=amplitude_mrad,
                             max_joint_speed=max_joint_speed, box_lo=lo, box_hi=hi, touch=touch,
                             touch_force=touch_force, touch_speed=touch_speed_mm * 1e-3,
                             touch_fast_speed=touch_fast_mm * 1e-3,
                             touch_clearance=touch_clearance_mm * 1e-3, poses=poses, pose_tilt_deg=pose_tilt_deg)
    if touch and len([s for s in box_mm.replace(" ", ",").split(",") if s]) == 1:
        # the default box reaches down the tool axis to the touch's deepest point
        plan0 = idf.make_plan(scn, idf.IdentifyConfig(**{**cfg.__dict__, "touch": False, "poses": False,
                                                         "box_lo": (-9.0,) * 3, "box_hi": (9.0,) * 3}), kin, dt)
        h0 = scn.path.start_height
        deep = kin.tcp_pose(plan0.q0)[0] + (h0 + cfg.touch_max_extra + 0.002) * kin.tcp_pose(plan0.q0)[1][:, 2]
        cfg = idf.IdentifyConfig(**{**cfg.__dict__, "box_lo": tuple(min(a, b) for a, b in zip(lo, deep, strict=True)),
                                    "box_hi": tuple(max(a, b) for a, b in zip(hi, deep, strict=True))})
    try:
        plan = idf.make_plan(scn, cfg, kin, dt)
    except idf.IdentifyError as exc:
        fail(str(exc))
    if dry_run:
        console.print("[bold]identify plan[/] (dry run: nothing moves)")
        for line in idf.plan_text(plan, cfg, scn):
            console.print(f"  {escape(line)}")
        if backend_kind == "rtde":
            try:
                be = _rtde_backend(scn, host, cfg, kin, dry_run=True, rt_priority=rt_priority)  # type: ignore[arg-type]
                try:
                    be.reset(plan.q0)  # a dry run: reports where the arm is, sends nothing
                finally:
                    be.close()
            except BackendError as exc:
                fail(str(exc))
        return
    try:
        out = check_out_dir(out)
        lock = hold_out_dir(out)
    except OutputError as exc:
        fail(str(exc))
    try:
        if backend_kind == "rtde":
            try:
                backend = _rtde_backend(scn, host, cfg, kin, dry_run=False, rt_priority=rt_priority)  # type: ignore[arg-type]
            except BackendError as exc:
                fail(str(exc))
        else:
            from cfpc_mj.backends.sim import SimBackend

            backend = SimBackend(sim_scn)
        outcome = idf.run_procedure(backend, plan, cfg, kin, echo=lambda s: console.print(f"[dim]{escape(s)}[/]"))
        if outcome.status != "ok":
            err_console.print(f"[yellow]{escape(outcome.reason)}[/]; the arm was stopped, what was measured is "
                              "kept and analysed")
        ident = idf.analyse(outcome, plan, cfg, scn, kin)
        idf.write_outputs(out, outcome, plan, cfg, scn, ident)
    finally:
        lock.release()
    _print_summary(idf.summary(ident), out)
    if outcome.status == "interrupted":
        raise typer.Exit(EXIT_INTERRUPTED)
    if outcome.status != "ok":
        raise typer.Exit(3)


def _rtde_backend(scn, host: str, cfg, kin, dry_run: bool, rt_priority: int | None = None):
    """An RTDEBackend with the scenario's servoJ settings and force limit, and identify's box and speed (its loop
    under SCHED_FIFO at `rt_priority` if given)."""
    from dataclasses import replace

    from cfpc_mj.backends.rtde import RTDEBackend, params_from_scenario
    from cfpc_mj.robot.estimator import tool_params_for

    echo = (lambda msg: err_console.print(f"[bold]{escape(msg)}[/]")) if dry_run else None
    p = params_from_scenario(scn, host, dry_run=dry_run, echo=echo, rt_priority=rt_priority)
    p = replace(p, safety=replace(p.safety, workspace_lo=tuple(cfg.box_lo), workspace_hi=tuple(cfg.box_hi),
                                  max_joint_speed=float(cfg.max_joint_speed)))
    backend = RTDEBackend(p, kinematics=kin, tool=tool_params_for(scn.grinder.tool_mass, scn.grinder.tool_com))
    warn_if_time_shared(backend, rt_priority)
    return backend


def _print_summary(s: dict, out: Path) -> None:
    t = Table(title="identified")
    t.add_column("figure")
    t.add_column("value", justify="right")
    if "sensor" in s:
        se = s["sensor"]
        t.add_row("force noise std (N), x y z", " ".join(f"{v:.3g}" for v in se["noise"][:3]))
        t.add_row("torque noise std (N m), x y z", " ".join(f"{v:.3g}" for v in se["noise"][3:]))
        t.add_row("sensor sample rate (Hz) / bandwidth (Hz)", f"{se['sample_rate_hz']:.0f} / {se['bandwidth_hz']:.0f}")
    if "tool" in s:
        tl = s["tool"]
        t.add_row("tool mass (kg)", f"{tl['mass']:.3f}")
        t.add_row("tool centre of mass (mm, sensor frame), x y z", " ".join(f"{v:.1f}" for v in tl["com_mm"]))
    if "servo" in s:
        sv = s["servo"]
        t.add_row("delay (ms), mean of joints", f"{sv['delay_ms']:.1f}")
        t.add_row("bandwidth (Hz), mean of joints", f"{sv['bandwidth_hz']:.2f}")
        t.add_row("servo model: transport delay / smoothing (ms)",
                  f"{sv['model_delay_ms']:.1f} / {sv['model_tau_ms']:.1f}")
    if "touch" in s:
        tc = s["touch"]
        t.add_row("contact stiffness (N/m)", f"{tc['k']:.4g}")
        t.add_row("surface vs nominal (mm)", f"{tc['surface_offset_mm']:.2f}")
    console.print(t)
    console.print(f"wrote {escape(str(out))}/world.yaml, identify.md, identify.json and the recordings")


def register(app: typer.Typer) -> None:
    """Add `identify` to the cfpc-bench app."""
    app.command("identify")(identify)


__all__ = ["identify", "parse_box", "register"]
