"""The five field controllers (cfpc_mj/controllers/field.py, issue 22 item 1): parameter checks, each law
against one hand-computed tick, its static equilibrium on a spring surface, the RLS spring estimate on
noise-free data, and one short closed-loop run per controller on the idealised plane (ok, < 2 % overshoot)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from cfpc_mj.api import ControlContext, Observation, ToolInfo
from cfpc_mj.controllers import field as fc
from cfpc_mj.controllers.field_impedance import CommandSpring
from cfpc_mj.controllers.registry import resolve

DT = 0.002
NAMES = ("force-pi", "parallel", "impedance-ref", "adaptive-impedance", "admittance-est")


class Plane:
    """The nominal surface z = 0, normal +z, path along +x."""

    def point(self, s):
        return np.array([s, 0.0, 0.0])

    def normal(self, s):
        return np.array([0.0, 0.0, 1.0])

    def tangent(self, s):
        return np.array([1.0, 0.0, 0.0])


def _ctx(threshold: float = 1.0) -> ControlContext:
    scenario = SimpleNamespace(path=SimpleNamespace(approach_speed=0.01, traverse_speed=0.02))
    return ControlContext(DT, Plane(), 6.0e4, 120.0, threshold, 0.05, 10.0, ToolInfo(1.0, (0, 0, 0.05), 0.05),
                          scenario)


def _obs(t: float, f: float, h_ref: float, tcp=(0.0, 0.0, 0.0), f_d: float = 10.0, friction: float = 0.0,
         phase: str = "approach") -> Observation:
    wrench_world = np.array([friction, 0.0, f, 0.0, 0.0, 0.0])  # the surface pushes the tool along +z (= n)
    return Observation(t, DT, f, f_d, wrench_world, wrench_world, np.asarray(tcp, dtype=float), np.eye(3),
                       np.zeros(3), np.array([0.0, 0.0, h_ref]), np.eye(3), (0.0, 0.0, 0.0), (0.0, 0.0, 1.0),
                       h_ref, 0.0, phase, np.zeros(6), np.zeros(6))


def _two_ticks(ctrl, f_touch: float = 4.0, **kw):
    """Tick 1 in free space at h_ref = 0 (below the guard: the command stays at the path's 0), tick 2 at
    f_touch (debounce 1: contact latches and the law takes its first step). Returns both commands."""
    ctrl.reset(_ctx())
    c1 = ctrl.step(_obs(0.0, 0.0, 0.0))
    c2 = ctrl.step(_obs(DT, f_touch, 0.0, **kw))
    return c1, c2


# -- parameters ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_registered_with_documented_units_and_a_description_from_the_params(name):
    cls, params, describe = fc.FIELD_PRESETS[name]
    desc = describe(params)
    spec = resolve(name)
    assert spec.params_type is cls.Params and spec.defaults == params == cls.Params()
    assert spec.description == desc
    for field, _, _, doc in spec.describe_params():
        assert doc.startswith("["), f"{name}.{field} has no '(unit):' in its docstring"
    ctrl = spec.build()
    assert isinstance(ctrl, cls)
    # the description's numbers come from the params: change one, the text follows
    first = spec.describe_params()[0][0]
    assert f"{getattr(params, first):g}" in desc


@pytest.mark.parametrize("params_type, field, value", [
    (fc.ForcePIParams, "kp", 0.0), (fc.ForcePIParams, "ki", -1e-4), (fc.ForcePIParams, "i_band", -1.0),
    (fc.ForcePIParams, "v_max", math.nan), (fc.ForcePIParams, "approach_speed", 0.5),
    (fc.ParallelParams, "kf", -1e-5), (fc.ParallelParams, "ki", 0.0), (fc.ParallelParams, "guard_height", -0.001),
    (fc.ImpedanceRefParams, "b", -1.0), (fc.ImpedanceRefParams, "lam", 1.5), (fc.ImpedanceRefParams, "tau_r", -0.1),
    (fc.ImpedanceRefParams, "lag_s", 2.0), (fc.ImpedanceRefParams, "k_min_ratio", 2.0),
    (fc.AdaptiveImpedanceParams, "m", 0.0), (fc.AdaptiveImpedanceParams, "eta", -0.1),
    (fc.AdaptiveImpedanceParams, "debounce", 0),
    (fc.AdmittanceEstParams, "zeta", 0.5), (fc.AdmittanceEstParams, "omega", 0.0),
    (fc.AdmittanceEstParams, "k_e_prior", -1.0),
])
def test_out_of_range_parameters_are_refused_naming_the_field(params_type, field, value):
    with pytest.raises(ValueError, match=field):
        params_type(**{field: value})


# -- one tick of each law, by hand -------------------------------------------------------------------
def test_force_pi_one_tick_by_hand():
    p = fc.ForcePIParams(kp=4e-4, ki=4e-4, i_band=1.0, debounce=1)
    ctrl = fc.ForcePI(p)
    c1, c2 = _two_ticks(ctrl, 4.0)
    assert c1.contact is False and c2.contact is True
    # e = 10 - 4 = 6 N, outside the 1 N band: no integration; v = 4e-4 * 6 = 2.4e-3 m/s; h = 0 - 2.4e-3 * 0.002
    assert c2.pos[2] == pytest.approx(-4.8e-6, rel=1e-12)
    c3 = ctrl.step(_obs(2 * DT, 9.5, 0.0))
    # e = 0.5 N, inside the band: I = 0.5 * 0.002 = 1e-3 N s; v = 4e-4 * 0.5 + 4e-4 * 1e-3 = 2.004e-4 m/s
    assert ctrl.i_f == pytest.approx(1e-3)
    assert c3.pos[2] == pytest.approx(-4.8e-6 - 2.004e-4 * 0.002, rel=1e-12)


def test_parallel_one_tick_by_hand_is_a_world_frame_three_vector():
    p = fc.ParallelParams(kf=2e-5, ki=1e-3, debounce=1)
    ctrl = fc.ParallelForcePosition(p)
    c1, c2 = _two_ticks(ctrl, 4.0, friction=0.5)
    # free space: x_c = x_d, the path's reference (0, 0, 0): neither term acts before contact
    np.testing.assert_allclose(c1.pos, [0.0, 0.0, 0.0], atol=1e-15)
    # contact, F = (0.5, 0, 4): e = (0.5, 0, -6) N; bumpless: x_d's height = 0 - K_F e.n = +1.2e-4 m
    # I = e * 0.002 = (1e-3, 0, -1.2e-2) N s; x_F = 2e-5 e + 1e-3 I = (1e-5 + 1e-6, 0, -1.2e-4 - 1.2e-5) m
    # x_c = (0, 0, 1.2e-4) + x_F = (1.1e-5, 0, -1.2e-5): along the normal only the integral's first step
    np.testing.assert_allclose(c2.pos, [1.1e-5, 0.0, -1.2e-5], rtol=1e-9, atol=1e-18)
    np.testing.assert_allclose(c2.values["e_f"], [0.5, 0.0, -6.0])


def test_impedance_ref_one_tick_by_hand():
    p = fc.ImpedanceRefParams(m=0.5, b=2400.0, k=5e4, lag_s=0.0, tau_r=0.05, k_e_prior=6e4, debounce=1)
    ctrl = fc.ImpedanceRef(p)
    _, c2 = _two_ticks(ctrl, 4.0)
    # first sample: depth 0 (the command), 4 N: k_e_hat = 6e4 N/m (the prior), x_e_hat = 0 - 4 / 6e4 m
    assert ctrl.est.k_e == pytest.approx(6e4)
    assert ctrl.est.x_e == pytest.approx(-4 / 6e4)
    # r = x_e_hat + f_d (1/k_e_hat + 1/k) = -6.667e-5 + 10 (1/6e4 + 1/5e4) = 3.0e-4 m; e = x_c - r = -3e-4
    assert ctrl.r == pytest.approx(3.0e-4, rel=1e-9)
    # e' = (-f - k e + m e'/dt) / (m/dt + b + k dt) = (-4 + 15) / (250 + 2400 + 100) = 0.004 m/s
    # e = -3e-4 + 0.002 * 0.004 = -2.92e-4; x_c = r + e = 8e-6 m, h = -8e-6
    assert ctrl.de == pytest.approx(0.004, rel=1e-9)
    assert c2.pos[2] == pytest.approx(-8e-6, rel=1e-6)


def test_adaptive_impedance_one_tick_by_hand_and_its_sign():
    p = fc.AdaptiveImpedanceParams(m=0.5, b=2400.0, eta=0.002, debounce=1)
    ctrl = fc.AdaptiveImpedance(p)
    _, c2 = _two_ticks(ctrl, 4.0)
    # Phi(t0) = 0; e' = (f - f_d - b Phi + m e'/dt) / (m/dt + b) = (4 - 10) / (250 + 2400) = -2.2642e-3 m/s
    de1 = -6.0 / 2650.0
    assert c2.pos[2] == pytest.approx(DT * de1, rel=1e-12)  # h_r = 0: a force short of f_d moves the tool in
    c3 = ctrl.step(_obs(2 * DT, 5.0, 0.0))
    # Phi = 0 + eta (f_d - f)(t - T) / b = 0.002 * 6 / 2400 = 5e-6 m/s (eta at 500 Hz, dt 2 ms: unscaled)
    assert ctrl.phi == pytest.approx(5e-6)
    de2 = (5.0 - 10.0 - 2400.0 * 5e-6 + 0.5 * de1 / DT) / 2650.0
    assert c3.pos[2] == pytest.approx(DT * (de1 + de2), rel=1e-12)
    assert de2 < 0 and ctrl.phi > 0  # a persistent shortfall grows Phi and pushes further in


def test_admittance_est_one_tick_by_hand_gains_from_the_estimate():
    p = fc.AdmittanceEstParams(omega=10.0, zeta=1.0, lag_s=0.0, k_e_prior=6e4, debounce=1)
    ctrl = fc.AdmittanceEst(p)
    _, c2 = _two_ticks(ctrl, 4.0)
    # k_e_hat = 6e4 N/m: m = 6e4 / 10^2 = 600 kg, b = 2 * 1 * 6e4 / 10 = 1.2e4 N s/m
    assert c2.values["m_adm"] == pytest.approx(600.0) and c2.values["b_adm"] == pytest.approx(1.2e4)
    # v = (m v/dt + f_d - f) / (m/dt + b) = 6 / (3e5 + 1.2e4) m/s; h = -v dt
    assert c2.pos[2] == pytest.approx(-DT * 6.0 / 312000.0, rel=1e-12)


# -- static equilibrium on a spring surface -------------------------------------------------------------
def _spring_run(ctrl, k_e: float = 2.0e4, x_e: float = 0.001, f_d: float = 10.0, ticks: int = 6000,
                friction: float = 0.0) -> list[float]:
    """The law against f = k_e max(0, x - x_e) (x: depth of the last command, m; an exact servo one tick
    late), the path's reference descending from 2 mm at 10 mm/s to -10 mm. Returns the force per tick."""
    ctrl.reset(_ctx())
    pos, forces = np.array([0.0, 0.0, 0.002]), []
    for i in range(ticks):
        t = i * DT
        f = k_e * max(0.0, -pos[2] - x_e)
        h_ref = max(0.002 - 0.01 * t, -0.01)
        cmd = ctrl.step(_obs(t, f, h_ref, tcp=pos, f_d=f_d, friction=friction * (f > 0)))
        pos = np.asarray(cmd.pos, dtype=float)
        forces.append(f)
    return forces


@pytest.mark.parametrize("name", NAMES)
def test_fixed_point_on_a_spring_surface_is_the_desired_force(name):
    # adaptive-impedance: its slow Phi (eta 1e-4 at 500 Hz) takes ~40 s of simulated time to unwind the
    # engagement's force-error area (10.03 N after 12 s on 10 kN/m); the fixed point is the same
    ticks = 20000 if name == "adaptive-impedance" else 6000
    for k_e in (1.0e4, 3.0e4):  # softer and stiffer than the prior's 6e4 / 3 of the benchmark's plane
        forces = _spring_run(resolve(name).build(), k_e=k_e, ticks=ticks)
        assert max(forces[:200]) == 0.0  # the surface at 1 mm depth: no force at the start
        assert forces[-1] == pytest.approx(10.0, abs=0.02), f"{name} on k_e = {k_e:g}"
        assert abs(forces[-1] - forces[-200]) < 0.01  # at rest


def test_spring_estimator_recovers_k_e_and_x_e_from_noise_free_data():
    k_e, x_e = 2.0e4, 0.004  # the benchmark plane's surface: 20 kN/m, 4 mm below the nominal
    for lam in (1.0, 0.99):
        est = fc.SpringEstimator(6.0e4, lam, 6.0e3, 6.0e5)  # the prior 3x too stiff
        for x in np.linspace(x_e + 5e-5, x_e + 8e-4, 300):
            est.update(float(x), k_e * (x - x_e))
        assert est.k_e == pytest.approx(k_e, rel=0.01)
        assert est.x_e == pytest.approx(x_e, rel=0.01)
        assert abs(est.x_e - x_e) < 1e-6  # a micrometre, against a 0.75 mm excursion


def test_rls_recovers_a_linear_model_and_keeps_its_covariance_bounded_at_rest():
    rng = np.random.default_rng(0)
    theta = np.array([3.0, -2.0])
    rls = fc.RLS(np.zeros(2), np.eye(2) * 100.0, 0.98)
    for _ in range(200):
        phi = np.array([rng.uniform(-1, 1), 1.0])
        rls.update(phi, float(phi @ theta))
    np.testing.assert_allclose(rls.theta, theta, rtol=1e-4)  # what is left of the prior: 0.98^200 of it
    for _ in range(2000):  # no excitation: forgetting alone would blow P up by 0.98^-2000
        rls.update(np.array([0.3, 1.0]), float(np.array([0.3, 1.0]) @ theta))
    assert np.trace(rls.P) <= 200.0 + 1e-9
    np.testing.assert_allclose(rls.theta, theta, rtol=1e-4)


def test_command_spring_pairs_each_force_with_the_command_lag_s_before():
    p = fc.AdmittanceEstParams(lag_s=3 * DT)
    spring = CommandSpring(p, 6e4, DT)
    for h in (-0.001, -0.002, -0.003, -0.004, -0.005):
        spring.command(h)
    spring.update(7.0)  # held: the last 4 commands; the oldest is 3 ticks before the last
    assert spring.est.x0 == pytest.approx(0.002)


# -- closed loop on the idealised plane --------------------------------------------------------------------
@pytest.mark.parametrize("name", NAMES)
def test_holds_10_n_on_the_plane_without_overshoot(name):
    from cfpc_mj.experiments.bench import Case, run_case

    # 5 s: guarded contact at ~3.15 s, the dwell's 1.5 s, the start of the traverse
    r = run_case(Case("plane", "constant", name, 0, duration=5.0))
    assert r.status == "ok", r.reason
    assert r.metrics["overshoot_pct"] < 2.0
    assert r.metrics["contact_losses"] == 0
    assert abs(r.metrics["steady_state_error"]) < 0.3
