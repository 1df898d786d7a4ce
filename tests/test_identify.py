"""`cfpc-bench identify` (issue 23): identify a hidden world (tests/data/identify/*.yaml: servo model, sensor and
part stiffness different from every built-in profile) in simulation, where the truth is known exactly, and over the
real ur_rtde client against `emulate --world`; the world file it writes loads into a scenario; dry run, bad input,
an interrupt and a stale robot.

Truth: the hidden world's sensor figures and k_e as written; the delay and bandwidth of the hidden world measured in
simulation at identify's start pose with a pure step and pure sines (the definitions of cfpc_mj.analysis.identify).
No timing asserts: the emulator runs in real time on a shared machine, the checks are on what was measured.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from cfpc_mj.analysis import identify as fit
from cfpc_mj.backends.sim import SimBackend
from cfpc_mj.cli.main import app
from cfpc_mj.experiments import identify as idf
from cfpc_mj.robot.estimator import tool_params_for
from cfpc_mj.robot.kinematics import Kinematics
from cfpc_mj.scene.scenario import (
    ROBOT_PROFILES,
    SENSOR_PROFILES,
    ScenarioError,
    apply_world,
    load_scenario,
    load_world,
)

DATA = Path(__file__).parent / "data" / "identify"
WORLDS = sorted(p.stem for p in DATA.glob("*.yaml"))
#: The issue's tolerances: delay 10 %, bandwidth 20 %, noise 10 %, stiffness 15 %.
TOL = dict(delay=0.10, bandwidth=0.20, noise=0.10, stiffness=0.15)
#: The tool's load (the issue names no tolerance): mass within 3 %, centre of mass within 3 mm. Gravity
#: compensation with these leaves under 0.1 N of a 2 kg tool's weight per 1 % of mass, and 3 mm of
#: centre of mass is 0.06 N m of torque.
TOOL_TOL = dict(mass=0.03, com_mm=3.0)
#: identify's options in these tests: shorter than the defaults, touch close to the part
FAST = ["--rest-s", "2.5", "--chirp-s", "5", "--touch", "--touch-force", "15", "--touch-clearance-mm", "1",
        "--touch-speed-mm", "4", "--touch-fast-mm", "20"]

runner = CliRunner()


@pytest.fixture(scope="module")
def kin():
    return Kinematics()


@pytest.fixture(scope="module")
def base():
    return load_scenario("plane")


# --- the truth in simulation ---------------------------------------------------------------------------
def true_delay_ms(scn, q0: np.ndarray, amp: float = 2e-3) -> np.ndarray:
    """Per joint: time (ms) from a pure step command (every joint, identify's signs) to half of it."""
    be = SimBackend(scn)
    be.reset(q0)
    for _ in range(500):
        be.command(q0)
        be.step()
    r = be.read()
    t0, q_rest = r.t, r.q.copy()
    target = q0 + amp * idf.JOINT_SIGNS
    ts, qs = [t0], [q_rest]
    for _ in range(200):
        be.command(target)
        be.step()
        r = be.read()
        ts.append(r.t)
        qs.append(r.q)
    ts, qs = np.array(ts), np.array(qs)
    return np.array([(fit._crossing(ts, (qs[:, j] - q_rest[j]) / (amp * idf.JOINT_SIGNS[j])) - t0) * 1e3
                     for j in range(6)])


def _gains(be: SimBackend, q0: np.ndarray, f: float, amp: float = 1e-3) -> np.ndarray:
    """Per joint: |actual / commanded| of a pure sine of f Hz on every joint (after one period)."""
    dt = be.control_dt
    be.reset(q0)
    for _ in range(500):
        be.command(q0)
        be.step()
    q_rest = be.read().q.copy()
    n_per = max(int(round(1 / (f * dt))), 4)
    f = 1 / (n_per * dt)
    out, cmd = [], []
    for k in range(4 * n_per):
        c = amp * math.sin(2 * math.pi * f * k * dt) * idf.JOINT_SIGNS
        be.command(q0 + c)
        be.step()
        out.append(be.read().q - q_rest)
        cmd.append(c)
    out, cmd = np.array(out)[n_per:], np.array(cmd)[n_per:]
    e = np.exp(-2j * math.pi * f * np.arange(len(out)) * dt)[:, None]
    return np.abs((out * e).sum(axis=0) / (cmd * e).sum(axis=0))


def true_bandwidth_hz(scn, q0: np.ndarray) -> np.ndarray:
    """Per joint: the -3 dB frequency (Hz) of pure sines against the gain at 0.7-1.5 Hz (a fine log grid of
    frequencies, the last crossing interpolated in log frequency)."""
    be = SimBackend(scn)
    ref = np.mean([_gains(be, q0, f) for f in (0.7, 1.0, 1.4)], axis=0)
    fs = np.geomspace(1.6, 40.0, 40)
    g = np.array([_gains(be, q0, f) for f in fs]) / ref
    out = []
    for j in range(6):
        k = int(np.flatnonzero(g[:, j] > 1 / math.sqrt(2))[-1])
        la, lb = math.log(fs[k]), math.log(fs[k + 1])
        out.append(math.exp(la + (g[k, j] - 1 / math.sqrt(2)) / (g[k, j] - g[k + 1, j]) * (lb - la)))
    return np.array(out)


_TRUTH: dict[str, dict] = {}


def truth(name: str, base, kin) -> dict:
    if name not in _TRUTH:
        w = load_world(DATA / f"{name}.yaml")
        hidden = apply_world(base, DATA / f"{name}.yaml")
        q0 = idf.start_pose(base, kin)
        _TRUTH[name] = dict(delay_ms=float(np.mean(true_delay_ms(hidden, q0))),
                            bandwidth_hz=float(np.mean(true_bandwidth_hz(hidden, q0))),
                            noise=w["sensor"]["noise_force"], k_e=w["surface"]["k_e"],
                            tool=tool_params_for(hidden.grinder.tool_mass, hidden.grinder.tool_com),
                            T_ms=hidden.robot.delay_s * 1e3, tau_ms=hidden.robot.smoothing_tau * 1e3)
    return _TRUTH[name]


def errors(figures: dict, tr: dict) -> dict:
    s, sv, tc = figures["sensor"], figures["servo"], figures["touch"]
    return dict(delay=sv["delay_ms"] / tr["delay_ms"] - 1, bandwidth=sv["bandwidth_hz"] / tr["bandwidth_hz"] - 1,
                noise=float(np.mean(s["noise"][:3])) / tr["noise"] - 1, stiffness=tc["k"] / tr["k_e"] - 1)


#: Over RTDE a reading is up to one emulator tick (2 ms at 500 Hz) older than the arm's state, plus the
#: stream's jitter on a loaded machine: the identified delay rightly includes it (a controller sees it),
#: the simulated truth does not. The 10 % holds on the servo's own delay; the link may add up to this.
LINK_MS = 3.0


def check(figures: dict, tr: dict, label: str, link_ms: float = 0.0) -> dict:
    if link_ms:
        over = figures["servo"]["delay_ms"] - tr["delay_ms"]
        # the link's share (at most link_ms, never negative) is not the identification's error
        figures = json.loads(json.dumps(figures))
        figures["servo"]["delay_ms"] -= min(max(over, 0.0), link_ms)
    err = errors(figures, tr)
    print(f"{label}: " + ", ".join(f"{k} {v:+.1%}" for k, v in err.items()) +
          f" | model T {figures['servo']['model_delay_ms']:.1f} ms (true {tr['T_ms']:.1f}), tau "
          f"{figures['servo']['model_tau_ms']:.1f} ms (true {tr['tau_ms']:.1f})")
    bad = {k: v for k, v in err.items() if abs(v) > TOL[k]}
    assert not bad, f"{label}: outside the tolerances {TOL}: {bad}"
    return err


def check_tool(figures: dict, tr: dict, label: str) -> None:
    """The tool's mass and centre of mass against the hidden world's (the grinder's, when it names none)."""
    tl = figures["tool"]
    mass_err = tl["mass"] / tr["tool"].mass - 1
    com_err = float(np.linalg.norm(np.array(tl["com_mm"]) - 1e3 * np.array(tr["tool"].com)))
    print(f"{label}: tool mass {tl['mass']:.3f} kg ({mass_err:+.1%}), centre of mass "
          f"{np.round(tl['com_mm'], 1).tolist()} mm ({com_err:.2f} mm off)")
    assert abs(mass_err) < TOOL_TOL["mass"] and com_err < TOOL_TOL["com_mm"], label


def check_box_and_speed(out: Path, kin) -> None:
    """The excitation stayed in the box and under the speed limit (checked on the recording: every
    command, and the measured joints)."""
    cfg = json.loads((out / "identify.json").read_text())["config"]
    lo, hi = np.array(cfg["box_lo"]), np.array(cfg["box_hi"])
    for phase in ("rest", "poses", "servo", "touch"):
        if not (out / f"{phase}.npz").exists():
            assert phase == "poses", phase
            continue
        rec = np.load(out / f"{phase}.npz")
        speed = np.max(np.abs(np.diff(rec["cmd"], axis=0))) / float(rec["dt"])
        assert speed <= cfg["max_joint_speed"] + 1e-9, phase
        for qs in (rec["cmd"], rec["q"]):
            P = np.array([kin.tcp_pose(q)[0] for q in qs[::5]])
            assert np.all(P >= lo - 1e-9) and np.all(P <= hi + 1e-9), phase


def test_hidden_worlds_differ_from_every_builtin_profile():
    assert len(WORLDS) >= 3
    for name in WORLDS:
        w = load_world(DATA / f"{name}.yaml")
        rob = {k: w["robot"][k] for k in ("delay_cycles", "lookahead_time", "gain")}
        assert all(rob != {k: p.get(k) for k in rob} for p in ROBOT_PROFILES.values()), name
        assert all(w["sensor"]["noise_force"] != p["noise_force"] for p in SENSOR_PROFILES.values()), name
    noises = sorted(load_world(DATA / f"{n}.yaml")["sensor"]["noise_force"] for n in WORLDS)
    stiff = sorted(load_world(DATA / f"{n}.yaml")["surface"]["k_e"] for n in WORLDS)
    assert noises[-1] / noises[0] > 10 and stiff[-1] / stiff[0] > 4  # low/high noise, soft/stiff part


# --- in simulation: the truth known exactly --------------------------------------------------------------
@pytest.mark.parametrize("name", WORLDS)
def test_identify_recovers_a_hidden_world_in_simulation(name, tmp_path, base, kin):
    res = runner.invoke(app, ["identify", "--backend", "sim", "--sim-world", str(DATA / f"{name}.yaml"),
                              "--out", str(tmp_path), *FAST])
    assert res.exit_code == 0, res.output
    figures = json.loads((tmp_path / "identify.json").read_text())["figures"]
    tr = truth(name, base, kin)
    check(figures, tr, f"sim {name}")
    check_tool(figures, tr, f"sim {name}")
    for f in ("world.yaml", "identify.md", "rest.npz", "poses.npz", "servo.npz", "touch.npz", "servo_fit.png",
              "touch_fit.png", "tool_fit.png"):
        assert (tmp_path / f).is_file(), f
    check_box_and_speed(tmp_path, kin)
    # the world file is a profile a scenario can name, and it runs
    w = tmp_path / "world.yaml"
    scn_file = tmp_path / "cell.yaml"
    d = yaml.safe_load((Path(__file__).parent.parent / "scenarios" / "plane.yaml").read_text())
    d.update(robot={"profile": "world.yaml"}, sensor={"profile": "world.yaml", "lag_ticks": 2})
    scn_file.write_text(yaml.safe_dump(d))
    scn = load_scenario(scn_file)
    wy = yaml.safe_load(w.read_text())
    assert scn.robot.delay_cycles == wy["robot"]["delay_cycles"] and scn.robot.gain == wy["robot"]["gain"]
    # the servoJ settings sent stay in the file (a run over RTDE sends them); the measured smoothing beside them
    assert (wy["robot"]["lookahead_time"], wy["robot"]["gain"]) == (base.robot.lookahead_time, base.robot.gain)
    assert scn.robot.smoothing_tau == wy["robot"]["servo_tau"]
    assert abs(wy["robot"]["servo_tau"] * 1e3 / tr["tau_ms"] - 1) < 0.05
    assert scn.sensor.noise_force == wy["sensor"]["noise_force"] and scn.sensor.lag_ticks == 2
    whole = apply_world(base, w)
    assert whole.surface.k_e == wy["surface"]["k_e"] and whole.robot.servo == "ur-servoj"
    # the tool: simulated with the identified load, and the loop compensates that load
    assert whole.grinder.tool_mass == wy["tool"]["mass"] and list(whole.grinder.tool_com) == wy["tool"]["com"]
    assert tool_params_for(whole.grinder.tool_mass, whole.grinder.tool_com).mass == wy["tool"]["mass"]
    be = SimBackend(whole)
    be.reset(idf.start_pose(base, kin))
    be.step()


def test_world_file_errors_are_one_line(tmp_path, base):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nsurface: {kind: plane}\n")
    with pytest.raises(ScenarioError, match="not a world profile"):
        apply_world(base, bad)
    with pytest.raises(ScenarioError, match="world file not found"):
        load_world(tmp_path / "missing.yaml")
    scn_file = tmp_path / "s.yaml"
    d = yaml.safe_load((Path(__file__).parent.parent / "scenarios" / "plane.yaml").read_text())
    d["robot"] = {"profile": "bad.yaml"}
    scn_file.write_text(yaml.safe_dump(d))
    with pytest.raises(ScenarioError, match="not a world profile"):
        load_scenario(scn_file)
    res = runner.invoke(app, ["identify", "--sim-world", str(bad), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "not a world profile" in res.output
    assert not (tmp_path / "o").exists()


def test_box_the_start_pose_is_outside_of_exits_2_before_anything(tmp_path):
    res = runner.invoke(app, ["identify", "--box-mm", "0,0,0,10,10,10", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "outside the box" in res.output
    assert len(res.output.strip().splitlines()) == 1
    res = runner.invoke(app, ["identify", "--box-mm", "1", "--out", str(tmp_path / "o")])  # the chirp leaves 1 mm
    assert res.exit_code == 2 and "leaves the box" in res.output
    assert not (tmp_path / "o").exists()


def test_unreachable_host_exits_2_in_one_line(tmp_path):
    res = runner.invoke(app, ["identify", "--backend", "rtde", "--host", "127.0.0.9", "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and len(res.output.strip().splitlines()) == 1, res.output
    assert "127.0.0.9" in res.output


def test_interrupt_stops_and_keeps_what_was_measured(tmp_path, base, kin):
    """Ctrl-C in the servo phase: the backend is closed, the rest and poses phases are analysed, the partial
    servo recording is kept."""
    cfg = idf.IdentifyConfig(rest_s=2.0, chirp_s=4.0, box_lo=(-1, -1, 0), box_hi=(1, 1, 1))
    plan = idf.make_plan(base, cfg, kin, 1 / base.timing.control_rate)

    class Closing(SimBackend):
        closed = 0

        def close(self) -> None:
            Closing.closed += 1

    def on_tick(phase: str, n: int) -> None:
        if phase == "servo" and n == 300:
            raise KeyboardInterrupt

    out = idf.run_procedure(Closing(base), plan, cfg, kin, on_tick=on_tick)
    assert out.status == "interrupted" and out.complete == ["rest", "poses"] and Closing.closed == 1
    ident = idf.analyse(out, plan, cfg, base, kin)
    idf.write_outputs(tmp_path, out, plan, cfg, base, ident)
    servo = np.load(tmp_path / "servo.npz")
    assert len(servo["t"]) == 300 and not bool(servo["complete"])
    w = yaml.safe_load((tmp_path / "world.yaml").read_text())
    assert "sensor" in w and "tool" in w and "robot" not in w and w["identified"]["status"] == "interrupted"
    assert "interrupted" in (tmp_path / "identify.md").read_text()


# --- over the real ur_rtde client against the emulator ----------------------------------------------------
try:
    import rtde_receive
except ImportError:  # pragma: no cover - ur_rtde is a dependency; without it the emulator tests skip
    rtde_receive = None
sys.path.insert(0, str(Path(__file__).parent))
from test_rtde_emulator import EmulatorProcess  # noqa: E402

needs_ur_rtde = pytest.mark.skipif(rtde_receive is None, reason="ur_rtde is not installed")
_hosts = itertools.count(200)


def fresh_host() -> str:
    """A loopback address of its own (test_rtde_emulator's scheme, from .200 up: no clash with its own)."""
    pid = os.getpid()
    return f"127.{60 + pid % 150}.{pid // 150 % 250}.{next(_hosts)}"


#: Over RTDE every world runs in the main pass; the fast world (its ~4 ms servo delay is the one a busy
#: machine's latency threatens most) also in CI's busy pass (`realtime`): one is the stress test, three
#: would be 2 minutes more of CI for the same question.
RTDE_WORLDS = [pytest.param(w, marks=pytest.mark.realtime) if w.startswith("fast") else w for w in WORLDS]
#: The client's loop under SCHED_FIFO (`--rt-priority`, cfpc_mj.rtde.realtime), below the emulator's
#: (test_rtde_emulator.EMULATOR_RT_PRIORITY): time-shared beside busy processes its targets reach the emulated arm
#: late, read as servo delay (the slow world's came out 17 % long with the machine loaded by a test run, two
#: spinning processes and a second emulator, both sides time-shared)
CLIENT_RT = ["--rt-priority", "20"]


@needs_ur_rtde
@pytest.mark.slow
@pytest.mark.parametrize("name", RTDE_WORLDS)
def test_identify_recovers_a_hidden_world_over_rtde(name, tmp_path, base, kin):
    w = load_world(DATA / f"{name}.yaml")
    poses = [] if "tool" in w else ["--no-poses"]  # real time: ~12 s a world; the one with its own tool
    with EmulatorProcess(fresh_host(), "--world", str(DATA / f"{name}.yaml"), lifetime=90.0) as emu:
        res = runner.invoke(app, ["identify", "--backend", "rtde", "--host", emu.host, "--out", str(tmp_path),
                                  *FAST, *poses, *CLIENT_RT])
    assert res.exit_code == 0, res.output + "\n".join(emu.lines[-20:])
    figures = json.loads((tmp_path / "identify.json").read_text())["figures"]
    tr = truth(name, base, kin)
    check(figures, tr, f"emulator {name}", link_ms=LINK_MS)
    if not poses:
        check_tool(figures, tr, f"emulator {name}")
    else:
        assert "tool" not in figures and not (tmp_path / "poses.npz").exists()
    check_box_and_speed(tmp_path, kin)
    assert yaml.safe_load((tmp_path / "world.yaml").read_text())["robot"]["servo"] == "ur-servoj"


@needs_ur_rtde
@pytest.mark.slow
@pytest.mark.realtime
def test_dry_run_moves_nothing_and_a_stale_robot_stops_it(tmp_path, kin):
    with EmulatorProcess(fresh_host(), "--late-after", "2.0", "--late-gap", "0.8", lifetime=60.0) as emu:
        r = rtde_receive.RTDEReceiveInterface(emu.host)
        time.sleep(1.5)  # the emulated arm has taken up its weight (it starts at the pose, then sags a little)
        q_before = np.array(r.getActualQ())
        res = runner.invoke(app, ["identify", "--backend", "rtde", "--host", emu.host, "--dry-run", "--touch",
                                  "--out", str(tmp_path / "dry")])
        assert res.exit_code == 0, res.output
        assert "dry run" in res.output and "chirp" in res.output
        assert np.max(np.abs(np.array(r.getActualQ()) - q_before)) < 2e-5  # 0.02 mrad: still
        assert not emu.find("SCRIPT") and not (tmp_path / "dry").exists()
        r.disconnect()
        # the stream stalls 2 s after the first servoJ (in the rest phase): the watchdog stops the arm
        res = runner.invoke(app, ["identify", "--backend", "rtde", "--host", emu.host, "--out", str(tmp_path / "o")])
    assert res.exit_code == 3, res.output
    assert "watchdog" in res.output
    rest = np.load(tmp_path / "o" / "rest.npz")
    assert len(rest["t"]) > 0 and not bool(rest["complete"])
    status = json.loads((tmp_path / "o" / "identify.json").read_text())
    assert status["status"] == "stopped" and "watchdog" in status["reason"]
    assert any("servoStop" in ln for ln in emu.find("LOG"))


def test_fit_primitives_on_synthetic_data():
    """The fits alone, on signals with known answers."""
    rng = np.random.default_rng(1)
    fs = 500.0
    t = np.arange(5000) / fs
    x = np.round((0.3 * rng.standard_normal((5000, 6)) + 1.0) / 0.01) * 0.01
    res = fit.sensor_at_rest(t, x, fs)
    assert all(abs(a["noise"] / 0.3 - 1) < 0.05 and abs(a["quant"] - 0.01) < 1e-9 for a in res["axes"])
    assert res["bandwidth_hz"] == 0.0
    d = np.linspace(0, 1e-3, 400)
    f = 3e4 * np.maximum(d - 4e-4, 0) + 0.2 * rng.standard_normal(400)
    st = fit.fit_stiffness(d, f, 2.0)
    assert abs(st["k"] / 3e4 - 1) < 0.03 and abs(st["d0"] - 4e-4) < 2e-5
    q = np.cumsum(rng.standard_normal((3000, 2)), axis=0) * 1e-4
    y = fit.apply_servo_model(q, 0.002, 0.012, 0.03)
    sf = fit.fit_servo_model(q, y, 0.002)
    assert abs(sf.delay_s - 0.012) < 5e-4 and abs(sf.tau_s / 0.03 - 1) < 0.03
    # the tool's load from static poses: known mass, centre of mass and bias, noisy means
    from scipy.spatial.transform import Rotation

    from cfpc_mj.robot.estimator import GravityCompensator, ToolParams

    tool = ToolParams(mass=1.8, com=(0.004, -0.007, 0.09))
    bias = np.array([1.0, -2.0, 3.0, 0.05, -0.02, 0.01])
    Rs = [Rotation.from_rotvec(v).as_matrix() @ np.diag([1.0, -1.0, -1.0]) for v in
          ([0, 0, 0], [0.35, 0, 0], [0, 0.35, 0], [-0.35, 0, 0], [0, -0.35, 0])]
    W = [bias - GravityCompensator(tool).gravity_wrench(R) + rng.normal(0, [0.01] * 3 + [2e-4] * 3) for R in Rs]
    tl = fit.fit_tool_load(Rs, W)
    assert abs(tl["mass"] / 1.8 - 1) < 0.01 and np.allclose(tl["com"], tool.com, atol=5e-4)
    assert np.allclose(tl["bias"], bias, atol=0.05) and tl["mass_se"] < 0.01
    assert fit.fit_tool_load(Rs[:1] * 3, W[:1] * 3) is None  # one orientation: mass and bias inseparable
    assert fit.delay_cycles(0.012, 500.0) == (6, [])  # whole 2 ms cycles of the control box
    cycles, notes = fit.delay_cycles(0.0127, 500.0)  # 0.35 cycle off the nearest: said
    assert cycles == 6 and notes == ["delay 12.7 ms rounded to 6 cycles of 2 ms"]
    assert fit.delay_cycles(0.1, 500.0)[0] == 20  # the scenario's range
