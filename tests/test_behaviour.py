"""Closed-loop behaviour on the simulated cell: the paper's claims as refined by the 1-D study.

Overshoot is judged on the true contact force (20 ms average), constant 10 N profile, 500 Hz.
The careful HFPC (debounced, bumpless) also stays under 2% here: the claim "HFPC clearly larger"
holds against the naive HFPC (force law running from t = 0 around the nominal surface), which is
what is asserted; the careful one is reported in the README and the benchmark.
"""

import functools

import numpy as np
import pytest

from cfpc_mj.analysis.metrics import compute_metrics
from cfpc_mj.controllers.force_position import compose
from cfpc_mj.loop.runner import contact_threshold, default_controller, run
from cfpc_mj.scene.scenario import builtin_names, load_scenario

# the idealised (paper's) world; the `-ur5e` scenarios are a harder world where CFPC may fail (docs/world-profiles.md).
# The parts from files (casting, blade) are beyond the paper: their true part is tilted so that it falls
# away from the nominal along the path, where CFPC's held reference lifts the tool off (docs/surfaces.md);
# tests/test_surfaces.py holds the careful controllers to contact on them.
SURFACES = [n for n in builtin_names()
            if load_scenario(n).robot.profile == "ideal" and load_scenario(n).sensor.profile is None
            and load_scenario(n).surface.kind not in ("heightfield", "mesh")]
#: the quick run (-m "not slow") judges the claims on the plane; every other surface runs in the full suite
SURFACE_PARAMS = [s if s == "plane" else pytest.param(s, marks=pytest.mark.slow) for s in SURFACES]


@functools.cache
def _metrics(surface: str, controller: str, profile: str = "constant"):
    scn = load_scenario(surface)
    r = run(scn, default_controller(scn, controller), profile)
    return r.status, compute_metrics(r.trace, r.status)


@pytest.mark.parametrize("surface", SURFACE_PARAMS)
def test_cfpc_overshoot_below_two_percent_and_naive_hfpc_far_above(surface):
    status, cfpc = _metrics(surface, "cfpc")
    assert status == "ok"
    assert cfpc.overshoot_pct < 2.0
    assert cfpc.contact_losses == 0
    _, naive = _metrics(surface, "hfpc-naive")
    assert naive.overshoot_pct > 10 * max(cfpc.overshoot_pct, 1.0)


@pytest.mark.parametrize("surface", SURFACE_PARAMS)
def test_cfpc_settles_no_slower_than_careful_hfpc_at_similar_overshoot(surface):
    _, cfpc = _metrics(surface, "cfpc")
    _, hfpc = _metrics(surface, "hfpc")
    assert cfpc.settling_time is not None and hfpc.settling_time is not None
    assert cfpc.overshoot_n <= hfpc.overshoot_n + 0.2  # 0.2 N: the noise floor of the comparison
    assert cfpc.settling_time <= 1.15 * hfpc.settling_time


@pytest.mark.parametrize("surface", ["plane", pytest.param("curved", marks=pytest.mark.slow)])
def test_variable_profile_is_tracked(surface):
    status, m = _metrics(surface, "cfpc", "variable")
    assert status == "ok"
    assert m.contact_losses == 0
    assert m.rmse_traverse < 2.0  # N, 5-30 N profile; bandwidth-limited lag, see README


def _short(scn_name: str, **surface):
    base = load_scenario(scn_name)
    d = base.model_dump()
    d["surface"].update(surface)
    d["timing"]["duration"] = 6.0
    d["path"]["dwell"] = 3.0
    return type(base).model_validate(d)


def test_adaptive_impedance_zero_steady_state_error_fixed_does_not():
    scn = _short("plane", k_e_nominal_factor=3.0)  # the controller's k_e is 3x off
    adaptive = default_controller(scn, "cfpc")
    fixed = compose(adaptive, force_law="impedance")
    m_a = compute_metrics(run(scn, adaptive).trace)
    m_f = compute_metrics(run(scn, fixed).trace)
    assert abs(m_a.steady_state_error) < 0.1
    assert abs(m_f.steady_state_error) > 1.0


@pytest.mark.slow  # three 6 s runs; the quick run has bench's determinism (tests/test_bench.py)
def test_same_seed_same_metrics_bit_for_bit():
    scn = _short("slope")
    a = run(scn, default_controller(scn, "cfpc"))
    b = run(scn, default_controller(scn, "cfpc"))
    for key in ("f_true", "f_meas", "q_cmd"):
        assert np.array_equal(a.trace[key], b.trace[key])
    assert compute_metrics(a.trace).to_json() == compute_metrics(b.trace).to_json()
    other = type(scn).model_validate({**scn.model_dump(), "seed": 7})
    c = run(other, default_controller(other, "cfpc"))
    assert not np.array_equal(a.trace["f_meas"], c.trace["f_meas"])


def test_control_at_125_hz_works():
    base = _short("plane")
    d = base.model_dump()
    d["timing"]["control_rate"] = 125.0
    d["path"]["approach_speed"] = 0.0075
    d["timing"]["duration"] = 7.0
    scn = type(base).model_validate(d)
    r = run(scn, default_controller(scn, "cfpc"))
    m = compute_metrics(r.trace, r.status)
    assert r.status == "ok" and r.trace.n == 7 * 125
    assert m.overshoot_pct < 5.0 and abs(m.steady_state_error) < 0.3


def test_contact_threshold_rises_with_sensor_noise_so_noise_never_triggers_it():
    base = _short("plane")
    d = base.model_dump()
    d["sensor"].update(noise_force=1.0, noise_torque=0.025)  # 5x the default noise
    scn = type(base).model_validate(d)
    assert contact_threshold(scn) > 1.0  # 5 sigma of the filtered noise
    assert contact_threshold(base) == 1.0  # default noise: the 1 N floor
    r = run(scn, "cfpc")
    m = compute_metrics(r.trace, r.status)
    assert r.trace.meta["t_contact_detected"] >= m.t_first_contact - 0.01  # not before the tool touches
    # At 5x the noise the true force ripples by a few tenths of a newton (the controller acts on the
    # filtered noise): 2.5-3.3 % for CFPC and HFPC alike with a 0.5 s zeroing window. (It read 0 %
    # with the old 50 ms window only because that seed's zeroing error biased the force low.)
    assert m.overshoot_pct < 5.0 and m.contact_losses == 0 and m.peak_force_n < 11.0


@pytest.mark.slow  # two full runs in the UR5e world
def test_forced_false_trigger_cfpc_limit_cycles_and_the_robust_variant_recovers():
    """A contact threshold far inside the noise (f_on 1.5 N on the UR5e's 3.5 N built-in sensor)
    latches in free space. The paper-faithful CFPC then holds its reference in the air and the weight
    loop limit-cycles (realism notes: peaks of 40-60 N, repeated losses); cfpc-robust releases the
    false contact after 50 ms without force, re-approaches from where it is, and holds the force."""
    from cfpc_mj.controllers.registry import resolve

    scn = load_scenario("plane-ur5e")
    paper = compute_metrics(*_run_status(scn, resolve("cfpc", {"f_on": 1.5})))
    robust_run = run(scn, resolve("cfpc-robust", {"f_on": 1.5}))
    robust = compute_metrics(robust_run.trace, robust_run.status)
    assert paper.status == "degraded" and paper.contact_losses > 5 and paper.peak_force_n > 30.0
    assert robust.status == "ok" and robust.contact_losses == 0 and robust.peak_force_n < 15.0
    # the robust run did release: its contact channel went 1 -> 0 before the tool touched
    contact = robust_run.trace["contact"]
    assert np.any(np.diff(contact) < 0)
    assert robust_run.trace.meta["t_contact_detected"] >= robust.t_first_contact - 0.05


def _run_status(scn, ctrl):
    r = run(scn, ctrl)
    return r.trace, r.status


@pytest.mark.slow  # two full runs on the stepped surface
def test_feed_override_climbs_an_unknown_step_slowly_instead_of_pushing_into_it():
    """The 2 mm unknown step: with the same force law, cfpc-robust's force-controlled feed (slow the
    traverse while the force is over the desired one) lowers the peak, and pays for it in path lag, which the trace
    (s_lag) and the metrics (tangential_max) show; the controller is never ahead of the reference."""
    from cfpc_mj.controllers.registry import resolve

    scn = load_scenario("stepped")
    fixed_feed = run(scn, resolve("cfpc-robust", {"feed_override": False}))
    feed = run(scn, resolve("cfpc-robust"))
    m0, m1 = compute_metrics(fixed_feed.trace, fixed_feed.status), compute_metrics(feed.trace, feed.status)
    assert m0.peak_force_n > 20.0  # the step pushed into at the path's speed
    assert m1.peak_force_n < m0.peak_force_n - 4.0
    lag = feed.trace["s_lag"]
    assert np.nanmin(lag) >= -1e-12 and np.nanmax(lag) > 0.005
    assert m1.tangential_max > 0.005 > m0.tangential_max
    assert "s_lag" not in fixed_feed.trace.data  # feed off: the reference's place, no channel for it


def test_slope_learning_follows_the_unknown_step_edge_and_stays_flat_on_the_plate():
    """cfpc-robust learns the true surface's slope against the nominal (the command height against its
    own path coordinate over 3 mm of feed) and feeds it forward: on the flat plate before the step the
    learned slope is ~0 (the built-in sensor's noise moves it by a few hundredths); climbing the 2 mm
    edge with the 50 mm spherical disc face (ramp slope 0.29 at first touch, 14 mm before the edge,
    falling to 0 over it) it is positive and of that size (it also counts the climb made while the feed
    stood still, so it may run a little above the geometric slope); and the step's peak is lower than
    with the same controller without it (UR5e world, seed 0)."""
    from cfpc_mj.controllers.registry import resolve

    scn = load_scenario("stepped-ur5e")
    with_slope = run(scn, resolve("cfpc-robust"))
    without = run(scn, resolve("cfpc-robust", {"slope_window": None}))
    tr = with_slope.trace
    x = tr["tcp_pos"][:, 0] - scn.surface.origin[0]  # along the path (m); the edge is at x = 0
    traverse = np.asarray(tr["phase"]) == 2
    flat = traverse & (x < -0.02)
    climb = traverse & (x > -0.012) & (x < -0.004)
    assert flat.sum() > 100 and climb.sum() > 100
    assert np.max(np.abs(tr["slope"][flat])) < 0.06
    assert 0.08 < np.median(tr["slope"][climb]) < 0.35
    assert np.max(tr["slope"]) <= 0.4
    m1, m0 = compute_metrics(tr, with_slope.status), compute_metrics(without.trace, without.status)
    assert m1.peak_force_n < m0.peak_force_n - 1.0
    assert m1.contact_losses == 0 and "slope" not in without.trace.data  # off: no channel for it


def test_tilt_cue_slows_the_feed_at_the_edge_before_the_normal_force_has_grown():
    """At the unknown step's edge the contact force tilts against the feed (the edge pushes the tool
    back) before the normal force has risen: with feed_tilt_start the feed slows earlier there than on
    the force excess alone, and the run is ok (peak under 1.5 f_d; here, with the paper's quiet sensor,
    the cue does not lower the peak: its gain is in the noisy, lagging cells of the noise x lag grid,
    benchmarks/noise-lag/); on the plate before the edge it stays at full
    speed (the paper's sensor, seed 0; under the UR5e's built-in sensor the noise slows the feed on the
    plate too, to 73 % on average, a cost the metrics' tangential_max shows)."""
    from cfpc_mj.controllers.registry import resolve

    scn = load_scenario("stepped")
    runs = {k: run(scn, resolve("cfpc-robust", v)) for k, v in (("tilt", {}), ("force", {"feed_tilt_start": None}))}

    def first_slowdown(tr) -> float:
        x = tr["tcp_pos"][:, 0] - scn.surface.origin[0]
        i = np.nonzero((np.asarray(tr["phase"]) == 2) & (x > -0.016) & (tr["feed"] < 0.9))[0][0]
        return float(tr["t"][i])

    tr = runs["tilt"].trace
    x = tr["tcp_pos"][:, 0] - scn.surface.origin[0]
    plate = (np.asarray(tr["phase"]) == 2) & (x < -0.025) & (tr["t"] > tr["t"][np.argmax(tr["phase"] == 2)] + 0.5)
    assert plate.sum() > 100 and np.mean(tr["feed"][plate] > 0.99) > 0.95
    assert first_slowdown(tr) < first_slowdown(runs["force"].trace) - 0.004
    m = {k: compute_metrics(r.trace, r.status) for k, r in runs.items()}
    assert m["tilt"].peak_force_n < 15.0 and m["tilt"].contact_losses == 0 and m["tilt"].status == "ok"


def test_command_on_surface_at_the_reference_is_along_normal():
    """Command.on_surface(surface, obs.s, h) is the pose Command.along_normal(obs, h) gives."""
    from cfpc_mj.api import Command
    from cfpc_mj.loop.runner import nominal_surface
    from cfpc_mj.scene.path import tool_rotation

    for name in ("plane", "slope", "curved"):
        surf = nominal_surface(load_scenario(name))
        for s in (-0.05, 0.0, 0.04):
            cmd = Command.on_surface(surf, s, 0.003)
            np.testing.assert_allclose(cmd.pos, surf.point(s) + 0.003 * surf.normal(s), atol=1e-15)
            np.testing.assert_allclose(cmd.rot, tool_rotation(surf, s), atol=1e-12)
