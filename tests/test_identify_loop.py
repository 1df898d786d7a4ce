"""Issue 23, closing the loop: a benchmark run in the identified world reproduces the run on the (emulated) robot.

Per hidden world (tests/data/identify/*.yaml: fast servo / quiet sensor / stiff part, medium servo / low-passed
sensor / medium part, slow servo / noisy 250 Hz drifting sensor / soft part), over the real ur_rtde client
against `emulate --world HIDDEN`:

1. `identify --backend rtde` measures the cell and writes world.yaml;
2. `run plane -c cfpc --backend rtde --world world.yaml` runs the controller on the emulated robot (through the
   traverse's start). The identified world is named here as a user would on a robot: the scenario's sensor and
   part set the controller's context (the contact threshold is 5 sigma of the sensor's filtered noise, the
   nominal stiffness 3 x k_e, the Kalman filter's noise), and with the plane's own 0.2 N sensor the medium and
   slow worlds' 0.9 / 2.5 N noise declares contact in free space;
3. `run plane -c cfpc --world world.yaml` simulates the same scenario and controller in the identified world;
4. `validate RUN --world world.yaml` puts the two side by side (and must agree with step 3 exactly).

What must hold (the issue): the simulated run reproduces the emulated run's overshoot within 20 % and its
settling within 20 %. The robot has no ground truth, so both runs' metrics are on the measured (filtered, 20 ms
averaged) force (cfpc_mj.analysis.metrics' force source; validate does the same).

"sim" is the median over sensor-noise seeds 0-4 of the simulated run (seed 0 is step 3): the emulated run is one
draw of the noise, and in the noisy worlds the same world's seeds scatter by more than 20 % (slow world: 45-82 %
overshoot in one identified world), so a single simulated draw would test the noise, not the world.

The rule for "within 20 %": |sim - emulated| <= max(20 % of the emulated figure, a floor). Overshoot floor:
0.2 percentage points of f_d, or 3 x the std of the emulated run's measured force while it holds (the
last 0.5 s before the traverse), whichever is larger: the overshoot is the largest error over
the engagement window, so a run that barely overshoots reads the measured force's noise there (its largest
excursion over ~1 s of samples is ~3 sigma), not the arm's; a relative 20 % of 0.5 % of f_d would be 0.01 N, a
tenth of the quiet sensor's filtered noise. Settling floor: 20 ms (10 control ticks), the time the settling
band's edge is crossed late or early when the measured force's noise rides on a slow approach to it.
Settling is compared only where the arm, not the sensor, decides it on the measured force: its first contact
(over metrics' 1 N) is the contact the loop detected (within 0.1 s), and 3 x the hold noise std stays inside
the settling band, max(5 % f_d, 0.5 N). On the medium and slow worlds' sensors (hold noise 0.4-0.6 N and
0.8-0.9 N) neither holds: the filtered noise crosses 1 N in free space, so "settling" may count from a noise
spike during the approach, and it ends at the last noise excursion out of the +-0.5 N band (three emulated
runs of the medium world: 2.95, 2.06, 1.50 s; its simulated seeds 1.5 s to never). There it is reported, not
compared (only: an emulated run that never settled must not be matched by simulated runs settling within 1 s).
The raw numbers are printed (pytest -s) and docs/identify.md quotes them.

No wall-clock asserts: the emulator runs in real time on a shared machine. Both sides of the link run under
SCHED_FIFO (`--rt-priority`: the emulator, as a real control box has a computer of its own, above the client, as
ur_rtde's real-time guide sets up a robot PC): time-shared beside two busy processes, the client's targets
reached the arm late and the fast world's emulated overshoot came out 65-78 % against 58-59 % idle
(cfpc_mj.rtde.realtime). Where SCHED_FIFO is refused (no privilege) the runs go on at normal priority. A phase
the backend's watchdog stopped because this machine stalled (exit 3) is repeated (twice at most), and so is a
robot run the backend stopped that way or reports late ticks in (a stalled process; its catching up jerks the
arm); anything else fails.
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from cfpc_mj.analysis.metrics import compute_metrics
from cfpc_mj.analysis.validation import measured_only
from cfpc_mj.cli.main import app
from cfpc_mj.controllers.registry import resolve
from cfpc_mj.loop.runner import run
from cfpc_mj.loop.trace import Trace
from cfpc_mj.scene.scenario import apply_world, load_scenario, load_world

sys.path.insert(0, str(Path(__file__).parent))
from test_identify import CLIENT_RT, DATA, WORLDS, fresh_host, needs_ur_rtde  # noqa: E402
from test_rtde_emulator import EmulatorProcess  # noqa: E402
from vm_steal import Section, real_time_section, unless_frozen  # noqa: E402

#: identify's options (test_identify's, a little shorter: the servo figures are not checked here)
IDENTIFY = ["--rest-s", "2.0", "--chirp-s", "4", "--touch", "--touch-force", "15", "--touch-clearance-mm", "1",
            "--touch-speed-mm", "4", "--touch-fast-mm", "20"]
#: plane: contact ~2.3 s, dwell 1.5 s: the traverse begins ~3.8 s, so 5 s reach it
RUN = ["plane", "-c", "cfpc", "--duration", "5"]
REL_TOL = 0.20
#: simulated runs per world (sensor-noise seeds 0..SEEDS-1): the median is compared
SEEDS = 5
#: settling on the measured force is compared when its first contact (over 1 N) is the contact the loop detected
#: and the noise stays inside metrics' settling band, max(5 % f_d, 0.5 N): 3 sigma of it < the band
CONTACT_AGREE_S = 0.1
SETTLE_REL, SETTLE_ABS_N = 0.05, 0.5
OVERSHOOT_FLOOR_PP, NOISE_SIGMAS, SETTLE_FLOOR_S = 0.2, 3.0, 0.02
#: exit codes of a run that completed: ok, degraded (peaked over 1.5 f_d: these worlds' stiff contact may)
RUN_DONE = (0, 4)

runner = CliRunner()


def _invoke(args: list[str], ok: tuple[int, ...] = (0,), label: str = "") -> object:
    """cfpc-bench ARGS; repeated (twice at most) when the backend's watchdog stopped it because this machine
    stalled (exit 3)."""
    res = runner.invoke(app, args)
    for _ in range(2):
        if not (res.exit_code == 3 and "watchdog" in res.output):
            break
        print(f"{label}: the watchdog stopped it (this machine stalled), repeated")
        res = runner.invoke(app, args)
    assert res.exit_code in ok, f"{label}: exit {res.exit_code}\n{res.output}"
    return res


def robot_run(args: list[str], out: Path, label: str) -> None:
    """The run on the emulated robot; repeated (twice at most) when this machine disturbed it: the backend reports late
    ticks (a stalled process, then a jump of the arm whose inertia the sensor reads: in free space a spike
    that can declare contact), or it stopped the arm."""
    for attempt in (1, 2, 3):
        res = runner.invoke(app, [*args, "--out", str(out / str(attempt))])
        meta = out / str(attempt) / "meta.json"
        timing = json.loads(meta.read_text()).get("backend_timing", {}) if meta.is_file() else {}
        late = timing.get("late_ticks", 0)
        if (res.exit_code in RUN_DONE and not late) or not (late or "watchdog" in res.output):
            break  # a clean run, or a failure that is not the machine's
        print(f"{label}: attempt {attempt} exit {res.exit_code}, backend timing {timing}")
    print(f"{label}: backend timing {timing}")
    assert res.exit_code in RUN_DONE, f"{label}: exit {res.exit_code}\n{res.output}"
    if out.exists():
        for f in (out / str(attempt)).iterdir():
            f.replace(out / f.name)


def hold_noise_pct(run_dir: Path) -> float:
    """Std of the measured force (% of f_d) over the last 0.5 s of the engagement window."""
    tr = Trace.load(run_dir)
    t, f, f_d = tr["t"], tr["f_meas"], tr["f_des"]
    t_trav = float(tr.meta["t_traverse_start"])
    sel = (t >= t_trav - 0.5) & (t < t_trav)
    return float(100.0 * np.std(f[sel]) / np.mean(f_d[sel]))


def within(a: float, b: float, floor: float) -> bool:
    return abs(b - a) <= max(REL_TOL * abs(a), floor)


@needs_ur_rtde
@pytest.mark.slow  # not also `realtime`: 2 min of real time, run once (the identify tests beside it run twice)
@pytest.mark.parametrize("name", WORLDS)
def test_a_run_in_the_identified_world_reproduces_the_emulated_run(name, tmp_path):
    hidden = DATA / f"{name}.yaml"
    # the tool's load only where the hidden world has a tool of its own (the poses take ~20 s of real time)
    poses = [] if "tool" in load_world(hidden) else ["--no-poses"]
    rt = Section()
    with unless_frozen(rt):
        _compare_in_the_identified_world(name, hidden, poses, rt, tmp_path)


def _compare_in_the_identified_world(name: str, hidden: Path, poses: list[str], rt: Section, tmp_path: Path) -> None:
    with real_time_section(rt), EmulatorProcess(fresh_host(), "--world", str(hidden), lifetime=150.0) as emu:
        _invoke(["identify", "--backend", "rtde", "--host", emu.host, "--out", str(tmp_path / "id"), *IDENTIFY,
                 *poses, *CLIENT_RT], label=f"{name} identify")
        world = tmp_path / "id" / "world.yaml"
        robot_run(["run", *RUN, "--backend", "rtde", "--host", emu.host, "--world", str(world), *CLIENT_RT],
                  tmp_path / "robot", f"{name} robot run")
        print(f"\n{name}: emulator {emu.find('REALTIME')}")
    _invoke(["run", *RUN, "--world", str(world), "--out", str(tmp_path / "sim")], RUN_DONE, f"{name} sim run")
    real = json.loads((tmp_path / "robot" / "metrics.json").read_text())
    assert real["force_source"] == "measured"  # the robot has no ground truth
    # the same comparison through validate: the emulated run's folder against its scenario in the identified world
    _invoke(["validate", str(tmp_path / "robot"), "--world", str(world), "--out", str(tmp_path / "v")], (0, 1),
            f"{name} validate")
    v = json.loads((tmp_path / "v" / "validation.json").read_text())["metrics"]
    assert v["force_source"] == "measured"
    sim = asdict(compute_metrics(measured_only(Trace.load(tmp_path / "sim"))))  # `run --world`, measured force
    for k in ("overshoot_pct", "settling_time", "rmse", "peak_force_n"):
        assert same(v["real"][k], real[k]) and same(v["sim"][k], sim[k]), k
    # the simulated side as a distribution: seed 0 (run --world above) and SEEDS - 1 more sensor-noise seeds
    runs = [sim] + [sim_metrics(world, seed) for seed in range(1, SEEDS)]
    os_e, st_e = v["real"]["overshoot_pct"], v["real"]["settling_time"]
    os_s = float(np.median([m["overshoot_pct"] for m in runs]))
    st_all = [m["settling_time"] for m in runs]
    st_s = float(np.median([math.inf if x is None else x for x in st_all]))
    noise = hold_noise_pct(tmp_path / "robot")
    os_floor = max(OVERSHOOT_FLOOR_PP, NOISE_SIGMAS * noise)
    t0 = real["t_first_contact"]
    t_det = json.loads((tmp_path / "robot" / "meta.json").read_text())["t_contact_detected"]
    f_d = real["f_desired_at_contact"]
    band = max(SETTLE_REL * f_d, SETTLE_ABS_N)  # metrics' settling band (N)
    settle_defined = (st_e is not None and abs(t0 - t_det) <= CONTACT_AGREE_S
                      and NOISE_SIGMAS * noise / 100.0 * f_d < band)
    os_seeds = ", ".join(f"{m['overshoot_pct']:.2f}" for m in runs)
    print(f"\n{name}: overshoot emulated {os_e:.2f} % / simulated median {os_s:.2f} % of f_d (seeds: "
          f"{os_seeds}; floor {os_floor:.2f} pp from hold noise "
          f"{noise:.2f} %); settling emulated {st_e} s / simulated median {st_s:.3f} s (seeds: "
          f"{', '.join('never' if x is None else f'{x:.3f}' for x in st_all)}); first contact on the measured force "
          f"{t0:.3f} s, detected {t_det:.3f} s; status {v['status']}; rmse {v['real']['rmse']:.3f} / "
          f"{v['sim']['rmse']:.3f} N; peak {v['real']['peak_force_n']:.2f} / {v['sim']['peak_force_n']:.2f} N")
    assert within(os_e, os_s, os_floor), f"{name}: overshoot {os_s:.3f} % against {os_e:.3f} % emulated"
    if settle_defined:
        assert within(st_e, st_s, SETTLE_FLOOR_S), f"{name}: settling {st_s:.3f} s against {st_e:.3f} s emulated"
    else:  # the measured force's noise decides it: the simulated runs must not settle on time either, mostly
        print(f"{name}: settling not compared: on the measured force it starts at a noise crossing of 1 N or never "
              "ends (see the module doc)")
        assert st_e is not None or st_s == math.inf or st_s > 1.0, f"{name}: emulated never settled, sim {st_all}"


def sim_metrics(world: Path, seed: int) -> dict:
    """`run plane -c cfpc --duration 5 --world WORLD --seed SEED`, its metrics on the measured force."""
    scn = load_scenario("plane")
    scn = apply_world(type(scn).model_validate({**scn.model_dump(), "seed": seed, "timing": {
        **scn.timing.model_dump(), "duration": float(RUN[RUN.index("--duration") + 1])}}), world)
    res = run(scn, resolve("cfpc"), None)
    return asdict(compute_metrics(measured_only(res.trace), res.status))


def same(a: float | None, b: float | None) -> bool:
    return (a is None and b is None) or (a is not None and b is not None and abs(a - b) <= 1e-9 * max(1, abs(b)))
