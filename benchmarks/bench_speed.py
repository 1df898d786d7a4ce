"""Speed of the closed loop, in one run: real-time factor at 125 Hz and 500 Hz control, per-tick time by
stage, and the full loop against bare `mujoco.mj_step` on the same model and timestep.

    /work/venv/bin/python benchmarks/bench_speed.py [--scenario plane] [--controller cfpc] [--duration 11]

The loop is an instrumented copy of `cfpc_mj.runner.run` (same classes, same order of calls, same trace
writes) with `time.perf_counter_ns` around each stage:
- physics: `SimBackend.step` (n_sub physics steps per tick), split into the Python friction model
  (`_apply_friction`, timed by an instance-level wrapper) and the rest (`mj_step`);
- sensing: `backend.read` (sensor model, ground-truth contact force);
- estimator: gravity compensation + Kalman (`WrenchEstimator.step`);
- controller+path: planner, force profile, `ForcePositionController.step`, nominal surface geometry;
- ik+kinematics: `Kinematics.tcp_pose` + `Kinematics.ik_step`;
- trace: writing the trace row; overhead: the rest (loop, checks, timers).
Bare mj_step: the same compiled model and timestep, stepped from the start pose (backend.reset) with the
controls held, as many steps as the loop took (free space, so a little cheaper per step than in contact).
Cross-check: `runner.run` on the same case, whole-run real-time factor (includes start-up IK and zeroing).
Writes benchmarks/speed.json and prints a table.
Times: us per control tick unless stated; real-time factor = simulated s / wall s.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from cfpc_mj import model as scene_model
from cfpc_mj.backends.sim import SimBackend, nominal_surface
from cfpc_mj.controller import ForcePositionController
from cfpc_mj.estimator import WrenchEstimator
from cfpc_mj.kinematics import Kinematics
from cfpc_mj.path import ForceProfile, PathPlanner, tool_rotation
from cfpc_mj.runner import ZERO_TICKS, _quat, default_controller, kalman_for, run
from cfpc_mj.scenario import load_scenario
from cfpc_mj.trace import Trace

STAGES = ("physics_mj_step", "physics_friction", "sensing", "estimator", "controller_path", "ik_kinematics",
          "trace", "overhead")


@dataclass
class SpeedResult:
    """One rate. control_rate: Hz; ticks: control ticks timed; sim_time: s; wall_time: s of the timed
    loop; rtf: sim_time / wall_time; us_per_tick: per stage (us); physics_us / control_us: physics vs
    everything else per tick (us); control_over_physics: ratio; bare_mj_step_us: us per physics step;
    bare_rtf: real-time factor of bare mj_step alone; full_over_bare: full loop wall / bare wall."""

    control_rate: float
    n_sub: int
    ticks: int
    sim_time: float
    wall_time: float
    rtf: float
    us_per_tick: dict[str, float] = field(default_factory=dict)
    physics_us: float = 0.0
    control_us: float = 0.0
    control_over_physics: float = 0.0
    bare_mj_step_us: float = 0.0
    bare_rtf: float = 0.0
    full_over_bare: float = 0.0
    status: str = "ok"
    runner_rtf: float = 0.0
    runner_status: str = ""


def timed_loop(scn, ctrl_name: str) -> SpeedResult:
    """Run the instrumented loop on scenario scn; return its timing."""
    ctrl = default_controller(scn, ctrl_name)
    backend = SimBackend(scn)
    dt = backend.control_dt
    kin = Kinematics()
    nominal = nominal_surface(scn)
    planner = PathPlanner(scn.path)
    f_d_of = ForceProfile(scn.profiles[scn.default_profile])
    est = WrenchEstimator(kalman_for(scn), dt)
    ctl = ForcePositionController(ctrl, dt)
    n_ticks = int(round(scn.timing.duration / dt))
    trace = Trace(capacity=n_ticks)

    s0, h0 = planner.update(0.0, False)
    q_cmd = kin.solve_ik(np.array(scene_model.HOME_Q), nominal.point(s0) + h0 * nominal.normal(s0),
                         tool_rotation(nominal, s0))
    q_start = q_cmd.copy()
    reading = backend.reset(q_cmd)
    zero = []
    for _ in range(ZERO_TICKS):
        backend.command(q_cmd)
        backend.step()
        reading = backend.read()
        zero.append(reading.wrench)
    est.zero(np.array(zero[ZERO_TICKS // 2:]), kin.sensor_rotation(reading.q))
    ctl.reset(h0)
    t_start = reading.t

    acc = dict.fromkeys(STAGES, 0)
    m, dmj = backend.model, backend.data
    n_sub = backend.n_sub
    fric_ns = [0]
    apply_friction = backend._apply_friction

    def timed_friction() -> None:  # instance-level wrapper: backend.step() calls it every physics step
        f0 = time.perf_counter_ns()
        apply_friction()
        fric_ns[0] += time.perf_counter_ns() - f0

    backend._apply_friction = timed_friction
    clock = time.perf_counter_ns
    status = "ok"
    t_loop0 = clock()
    for _ in range(n_ticks):
        a = clock()
        reading = backend.read()
        b = clock()
        t = reading.t - t_start
        p, R = kin.tcp_pose(reading.q)
        c = clock()
        raw, filt = est.step(reading.wrench, R)
        d_ = clock()
        if not (np.all(np.isfinite(raw)) and np.all(np.isfinite(reading.q))):
            status = "unstable"
            break
        f_norm = float(np.linalg.norm(raw[:3]))
        f_meas = -float(filt[2])
        e = clock()
        s_path, h_ref = planner.update(t, ctl.contact)
        f_d = f_d_of(t - planner.t_contact)
        out = ctl.step(f_meas, f_d, h_ref)
        n = nominal.normal(s_path)
        base = nominal.point(s_path)
        p_cmd = base + out.h_cmd * n
        R_cmd = tool_rotation(nominal, s_path)
        f = clock()
        q_cmd = kin.ik_step(q_cmd, p_cmd, R_cmd)
        g = clock()
        i = trace.row()
        tr = trace.data
        tr["t"][i] = t
        tr["wrench_raw"][i] = raw
        tr["wrench_filt"][i] = filt
        tr["wrench_world"][i, :3] = R @ filt[:3]
        tr["wrench_world"][i, 3:] = R @ filt[3:]
        tr["innovation"][i] = est.kalman.innovation
        tr["f_meas"][i] = f_meas
        tr["f_true"][i] = reading.f_true
        tr["f_des"][i] = f_d
        tr["s_w"][i] = (1.0, 1.0, out.s, 1.0, 1.0, 1.0)
        tr["s_bin"][i] = out.s_bin
        tr["q_b"][i] = out.q_b
        tr["q_k"][i] = out.q_k
        tr["h_pos"][i] = out.h_pos
        tr["h_force"][i] = out.h_force
        tr["h_cmd"][i] = out.h_cmd
        tr["s_path"][i] = s_path
        tr["tcp_pos"][i] = p
        tr["tcp_quat"][i] = _quat(R)
        tr["ref_pos"][i] = base + h_ref * n
        tr["cmd_pos"][i] = p_cmd
        tr["q"][i] = reading.q
        tr["q_cmd"][i] = q_cmd
        tr["contact"][i] = float(out.contact)
        h = clock()
        if f_norm > scn.safety.force_limit:
            status = "unstable"
            break
        backend.command(q_cmd)
        fr0 = fric_ns[0]
        x0 = clock()
        backend.step()
        x1 = clock()
        fr = fric_ns[0] - fr0
        mj = (x1 - x0) - fr
        acc["sensing"] += b - a
        acc["ik_kinematics"] += (c - b) + (g - f)
        acc["estimator"] += d_ - c
        acc["controller_path"] += f - e
        acc["trace"] += h - g
        acc["physics_friction"] += fr
        acc["physics_mj_step"] += mj
    wall_ns = clock() - t_loop0
    ticks = trace.n
    tracked = sum(acc.values())
    acc["overhead"] = wall_ns - tracked
    us = {k: v / 1e3 / max(ticks, 1) for k, v in acc.items()}

    # bare mj_step: same model and timestep, from the start pose, controls held, same number of steps
    backend.reset(q_start)
    n_steps = ticks * n_sub
    b0 = clock()
    for _ in range(n_steps):
        mujoco.mj_step(m, dmj)
    bare_ns = clock() - b0

    t_run = time.perf_counter()
    res = run(scn, ctrl)  # the real runner, same case: cross-check of the instrumented copy
    runner_wall = time.perf_counter() - t_run
    runner_sim = res.trace.n * dt

    sim_time = ticks * dt
    physics = us["physics_mj_step"] + us["physics_friction"]
    control = sum(us.values()) - physics
    return SpeedResult(
        control_rate=scn.timing.control_rate, n_sub=n_sub, ticks=ticks, sim_time=sim_time,
        wall_time=wall_ns / 1e9, rtf=sim_time / (wall_ns / 1e9), us_per_tick=us, physics_us=physics,
        control_us=control, control_over_physics=control / physics if physics else float("nan"),
        bare_mj_step_us=bare_ns / 1e3 / max(n_steps, 1), bare_rtf=sim_time / (bare_ns / 1e9),
        full_over_bare=wall_ns / bare_ns, status=status, runner_rtf=runner_sim / runner_wall,
        runner_status=res.status)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="plane")
    ap.add_argument("--controller", default="cfpc")
    ap.add_argument("--duration", type=float, default=None, help="simulated s (default: the scenario's)")
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("speed.json"))
    args = ap.parse_args()
    base = load_scenario(args.scenario)
    results = []
    for rate in (125.0, 500.0):
        d = base.model_dump()
        d["timing"] = {**d["timing"], "control_rate": rate}
        if args.duration:
            d["timing"]["duration"] = args.duration
        results.append(timed_loop(type(base).model_validate(d), args.controller))
    doc = {"scenario": args.scenario, "controller": args.controller,
           "physics_dt": base.timing.physics_dt, "mujoco": mujoco.__version__,
           "python": platform.python_version(), "machine": platform.machine(),
           "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
           "targets": {"rtf_500hz_min": 50.0, "control_over_physics_max": 1.0},
           "results": [asdict(r) for r in results]}
    args.out.write_text(json.dumps(doc, indent=1))

    try:
        from rich.console import Console
        from rich.table import Table

        table = Table(title=f"loop speed: {args.scenario}, {args.controller}, physics dt "
                            f"{base.timing.physics_dt * 1e3:g} ms (us per control tick)")
        table.add_column("")
        for r in results:
            table.add_column(f"{r.control_rate:g} Hz", justify="right")
        for k in STAGES:
            table.add_row(k, *(f"{r.us_per_tick[k]:.1f}" for r in results))
        table.add_row("physics total", *(f"{r.physics_us:.1f}" for r in results))
        table.add_row("control side total", *(f"{r.control_us:.1f}" for r in results))
        table.add_row("control / physics", *(f"{r.control_over_physics:.2f}" for r in results))
        table.add_row("real-time factor", *(f"{r.rtf:.1f}x" for r in results))
        table.add_row("bare mj_step (us/step)", *(f"{r.bare_mj_step_us:.1f}" for r in results))
        table.add_row("bare mj_step RTF", *(f"{r.bare_rtf:.1f}x" for r in results))
        table.add_row("full loop / bare mj_step", *(f"{r.full_over_bare:.2f}" for r in results))
        table.add_row("runner.run RTF (cross-check)", *(f"{r.runner_rtf:.1f}x" for r in results))
        table.add_row("status", *(r.status for r in results))
        Console(width=100).print(table)
    except ImportError:
        print(json.dumps(doc, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
