"""Impedance and admittance force tracking from the field: reference adaptation (Seraji and Colbaugh),
adaptive impedance (Jung, Hsia and Bonitz) and admittance with online stiffness estimation (Roveda et al.).

All 1-D along the nominal normal, tangential axes following the path, the guarded approach of
field_base.py before contact. Heights h (m) along the nominal outward normal (up positive), depths
x = -h (m, into the part); forces compressive (N, > 0 pressing); world frame, m, s, N.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from cfpc_mj.api import Command, Observation
from cfpc_mj.controllers.field_base import (
    GuardedApproach,
    SpringEstimator,
    check_approach,
    check_positive,
)

#: Control rate (Hz) at which AdaptiveImpedance's eta is given (scaled by REF_RATE * dt at other
#: rates, so that the adaptation's continuous rate eta / T stays the same), as the built-in CFPC's beta.
REF_RATE = 500.0


def _check_estimator(p: object) -> None:
    if not 0 < p.lam <= 1:
        raise ValueError(f"lam must be in (0, 1] (RLS forgetting factor per tick), got {p.lam}")
    if not (math.isfinite(p.lag_s) and 0 <= p.lag_s <= 0.5):
        raise ValueError(f"lag_s must be in [0, 0.5] s, got {p.lag_s}")
    if p.k_e_prior is not None:
        check_positive(p, "k_e_prior")
    if not 0 < p.k_min_ratio <= 1 <= p.k_max_ratio or not math.isfinite(p.k_max_ratio):
        raise ValueError(f"k_min_ratio must be in (0, 1] and k_max_ratio finite and >= 1, got "
                         f"{p.k_min_ratio}, {p.k_max_ratio}")


class CommandSpring:
    """The spring estimate the estimator-based laws use: SpringEstimator on the force against the depth
    of the command lag_s earlier, in command space. The servo's own offset and compliance (in the
    idealised world the TCP sits ~0.3 mm below its command in free space, ~0.17 mm at 12 N) then belong
    to the estimated spring, which is the relation the law acts through; the measured TCP would leave
    that offset as a force error (26 % overshoot and +2.6 N off on the plane, measured)."""

    def __init__(self, p: object, k_e_nominal: float, dt: float) -> None:
        k0 = p.k_e_prior if p.k_e_prior is not None else k_e_nominal
        self.est = SpringEstimator(k0, p.lam, p.k_min_ratio * k0, p.k_max_ratio * k0)
        self.hist: deque[float] = deque(maxlen=max(0, int(round(p.lag_s / dt))) + 1)

    def command(self, h: float) -> None:
        """Record this tick's command height h (m)."""
        self.hist.append(-h)

    def update(self, f: float) -> None:
        """One force sample f (N) against the recorded command lag_s ago (the oldest held)."""
        if self.hist:
            self.est.update(self.hist[0], f)

    @property
    def k_e(self) -> float:
        return self.est.k_e

    @property
    def x_e(self) -> float:
        return self.est.x_e


@dataclass(frozen=True)
class ImpedanceRefParams:
    """Impedance with force tracking by reference adaptation (indirect adaptive).

    m (kg): target inertia. b (N s/m): target damping. k (N/m): target stiffness.
    lam (1): forgetting factor of the RLS estimate of k_e and x_e, per tick (memory 1 / (1 - lam) ticks).
    lag_s (s): the estimator pairs each force with the command this long before (servo and force-filter latency).
    tau_r (s): time constant of the first-order filter on the reference r (0: none).
    k_e_prior (N/m): the estimator's prior stiffness (None: the scenario's nominal k_e_nominal).
    k_min_ratio (1): lower bound on the stiffness estimate, times the prior.
    k_max_ratio (1): upper bound on the stiffness estimate, times the prior.
    guard_height (m): height above the nominal surface where the guarded approach begins.
    approach_speed (m/s): the guarded approach's fixed speed (at most the path's).
    debounce (ticks): ticks over the contact threshold before contact is declared.
    """

    m: float = 0.5
    b: float = 2400.0
    k: float = 5.0e4
    lam: float = 0.998
    lag_s: float = 0.012
    tau_r: float = 0.05
    k_e_prior: float | None = None
    k_min_ratio: float = 0.1
    k_max_ratio: float = 10.0
    guard_height: float = 0.003
    approach_speed: float = 0.005
    debounce: int = 2

    def __post_init__(self) -> None:
        check_positive(self, "m", "b", "k")
        if not (math.isfinite(self.tau_r) and self.tau_r >= 0):
            raise ValueError(f"tau_r must be a finite number >= 0 s, got {self.tau_r}")
        _check_estimator(self)
        check_approach(self)


class ImpedanceRef(GuardedApproach):
    """Impedance with force tracking by reference adaptation (Seraji and Colbaugh, IJRR 16(1), 1997
    (check); indirect adaptive, as compared by Erickson, Weber and Sharf, IJRR 22(1), 2003 (check)).

    Depth x (m, into the part), its command x_c, the reference r, e = x_c - r:

        m e'' + b e' + k e = -f,    x_c = r + e,
        r = x_e_hat + f_d (1 / k_e_hat + 1 / k)     (through a first-order filter of time constant tau_r)

    Statically f = k k_e (r - x_e) / (k + k_e), so this r gives f = f_d when the estimates are right.
    k_e_hat and x_e_hat come from RLS (forgetting lam) on f = k_e x - k_e x_e with the measured depth
    x, updated only in contact (force over the contact threshold); the prior is k_e_prior and the
    surface where the first contact sample puts it. A prior stiffer than the part pushes less than
    needed at first (the force rises to f_d from below as the estimate falls): the safe side.

    Channels: h_cmd (m), r (m, depth), k_e_hat (N/m), x_e_hat (m, depth).
    """

    Params = ImpedanceRefParams

    def channels(self) -> dict[str, tuple[int, ...]]:
        return {"h_cmd": (), "r": (), "k_e_hat": (), "x_e_hat": ()}

    def reset(self, ctx) -> None:
        super().reset(ctx)
        self.est = CommandSpring(self.p, ctx.k_e_nominal, ctx.dt)
        self.e = self.de = 0.0
        self.r = math.nan
        self.alpha = 1.0 - math.exp(-ctx.dt / self.p.tau_r) if self.p.tau_r > 0 else 1.0

    def _target(self, f_d: float) -> float:
        return self.est.x_e + f_d * (1.0 / self.est.k_e + 1.0 / self.p.k)

    def _touch(self, obs: Observation) -> None:
        self.r = math.nan  # set from the first estimate, on this tick's _law

    def _law(self, obs: Observation) -> Command:
        p, dt, f = self.p, self.dt, obs.f_n
        if f > self.ctx.contact_threshold:
            self.est.update(f)
        if self.r != self.r:  # the touching tick: r from the prior and the first sample, bumpless
            self.r = self._target(obs.f_d)
            self.e, self.de = -self.h - self.r, 0.0  # x_c = -h now
        else:
            self.r += self.alpha * (self._target(obs.f_d) - self.r)
        self.de = (-f - p.k * self.e + p.m * self.de / dt) / (p.m / dt + p.b + p.k * dt)  # implicit Euler
        self.e += dt * self.de
        self.h = -(self.r + self.e)
        self.est.command(self.h)
        vals = {"h_cmd": self.h, "r": self.r, "k_e_hat": self.est.k_e, "x_e_hat": self.est.x_e}
        return Command.along_normal(obs, self.h, contact=True, values=vals)

    def _free(self, obs: Observation) -> Command:
        self.est.command(self.h)
        vals = {"h_cmd": self.h, "k_e_hat": self.est.k_e}
        return Command.along_normal(obs, self.h, contact=False, values=vals)


@dataclass(frozen=True)
class AdaptiveImpedanceParams:
    """Adaptive impedance with zero target stiffness along the normal.

    m (kg): target inertia. b (N s/m): target damping.
    eta (1): adaptation rate per tick at 500 Hz, scaled by 500 dt at other rates (0: plain admittance).
    v_max (m/s): bound on the command's rate e' along the normal.
    guard_height (m): height above the nominal surface where the guarded approach begins.
    approach_speed (m/s): the guarded approach's fixed speed (at most the path's).
    debounce (ticks): ticks over the contact threshold before contact is declared.
    """

    m: float = 0.5
    b: float = 1200.0
    eta: float = 0.0001
    v_max: float = 0.02
    guard_height: float = 0.003
    approach_speed: float = 0.005
    debounce: int = 2

    def __post_init__(self) -> None:
        check_positive(self, "m", "b", "v_max")
        if not (math.isfinite(self.eta) and self.eta >= 0):
            raise ValueError(f"eta must be a finite number >= 0, got {self.eta}")
        check_approach(self)


class AdaptiveImpedance(GuardedApproach):
    """Adaptive impedance (Jung, Hsia and Bonitz, IEEE TCST 12(3), 2004 (check)): k = 0 along the normal.

    Height h (m, along the outward normal: positive away from the part), its command h_c, the
    reference h_r (the surface location estimate: the command height at contact), e = h_c - h_r:

        m e'' + b (e' + Phi) = f - f_d,    Phi(t) = Phi(t - T) + eta (f_d - f)(t - T) / b

    with T the control period (implicit Euler in e'; eta given at 500 Hz, scaled by 500 T).

    Sign convention, and why it is the stable one: e is measured *up* (away from the part), as in the
    paper and in the built-in CFPC (impedance.py). Then a force short of f_d (f - f_d < 0) drives e
    down, into the part, and raises the force; and Phi, integrating f_d - f, enters the left-hand side
    with + b: a persistent shortfall makes Phi grow and pushes the tool further in. Both are negative
    feedback: with f = k_e (h_e - h) the loop is m s^3 + b s^2 + k_e s + k_e eta / T = 0, stable for
    eta < b T / m (Routh), servo lag aside. Written with x *into* the part (the field notes' x) the same
    equation is positive feedback: the tool backs off when the force is short. Flipping one of the two
    signs and not the other (Duan et al.'s damping form b + db with db = b Phi / (e' + eps)) is the sign
    hazard a public re-implementation hit; here both follow from the one convention.

    With k = 0 the law is PI force control on the command's velocity (K_P = 1 / b, K_I = eta / (b T)),
    filtered by m / b; Phi removes the error a moving surface leaves.

    Channels: h_cmd (m), phi (m/s), de (m/s: e').
    """

    Params = AdaptiveImpedanceParams

    def channels(self) -> dict[str, tuple[int, ...]]:
        return {"h_cmd": (), "phi": (), "de": ()}

    def reset(self, ctx) -> None:
        super().reset(ctx)
        self.eta = self.p.eta * REF_RATE * ctx.dt
        self.h_r = math.nan
        self.e = self.de = self.phi = 0.0
        self.err_prev = 0.0  # (f_d - f)(t - T)

    def _touch(self, obs: Observation) -> None:
        self.h_r = self.h  # x_r: the surface is where the tool touched it
        self.e = self.de = self.phi = 0.0  # Phi(t0) = 0: its first step uses this tick's error, on the next
        self.err_prev = 0.0

    def _law(self, obs: Observation) -> Command:
        p, dt = self.p, self.dt
        self.phi += self.eta * self.err_prev / p.b
        self.err_prev = obs.f_d - obs.f_n
        de = (obs.f_n - obs.f_d - p.b * self.phi + p.m * self.de / dt) / (p.m / dt + p.b)
        self.de = min(p.v_max, max(-p.v_max, de))
        self.e += dt * self.de
        self.h = self.h_r + self.e
        vals = {"h_cmd": self.h, "phi": self.phi, "de": self.de}
        return Command.along_normal(obs, self.h, contact=True, values=vals)

    def _free(self, obs: Observation) -> Command:
        return Command.along_normal(obs, self.h, contact=False, values={"h_cmd": self.h})


@dataclass(frozen=True)
class AdmittanceEstParams:
    """Admittance with online stiffness estimation and gains scheduled on it.

    omega (rad/s): natural frequency of the coupled admittance-contact dynamics the gains are computed for.
    zeta (1): their damping ratio (>= 1: over-damped).
    lam (1): forgetting factor of the RLS estimate of k_e, per tick (memory 1 / (1 - lam) ticks).
    lag_s (s): the estimator pairs each force with the command this long before (servo and force-filter latency).
    k_e_prior (N/m): the estimator's prior stiffness (None: the scenario's nominal k_e_nominal).
    k_min_ratio (1): lower bound on the stiffness estimate, times the prior.
    k_max_ratio (1): upper bound on the stiffness estimate, times the prior.
    v_max (m/s): bound on the admittance's velocity along the normal.
    guard_height (m): height above the nominal surface where the guarded approach begins.
    approach_speed (m/s): the guarded approach's fixed speed (at most the path's).
    debounce (ticks): ticks over the contact threshold before contact is declared.
    """

    omega: float = 40.0
    zeta: float = 1.5
    lam: float = 0.99
    lag_s: float = 0.024
    k_e_prior: float | None = None
    k_min_ratio: float = 0.1
    k_max_ratio: float = 10.0
    v_max: float = 0.02
    guard_height: float = 0.003
    approach_speed: float = 0.005
    debounce: int = 2

    def __post_init__(self) -> None:
        check_positive(self, "omega", "v_max")
        if not (math.isfinite(self.zeta) and self.zeta >= 1):
            raise ValueError(f"zeta must be >= 1 (the coupled contact over-damped), got {self.zeta}")
        _check_estimator(self)
        check_approach(self)


class AdmittanceEst(GuardedApproach):
    """Admittance with online stiffness estimation, gains computed each tick so that the coupled contact
    stays over-damped (after Roveda et al., Int. J. Adv. Robot. Syst. 2016, doi 10.1177/1729881416662771,
    who use an EKF; here RLS on the same model).

    Depth x (m, into the part), its command x_c, v = x_c':

        m v' + b v = f_d - f,    m = k_e_hat / omega^2,    b = 2 zeta k_e_hat / omega

    Against f = k_e (x - x_e) the coupled dynamics are m x'' + b x' + k_e x = f_d + k_e x_e, whose
    poles are those of s^2 + 2 zeta omega s + omega^2 when k_e_hat = k_e: over-damped for zeta >= 1
    whatever the part's stiffness. A stiffness over-estimated by r gives the damping ratio zeta sqrt(r)
    (more damped, slower), under-estimated less: the prior errs stiff. No target stiffness along the
    normal: statically f = f_d. k_e_hat from RLS (forgetting lam) on f = k_e x - k_e x_e, updated only
    in contact (force over the contact threshold); before contact the gains use k_e_prior.

    Channels: h_cmd (m), k_e_hat (N/m), m_adm (kg), b_adm (N s/m), v (m/s into the part).
    """

    Params = AdmittanceEstParams

    def channels(self) -> dict[str, tuple[int, ...]]:
        return {"h_cmd": (), "k_e_hat": (), "m_adm": (), "b_adm": (), "v": ()}

    def reset(self, ctx) -> None:
        super().reset(ctx)
        self.est = CommandSpring(self.p, ctx.k_e_nominal, ctx.dt)
        self.v = 0.0

    def gains(self) -> tuple[float, float]:
        """The admittance's mass (kg) and damping (N s/m) from the stiffness estimate now."""
        k, w = self.est.k_e, self.p.omega
        return k / (w * w), 2.0 * self.p.zeta * k / w

    def _touch(self, obs: Observation) -> None:
        self.v = 0.0  # the command stops at contact, then the admittance takes it on

    def _law(self, obs: Observation) -> Command:
        p, dt, f = self.p, self.dt, obs.f_n
        if f > self.ctx.contact_threshold:
            self.est.update(f)
        m, b = self.gains()
        v = (m * self.v / dt + obs.f_d - f) / (m / dt + b)  # implicit Euler in v
        self.v = min(p.v_max, max(-p.v_max, v))
        self.h -= self.v * dt
        self.est.command(self.h)
        vals = {"h_cmd": self.h, "k_e_hat": self.est.k_e, "m_adm": m, "b_adm": b, "v": self.v}
        return Command.along_normal(obs, self.h, contact=True, values=vals)

    def _free(self, obs: Observation) -> Command:
        m, b = self.gains()
        self.est.command(self.h)
        vals = {"h_cmd": self.h, "k_e_hat": self.est.k_e, "m_adm": m, "b_adm": b, "v": 0.0}
        return Command.along_normal(obs, self.h, contact=False, values=vals)
