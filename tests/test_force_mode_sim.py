"""UR force_mode on the simulated control box (cfpc_mj.backends.control_box), through the public API:
free space accelerates to the speed limit, contact is made and held, a deviation beyond a limit is a
protective stop, ending force mode snaps back to the motion target, a bad request is never sent."""

from __future__ import annotations

import numpy as np
import pytest

from cfpc_mj import Command, ControlContext, Observation
from cfpc_mj.analysis.metrics import compute_metrics
from cfpc_mj.backends.sim import SimBackend
from cfpc_mj.loop.runner import run
from cfpc_mj.scene.scenario import load_scenario


def _scenario(duration: float, start_height: float = 0.02):
    """The plane; start_height (m): where the path starts above the nominal part (and the motion stays)."""
    s = load_scenario("plane")
    d = s.model_dump()
    d["timing"] = {**d["timing"], "duration": duration}
    d["path"] = {**d["path"], "start_height": start_height}
    return type(s).model_validate(d)


class FreeFall:
    """Force mode along the tool axis for `t_on` s, held at the start height by the motion; then (t_off)
    position control again. shift: the motion target moves this far along x (m) after t_shift (s)."""

    def __init__(self, t_off: float = 1e9, shift: float = 0.0, t_shift: float = 1e9, wrench: float | None = None,
                 speed: float = 0.05) -> None:
        self.t_off, self.shift, self.t_shift, self.wrench, self.speed = t_off, shift, t_shift, wrench, speed

    def reset(self, ctx: ControlContext) -> None:
        self.h0 = ctx.scenario.path.start_height

    def step(self, obs: Observation) -> Command:
        cmd = Command.along_normal(obs, self.h0)
        if obs.t >= self.t_shift:
            cmd = Command(cmd.pos + np.array([self.shift, 0.0, 0.0]), cmd.rot)
        if obs.t >= self.t_off:
            return cmd
        f = obs.f_d if self.wrench is None else self.wrench
        return Command.force_mode(obs, wrench=(0.0, 0.0, f, 0.0, 0.0, 0.0), pos=cmd.pos, rot=cmd.rot,
                                  limits=(0.005, 0.005, self.speed, 0.17, 0.17, 0.17), damping=0.0,
                                  gain_scaling=1.0)


def _z_speed(trace) -> np.ndarray:
    z = trace["tcp_pos"][:, 2]
    return -np.gradient(z, trace["t"])


def test_free_space_accelerates_to_the_speed_limit_and_not_beyond():
    # the path starts 0.1 m above the part and the motion stays there: nothing to push on for the 3 s
    scn = _scenario(3.0, start_height=0.1)
    r = run(scn, FreeFall(speed=0.02))
    assert r.status == "ok", r.reason
    v = _z_speed(r.trace)
    # the limit caps the commanded speed; the arm's actual speed follows it through its servo (a few % over)
    assert v.max() < 0.02 * 1.1
    assert np.median(v[-250:]) == pytest.approx(0.02, rel=0.05)  # and it gets there in free space
    assert compute_metrics(r.trace, r.status).status == "no-contact"  # and never touched: not ok


def test_contact_is_made_and_the_force_is_held_near_the_set_point():
    scn = _scenario(8.0)
    r = run(scn, FreeFall(speed=0.01))
    assert r.status == "ok", r.reason
    f = r.trace["f_true"]
    assert np.max(f) > 1.0
    t = r.trace["t"]
    late = t > t[np.argmax(f > 1.0)] + 3.0
    assert np.count_nonzero(late) > 250
    assert np.mean(f[late]) == pytest.approx(10.0, abs=1.5)  # the robot's own law holds the set force


def test_a_deviation_beyond_the_limit_is_a_protective_stop_with_the_trace_kept():
    scn = _scenario(3.0, start_height=0.1)
    r = run(scn, FreeFall(shift=0.02, t_shift=0.5))  # the programmed pose jumps 20 mm along x: limit 5 mm
    assert r.status == "protective-stop"
    assert "deviated" in r.reason and "x" in r.reason
    assert 0.5 <= r.trace["t"][r.trace.n - 1] < 1.0  # stopped at the jump, the ticks before it kept
    assert compute_metrics(r.trace, r.status).status != "ok"


def test_ending_force_mode_snaps_back_to_the_motion_target():
    scn = _scenario(3.0, start_height=0.1)
    be = SimBackend(scn)
    r = run(scn, FreeFall(t_off=2.0, speed=0.05), backend=be)
    assert r.status == "ok", r.reason
    t, z, z_cmd = r.trace["t"], r.trace["tcp_pos"][:, 2], r.trace["cmd_pos"][:, 2]
    at_off = np.searchsorted(t, 2.0)
    assert z_cmd[at_off] - z[at_off] > 0.01  # force mode took the tool well below the motion
    assert abs(z[-1] - z_cmd[-1]) < 1e-3  # back on the motion target once it ended
    assert any("force mode off" in e for e in be.events)


@pytest.mark.parametrize("wrench", [float("nan"), 1000.0])
def test_a_bad_wrench_is_refused_before_it_is_sent(wrench):
    scn = _scenario(1.0)
    be = SimBackend(scn)
    r = run(scn, FreeFall(wrench=wrench), backend=be)
    assert r.status == "unstable"
    assert "invalid force mode" in r.reason and "not sent" in r.reason
    assert not any("force mode on" in e for e in be.events)  # the robot never saw it


def test_the_built_in_ur_force_mode_controller_is_judged_like_any_other():
    scn = _scenario(4.0)
    r = run(scn, "ur-force-mode")
    m = compute_metrics(r.trace, r.status)
    assert r.trace.meta["controller"]["name"] == "ur-force-mode"
    # whatever it does, the verdict follows the common rules: an impact over 1.5 f_d is not ok
    if m.peak_force_n > 1.5 * 10.0:
        assert m.status != "ok"


def test_the_law_constants_have_one_value():
    # the scenario schema's defaults (what the simulation runs) are the law's own defaults
    from cfpc_mj.robot.force_mode import ForceModeParams
    from cfpc_mj.scene.scenario import ForceModeCfg

    law = ForceModeParams()
    for name, value in ForceModeCfg().model_dump().items():
        assert getattr(law, name) == value, name


def test_the_committed_validation_table_is_what_the_cell_gives_today():
    """docs/ur-force-mode.md's table comes from benchmarks/force_mode_fit.json: one of its runs again, in the
    committed jku-sensor cell at the committed constants, gives the same simulated signatures."""
    import json
    from pathlib import Path

    from cfpc_mj.analysis.signatures import signatures
    from cfpc_mj.analysis.validation import sim_recording
    from cfpc_mj.controllers.registry import resolve

    fit = json.loads((Path(__file__).resolve().parent.parent / "benchmarks" / "force_mode_fit.json").read_text())
    row = next(r for r in fit["runs"] if r["case"].startswith("jku-sensor-100N-gain1"))
    s = load_scenario("jku-sensor")
    d = s.model_dump()
    d["timing"] = {**d["timing"], "duration": 8.0}  # as the identification ran it
    scn = type(s).model_validate(d)
    assert scn.surface.k_e == fit["k_e"]["sensor"] and scn.robot.force_mode.k0_lin == fit["k0_lin"]
    res = run(scn, resolve("ur-force-mode", {"gain_scaling": "1", "damping": "0", "speed_limit": "0.1"}), "f100")
    rec = sim_recording(res.trace)
    sim = signatures(rec.t, rec.force, rec.f_desired)
    assert sim["peak_N"] == pytest.approx(row["sim"]["peak_N"], rel=1e-9)
    assert sim["f_dom_Hz"] == pytest.approx(row["sim"]["f_dom_Hz"], rel=1e-9)


def test_the_tuned_preset_is_the_committed_search_s_best():
    import json
    from pathlib import Path

    from cfpc_mj.controllers.registry import resolve

    best = json.loads((Path(__file__).resolve().parent.parent / "benchmarks" / "ur_force_mode_tuning.json")
                      .read_text())["best"]
    p = resolve("ur-force-mode-tuned").params()
    assert (p.gain_scaling, p.damping, p.speed_limit) == (best["gain_scaling"], best["damping"], best["speed_limit"])


def test_a_cb3_control_box_runs_force_mode_at_125_hz():
    """CB3 (robot profile ur5-cb3): the control box cycles at 125 Hz, the law integrates over its 8 ms
    cycle, and the force is still made and held (a slower loop, the same documented law)."""
    s = _scenario(8.0)
    d = s.model_dump()
    d["robot"] = {"profile": "ur5-cb3"}
    d["timing"] = {**d["timing"], "control_rate": 125.0}
    scn = type(s).model_validate(d)
    assert scn.robot.cycle_hz == 125.0
    r = run(scn, FreeFall(speed=0.01))
    assert r.status == "ok", r.reason
    assert np.median(np.diff(r.trace["t"])) == pytest.approx(0.008)
    f, t = r.trace["f_true"], r.trace["t"]
    late = t > t[np.argmax(f > 1.0)] + 3.0
    assert np.count_nonzero(late) > 60
    assert np.mean(f[late]) == pytest.approx(10.0, abs=1.5)
