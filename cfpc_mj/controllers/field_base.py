"""What the field's force controllers (field.py) share: the guarded approach, contact detection and the
online spring estimator.

Heights h (m) are along the nominal outward normal (up positive, away from the part); depths x = -h (m,
into the part). Forces are compressive (N, > 0 pressing). Everything here uses only `cfpc_mj.api`.

The free-space part is the same for every field controller, so that they differ only in their force law:
the command follows the path's reference down to `guard_height` above the nominal surface, then descends
at `approach_speed` (never below the path's deepest reference) until the debounced detector
(`ContactDetector` on the filtered force, the scenario's threshold, `debounce` ticks) latches; the
controller returns that decision (`Command.contact`), so the path's dwell and traverse start on it.
"""

from __future__ import annotations

import math

import numpy as np

from cfpc_mj.api import Command, ContactDetector, ControlContext, Observation

#: Scale of the depth regressor of the spring estimator (m): keeps both RLS parameters of order 1-100.
DEPTH_SCALE = 1.0e-3


def check_approach(p: object) -> None:
    """Range checks of the approach fields every field Params has (guard_height, approach_speed, debounce)."""
    if not p.guard_height >= 0:
        raise ValueError(f"guard_height must be >= 0 m (above the nominal surface), got {p.guard_height}")
    if not 0 < p.approach_speed <= 0.1:
        raise ValueError(f"approach_speed must be in (0, 0.1] m/s, got {p.approach_speed}")
    if not p.debounce >= 1:
        raise ValueError(f"debounce must be >= 1 tick, got {p.debounce}")


def check_positive(p: object, *names: str) -> None:
    """ValueError naming the first of `names` that is not a finite number > 0."""
    for name in names:
        v = getattr(p, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


def measured_height(obs: Observation) -> float:
    """The measured TCP's height above the nominal surface point along its normal (m)."""
    (bx, by, bz), (nx, ny, nz) = obs.surface_point, obs.normal
    p = obs.tcp_pos
    return float((p[0] - bx) * nx + (p[1] - by) * ny + (p[2] - bz) * nz)


class GuardedApproach:
    """The base of the field controllers: free space, contact, then the subclass's force law.

    A subclass sets `Params` (with guard_height, approach_speed, debounce) and implements
    `_touch(obs)` (the force law starts, bumpless, at the command height `self.h` on the tick contact
    latches) and `_law(obs) -> Command` (every tick in contact, the touching one included). `_free(obs)`
    is the free-space command (default: the guarded height along the normal)."""

    Params: type = object

    def __init__(self, params: object | None = None) -> None:
        params = self.Params() if params is None else params
        if not isinstance(params, self.Params):
            raise TypeError(f"params must be {self.Params.__name__}, got {type(params).__name__}")
        self.p = params
        self.contact = False

    def channels(self) -> dict[str, tuple[int, ...]]:
        return {"h_cmd": ()}

    def reset(self, ctx: ControlContext) -> None:
        """Start in free space; the command starts at the path's reference on the first tick."""
        self.ctx, self.dt = ctx, ctx.dt
        path = getattr(ctx.scenario, "path", None)
        self.path_speed = float(getattr(path, "approach_speed", 0.01))
        self.detector = ContactDetector(ctx.contact_threshold, self.p.debounce)
        self.contact = False
        self.h = math.nan  # the command height (m)
        self.values: dict[str, object] = {}

    def step(self, obs: Observation) -> Command:
        if self.h != self.h:
            self.h = obs.h_ref
        if not self.contact:
            self.contact = self.detector(obs.f_n)
            if self.contact:
                self._touch(obs)
        if self.contact:
            return self._law(obs)
        v = min(self.p.approach_speed, self.path_speed) if self.h <= self.p.guard_height else math.inf
        # follow the path (never ahead of it) until the guard height, then descend at the guarded speed
        self.h = max(min(self.h, obs.h_ref) if v == math.inf else self.h - v * self.dt, obs.h_ref)
        return self._free(obs)

    def _free(self, obs: Observation) -> Command:
        self.values["h_cmd"] = self.h
        return Command.along_normal(obs, self.h, contact=False, values=self.values)

    def _touch(self, obs: Observation) -> None:
        raise NotImplementedError

    def _law(self, obs: Observation) -> Command:
        raise NotImplementedError


class RLS:
    """Recursive least squares with exponential forgetting and a bounded covariance.

    Model y = phi . theta. Each update: K = P phi / (lam + phi' P phi), theta += K (y - phi . theta),
    P = (P - K phi' P) / lam, then P is scaled down when its trace exceeds the initial one (forgetting
    without excitation, e.g. at rest, would otherwise let P grow without bound: covariance wind-up).
    lam (1, (0, 1]): forgetting factor per update (1 = none; memory about 1 / (1 - lam) updates)."""

    def __init__(self, theta0: np.ndarray, p0: np.ndarray, lam: float) -> None:
        if not 0 < lam <= 1:
            raise ValueError(f"forgetting factor must be in (0, 1], got {lam}")
        self.theta = np.array(theta0, dtype=float)
        self.P = np.array(p0, dtype=float)
        self.lam = lam
        self.trace_max = float(np.trace(self.P))

    def update(self, phi: np.ndarray, y: float) -> np.ndarray:
        """One measurement y with regressor phi; returns the new estimate."""
        P = self.P
        Pphi = P @ phi
        K = Pphi / (self.lam + float(phi @ Pphi))
        self.theta = self.theta + K * (y - float(phi @ self.theta))
        P = (P - np.outer(K, Pphi)) / self.lam
        tr = float(np.trace(P))
        self.P = P * (self.trace_max / tr) if tr > self.trace_max else P
        return self.theta


class SpringEstimator:
    """Online estimate of the contact's stiffness k_e (N/m) and location x_e (m) from f = k_e x - k_e x_e.

    x: the measured depth along the nominal inward normal (m); f: the compressive force (N). RLS on
    theta = [k_e X_S, -k_e (x_e - x0)] with the regressor [(x - x0) / X_S, 1] (x0: the depth at the
    first update, X_S = DEPTH_SCALE: both parameters of order 1-100). The prior is k_e0 (N/m) with
    one standard deviation of its own size, and x_e = x0 - f0 / k_e0 (the surface where the first
    sample says it is); k_e is reported within [k_min, k_max]."""

    def __init__(self, k_e0: float, lam: float, k_min: float, k_max: float) -> None:
        self.k_e0, self.lam, self.k_min, self.k_max = k_e0, lam, k_min, k_max
        self.rls: RLS | None = None
        self.x0 = math.nan
        self.n = 0

    def update(self, x: float, f: float) -> None:
        """One sample: depth x (m) and force f (N)."""
        if self.rls is None:
            self.x0 = x
            k = self.k_e0 * DEPTH_SCALE
            self.rls = RLS(np.array([k, f]), np.diag([k * k, 1.0]), self.lam)
        self.rls.update(np.array([(x - self.x0) / DEPTH_SCALE, 1.0]), f)
        self.n += 1

    @property
    def k_e(self) -> float:
        """Stiffness estimate (N/m; the prior before any sample), within [k_min, k_max]."""
        k = self.k_e0 if self.rls is None else float(self.rls.theta[0]) / DEPTH_SCALE
        return min(self.k_max, max(self.k_min, k))

    @property
    def x_e(self) -> float:
        """Surface location estimate (m, depth; NaN before any sample): where the fitted line's f is 0."""
        if self.rls is None:
            return math.nan
        k = float(self.rls.theta[0]) / DEPTH_SCALE
        return self.x0 - float(self.rls.theta[1]) / (k if k > 0 else self.k_min)
