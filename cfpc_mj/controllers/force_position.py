"""The built-in force/position controllers (HFPC, CFPC and their ablations), on the public API.

Along the force axis (the tool's z, held along the nominal surface normal) the command height is
the blend
    h_cmd = s * h_pos + (1 - s) * h_force
of the position law (the path's reference height) and the force law (impedance.py). s comes from
the selection policy: `binary` (HFPC: 1 until contact is detected, then 0, latched) or `weighted`
(CFPC: s = weight_regulator(f, f_lim, lam)). Tangential axes and orientation follow the reference
(`Command.along_normal`).

Heights are along the nominal outward normal (m); forces are compressive (N, > 0 pressing).
These classes use only `cfpc_mj.api`, as a user's controller does.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Literal

import numpy as np

from cfpc_mj.api import Command, ContactDetector, ControlContext, Observation
from cfpc_mj.controllers.impedance import ImpedanceLaw, ImpedanceParams
from cfpc_mj.controllers.regulator import weight_regulator

Selection = Literal["binary", "weighted"]
ForceLaw = Literal["impedance", "adaptive"]
PRESETS = ("hfpc", "cfpc", "hfpc-naive", "cfpc-robust")
#: Control rate (Hz) at which `beta` is given; at other rates it is scaled by REF_RATE * dt so that
#: the adaptation's continuous rate (beta / dt) stays the same.
REF_RATE = 500.0
#: Rate of change of the desired force (N/s) above which the surface's slope is not learnt: a changing
#: f_d moves the force law's command by itself (deeper for more force), which is no slope of the part.
SLOPE_FD_RATE = 0.5


@dataclass(frozen=True)
class ForcePositionParams:
    """Every knob of a built-in controller.

    selection: 'binary' (HFPC) or 'weighted' (CFPC). force_law: 'impedance' (fixed) or 'adaptive'.
    m (kg): target inertia. b (N s/m): target damping. k (N/m): target stiffness (the target
    impedance). beta (1): adaptation gain per tick at 500 Hz (scaled by 500 dt at other rates; 0 =
    fixed impedance). k_e_nominal (N/m): stiffness the fixed law
    assumes (None: the scenario's nominal, ControlContext.k_e_nominal). f_lim (N): the force at which
    the weight regulator's selection weight reaches 0, pure force control. lam (1): the shape of the
    regulator's transition from position to force control. f_on (N): contact threshold on the
    filtered force (None: ControlContext's, above the sensor noise);
    debounce (ticks): ticks above it before contact is declared; debounce_s (s): the
    same in time (overrides debounce when set). bumpless: the force law starts at contact, at the
    command height then, with Q = 0 (False: it runs from t = 0 around the nominal surface, the naive
    baseline). hold_reference: the position law's height freezes at contact (CFPC-hold).
    latch_force_control: once the force reaches f_lim after contact, s stays 0 (pure force
    control: the held reference can no longer pull the tool off a surface that falls away).
    anti_windup: the adaptive terms integrate in proportion to the force law's authority (1 - s).
    release_s (s): contact is released when the force stays below f_release for this long (None:
    never); the approach then resumes from the command at the scenario's approach speed (a false
    trigger in free space, or a lost contact, never leaves the tool pushing from a height in the
    air). f_release (N): None = half of f_on.
    feed_override: in the traverse the controller keeps its own place on the path and slows the feed
    while the force exceeds the desired one (a force-controlled feed rate, as grinding cells use: a
    step up in the part is climbed slowly instead of pushed into): the feed is up to feed_catchup
    times the path's traverse speed, times clip(1 - (e - feed_f_start) / feed_f_span, 0, 1) with e
    the excess f - f_d low-passed over feed_tau_s (s, 0: none), never ahead of the reference. The
    trace's s_lag shows how far behind it is, the metrics' tangential_max the cost.
    feed_f_start (N): the excess the feed starts to slow at (None: 3 x ctx.noise_std, at least
    0.5 N); feed_f_span (N): the further excess that stops it; feed_catchup (1, >= 1); feed_rise_s (s):
    the feed slows at once but speeds up from stop to full over this time (no tangential jerk, which
    the arm's dynamics turn into a dip along the normal).
    approach_guard (m): below this height above the nominal surface the approach (and a re-approach)
    goes at approach_guard_speed (m/s) if that is slower than the path's (a guarded move: the impact
    a servo latency lets through grows with the speed at contact; None: the path's speed).
    slope_window (m; needs feed_override): the controller learns the true surface's slope against the
    nominal one (1: m of height per m of path) as the slope of its own command height against its own
    path coordinate over the last slope_window of feed while the force law holds the command, and
    moves the force law's environment estimate by slope_gain (0-1] x slope for each step of feed (a
    feed-forward: on an unknown ramp the force loop then only corrects the rest, instead of pushing into
    it until the force error has integrated the climb; None: off). slope_max (1): the learned slope's
    bound. slope_deadband (1): a learnt slope smaller than this counts as 0 (sensor noise).
    slope_release (N; None: off): when the force falls this far below f_d the learnt slope is dropped
    and learnt afresh (the surface has flattened under the tool: a lagging slope would lift it off).
    feed_tilt_start (1; needs feed_override; None: off): the feed also slows when the contact force
    tilts against the feed: the ratio of the force component against the feed (nominal tangent) to the
    normal force, low-passed over feed_tau_s, less its baseline (an exponential average over
    feed_tilt_tau_s, s: the part's friction), slows the feed from feed_tilt_start to a stop at
    feed_tilt_start + feed_tilt_span. A surface that rises ahead pushes the tool back before the normal
    force has grown (the unknown step's edge: the ratio jumps by about 0.3 at first touch)."""

    selection: Selection = "weighted"
    force_law: ForceLaw = "adaptive"
    m: float = 0.5
    b: float = 2400.0
    k: float = 5.0e4
    beta: float = 0.02
    k_e_nominal: float | None = None
    f_lim: float = 10.0
    lam: float = 1.0
    f_on: float | None = None
    debounce: int = 2
    bumpless: bool = True
    hold_reference: bool = True
    debounce_s: float | None = None
    latch_force_control: bool = False
    anti_windup: bool = False
    release_s: float | None = None
    f_release: float | None = None
    feed_override: bool = False
    feed_f_start: float | None = None
    feed_f_span: float = 3.0
    feed_catchup: float = 1.5
    feed_rise_s: float = 0.2
    feed_tau_s: float = 0.0
    approach_guard: float | None = None
    approach_guard_speed: float = 0.005
    slope_window: float | None = None
    slope_max: float = 0.5
    slope_gain: float = 1.0
    slope_deadband: float = 0.0
    slope_release: float | None = None
    feed_tilt_start: float | None = None
    feed_tilt_span: float = 0.15
    feed_tilt_tau_s: float = 1.0

    def __post_init__(self) -> None:
        if self.selection not in ("binary", "weighted"):
            raise ValueError(f"selection must be 'binary' or 'weighted', got {self.selection!r}")
        if self.force_law not in ("impedance", "adaptive"):
            raise ValueError(f"force_law must be 'impedance' or 'adaptive', got {self.force_law!r}")
        for name in ("f_lim", "lam"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.f_on is not None and not self.f_on > 0:
            raise ValueError(f"f_on must be > 0 N (or None for the scenario's threshold), got {self.f_on}")
        if self.debounce < 1:
            raise ValueError(f"debounce must be >= 1 tick, got {self.debounce}")
        if not self.feed_f_span > 0 or not self.feed_catchup >= 1.0 or not self.feed_rise_s >= 0:
            raise ValueError(f"feed_f_span must be > 0 N, feed_catchup >= 1 and feed_rise_s >= 0 s, got "
                             f"{self.feed_f_span}, {self.feed_catchup}, {self.feed_rise_s}")
        if not self.feed_tilt_span > 0 or not self.feed_tilt_tau_s > 0:
            raise ValueError(f"feed_tilt_span and feed_tilt_tau_s must be > 0, got {self.feed_tilt_span}, "
                             f"{self.feed_tilt_tau_s}")
        if not self.slope_max > 0 or not 0 < self.slope_gain <= 1:
            raise ValueError(f"slope_max must be > 0 and slope_gain in (0, 1], got {self.slope_max}, "
                             f"{self.slope_gain}")
        for name in ("debounce_s", "release_s", "f_release", "feed_f_start", "approach_guard_speed", "slope_window",
                     "slope_release", "feed_tilt_start"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise ValueError(f"{name} must be > 0 (or None), got {v}")
        ImpedanceParams(self.m, self.b, self.k, self.beta, self.k_e_nominal or 1.0)  # its own checks

    @property
    def impedance(self) -> ImpedanceParams:
        """The force law's parameters at 500 Hz (k_e_nominal: 1 N/m placeholder when unset)."""
        return ImpedanceParams(self.m, self.b, self.k, self.beta, self.k_e_nominal or 1.0)

    def to_dict(self) -> dict:
        return asdict(self)


#: The old name (the parameters of a preset).
ControllerParams = ForcePositionParams

CFPC = ForcePositionParams(selection="weighted", force_law="adaptive", m=0.5, b=2400.0, k=5.0e4, beta=0.02,
                           f_lim=10.0, lam=1.0, hold_reference=True)
HFPC = ForcePositionParams(selection="binary", force_law="adaptive", m=0.5, b=2400.0, k=2.0e4, beta=0.01,
                           bumpless=True, hold_reference=False)
HFPC_NAIVE = replace(HFPC, bumpless=False)
#: CFPC made for a real UR5e's world (servo latency, a noisy built-in sensor): a debounce in time
#: (4 ms: 2 ticks at 500 Hz, 1 at 125 Hz; a 20 ms one added 20-35 % overshoot under the UR5e's servo
#: latency, measured), s latched at 0 once the force reaches f_lim, anti-windup, release +
#: re-approach after 50 ms without force, a guarded approach (5 mm/s from 3 mm above the nominal
#: surface: slope-ur5e's engagement overshoot 44 -> 8 %), a force-controlled feed (the traverse
#: slows while f > f_d + 0.75 N, stops at 2.25 N, back to speed within 0.1 s) and the surface's slope learnt
#: over 3 mm of feed and fed forward at 0.85, and the feed also slowed by the contact force's tilt
#: against it (over 0.1 above its baseline): the unknown 2 mm step's peak in the UR5e world 24 -> under
#: 15 N over the noise x lag grid, for ~15 mm of path lag (README, "A real UR5e's world";
#: benchmarks/noise-lag/).
CFPC_ROBUST = replace(CFPC, debounce_s=0.004, latch_force_control=True, anti_windup=True, release_s=0.05,
                      feed_override=True, feed_f_start=0.75, feed_f_span=1.5, feed_tau_s=0.01,
                      feed_rise_s=0.1, approach_guard=0.003, slope_window=0.003, slope_gain=0.85,
                      slope_deadband=0.05, slope_release=2.0, feed_tilt_start=0.1)
PRESET_PARAMS: dict[str, ForcePositionParams] = {"cfpc": CFPC, "hfpc": HFPC, "hfpc-naive": HFPC_NAIVE,
                                                 "cfpc-robust": CFPC_ROBUST}


def preset(name: str) -> ForcePositionParams:
    """The parameters of a named built-in preset."""
    try:
        return PRESET_PARAMS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(PRESETS)}") from None


def compose(base: ForcePositionParams, selection: Selection | None = None,
            force_law: ForceLaw | None = None, **overrides: float) -> ForcePositionParams:
    """A preset with its selection policy, force law or scalar parameters replaced (ablations).
    A fixed-impedance law has beta = 0."""
    p = replace(base, **overrides)
    if selection or force_law:
        p = replace(p, selection=selection or p.selection, force_law=force_law or p.force_law)
    if p.force_law == "impedance":
        p = replace(p, beta=0.0)
    return p


def ablation_name(p: ForcePositionParams) -> str:
    """'binary+adaptive', 'weighted+impedance', ...: the selection x force-law combination."""
    return f"{p.selection}+{p.force_law}"


class ForcePositionController:
    """HFPC or CFPC along one force axis; a plain object: all state is in its attributes.

    Per-tick trace channels (`channels()`): s_w (6; the weight on each tool axis, 1 = position),
    s_bin (HFPC's binary selection), q_b (m/s), q_k (m), h_pos, h_force, h_cmd (m), feed (1: the
    feed-rate factor, 1 without feed_override) and s_lag (m: how far the controller's place on the
    path is behind the reference; both with feed_override only) and slope (1, with slope_window)."""

    Params = ForcePositionParams

    def __init__(self, params: ForcePositionParams = CFPC) -> None:
        if not isinstance(params, ForcePositionParams):
            raise TypeError(f"params must be ForcePositionParams, got {type(params).__name__}")
        self.p = params
        self.contact = False

    def channels(self) -> dict[str, tuple[int, ...]]:
        """The channels this preset fills: feed and s_lag only with feed_override, slope only with
        slope_window (an HFPC recording must not list channels that are NaN from start to end)."""
        out: dict[str, tuple[int, ...]] = {"s_w": (6,), "s_bin": (), "q_b": (), "q_k": (), "h_pos": (),
                                           "h_force": (), "h_cmd": ()}
        if self.p.feed_override:
            out.update(feed=(), s_lag=())
        if self.p.feed_override and self.p.slope_window is not None:
            out["slope"] = ()
        return out

    def reset(self, ctx: ControlContext) -> None:
        """Start in free space, the command at the path's start height (set on the first tick)."""
        p = self.p
        self.dt = ctx.dt
        self.f_on = p.f_on if p.f_on is not None else ctx.contact_threshold
        imp = ImpedanceParams(p.m, p.b, p.k, p.beta * REF_RATE * ctx.dt,
                              p.k_e_nominal if p.k_e_nominal is not None else ctx.k_e_nominal)
        self.law = ImpedanceLaw(imp, ctx.dt, adaptive=p.force_law == "adaptive")
        self.debounce = max(1, int(round(p.debounce_s / ctx.dt))) if p.debounce_s is not None else p.debounce
        self.release_ticks = max(1, int(round(p.release_s / ctx.dt))) if p.release_s is not None else 0
        self.f_release = p.f_release if p.f_release is not None else 0.5 * self.f_on
        path = getattr(ctx.scenario, "path", None)
        self.approach_speed = float(getattr(path, "approach_speed", 0.01))
        self.surface = ctx.surface
        self.feed_v = p.feed_catchup * float(getattr(path, "traverse_speed", 0.02))  # m/s, the fastest feed
        self.feed_start = p.feed_f_start if p.feed_f_start is not None else max(0.5, 3.0 * ctx.noise_std)
        self.s_feed = float("nan")  # the controller's own path coordinate (m), NaN: the reference's
        self.feed_factor = 1.0
        self.feed_err = 0.0
        self.tilt = 0.0  # the contact force's tilt against the feed, low-passed (1: m/m)
        self.tilt_base = float("nan")  # its slow baseline on the part so far (friction)
        self.tilt_alpha = 1.0 - math.exp(-ctx.dt / p.feed_tilt_tau_s)
        self.feed_alpha = 1.0 - math.exp(-ctx.dt / p.feed_tau_s) if p.feed_tau_s > 0 else 1.0
        self.feed_up = ctx.dt / p.feed_rise_s if p.feed_rise_s > 0 else 1.0  # largest rise per tick
        self.h_cmd = float("nan")
        self.slope = 0.0
        self._f_d_prev = float("nan")
        self._slope_hist: list[tuple[float, float]] = []
        self._ds = 0.0
        self.contact = False
        self.detector = ContactDetector(self.f_on, self.debounce)
        self._below = 0
        self.s_latched = False
        self.h_approach = float("nan")  # re-approach height after a release (m), NaN: follow the path
        self.releases = 0
        self.h_hold = float("nan")
        self.active = not p.bumpless
        self.law.reset(0.0)  # naive baseline: around the nominal surface, from t = 0

    def _detect(self, f: float) -> bool:
        """Debounced, latched contact detection on the filtered force; True on the tick it latches."""
        if not self.contact and self.detector(f):
            self.contact = True
            self._below = 0
            return True
        return False

    def _release(self, f: float) -> None:
        """Release a contact whose force has stayed under f_release for release_ticks: back to free
        space, the approach resuming from the command height (no jump, no force law pushing)."""
        self._below = self._below + 1 if f < self.f_release else 0
        if self._below >= self.release_ticks:
            self.contact, self._below = False, 0
            self.detector.reset()
            self.s_latched = False
            self.active = not self.p.bumpless
            self.h_hold = float("nan")
            self.h_approach = self.h_cmd
            self.releases += 1

    def step(self, obs: Observation) -> Command:
        """One tick on the filtered normal force obs.f_n, the desired obs.f_d and the path height."""
        f, f_d, h_ref = obs.f_n, obs.f_d, obs.h_ref
        if self.h_cmd != self.h_cmd:  # NaN: first tick, the command starts at the reference
            self.h_cmd = h_ref
        if self.contact and self.release_ticks:
            self._release(f)
        just_touched = self._detect(f)
        if just_touched:
            self.h_hold = self.h_cmd
            self.h_approach = float("nan")
            if self.p.bumpless:
                self.law.reset(self.h_cmd)
                self.active = True
        guard = self.p.approach_guard
        if guard is not None and not self.contact and h_ref < guard and self.h_approach != self.h_approach:
            self.h_approach = max(min(self.h_cmd, guard), h_ref)  # the guarded part of the approach begins
        if self.h_approach == self.h_approach:  # guarded, or re-approaching after a release
            v = self.approach_speed
            if guard is not None and self.h_approach <= guard:
                v = min(v, self.p.approach_guard_speed)
            self.h_approach = max(self.h_approach - v * self.dt, h_ref)
            h_ref = self.h_approach
        h_pos = self.h_hold if (self.p.hold_reference and self.contact) else h_ref
        s_bin = 0.0 if self.contact else 1.0
        if self.p.selection == "binary":
            s = s_bin
        elif not self.contact:
            s = 1.0
        elif self.s_latched:
            s = 0.0
        else:
            s = float(weight_regulator(f, self.p.f_lim, self.p.lam))
            if self.p.latch_force_control and f >= self.p.f_lim:
                self.s_latched, s = True, 0.0
        if self.active and self.p.slope_window is not None and self._ds > 0:
            self.law.shift(self.p.slope_gain * self.slope * self._ds)
        if self.active:
            h_force = self.law.step(f, f_d, 1.0 - s) if self.p.anti_windup else self.law.step(f, f_d)
        else:
            h_force = self.h_cmd
        self.h_cmd = s * h_pos + (1.0 - s) * h_force
        feed = self._feed(obs, f, f_d)
        self._learn_slope(s, f, f_d)
        values = {"s_w": np.array([1.0, 1.0, s, 1.0, 1.0, 1.0]), "s_bin": s_bin, "q_b": self.law.q_b,
                  "q_k": self.law.q_k, "h_pos": h_pos, "h_force": h_force, "h_cmd": self.h_cmd,
                  "feed": feed, "s_lag": obs.s - self.s_feed if self.s_feed == self.s_feed else 0.0,
                  "slope": self.slope}
        if self.s_feed == self.s_feed and self.s_feed != obs.s:
            return Command.on_surface(self.surface, self.s_feed, self.h_cmd, contact=self.contact, values=values)
        return Command.along_normal(obs, self.h_cmd, contact=self.contact, values=values)

    def _learn_slope(self, s: float, f: float, f_d: float) -> None:
        """slope_window: the slope (1) of the command height against the controller's own path
        coordinate over the last slope_window (m) of feed while the force law holds the command (s < 1):
        the true surface's slope against the nominal, fed forward as the feed advances."""
        if self.p.slope_window is None:
            return
        steady = abs(f_d - self._f_d_prev) <= SLOPE_FD_RATE * self.dt  # NaN on the first tick: False
        self._f_d_prev = f_d
        lifted = self.p.slope_release is not None and f < f_d - self.p.slope_release
        if lifted or not (steady and self.contact and self.active and s < 1.0 and self.s_feed == self.s_feed):
            self.slope, self._slope_hist = 0.0, []
            return
        hist, w = self._slope_hist, self.p.slope_window
        if not hist or self.s_feed - hist[-1][0] >= w / 8:
            hist.append((self.s_feed, self.h_cmd))
        while len(hist) > 2 and self.s_feed - hist[1][0] >= w:
            hist.pop(0)
        s0, h0 = hist[0]
        if self.s_feed - s0 >= w:
            g = (self.h_cmd - h0) / (self.s_feed - s0)
            g = g if abs(g) > self.p.slope_deadband else 0.0
            self.slope = min(self.p.slope_max, max(-self.p.slope_max, g))

    def _tilt_target(self, obs: Observation, f: float) -> float:
        """feed_tilt_start: the feed factor the contact force's tilt allows. A surface that rises ahead
        pushes the tool back along the feed before the normal force has grown: the ratio of the force
        against the feed to the normal force (low-passed over feed_tau_s) over its slow baseline (friction, learnt
        over feed_tilt_tau_s) slows the feed from feed_tilt_start to a stop at
        feed_tilt_start + feed_tilt_span (1: m of rise per m of feed)."""
        t = np.asarray(self.surface.tangent(self.s_feed), dtype=float)
        rho = -float(np.dot(obs.wrench_world[:3], t)) / max(f, 1.0)
        self.tilt += self.feed_alpha * (rho - self.tilt)
        if self.tilt_base != self.tilt_base:
            self.tilt_base = self.tilt
        excess = self.tilt - self.tilt_base
        self.tilt_base += self.tilt_alpha * (self.tilt - self.tilt_base)
        return min(1.0, max(0.0, 1.0 - (excess - self.p.feed_tilt_start) / self.p.feed_tilt_span))

    def _feed(self, obs: Observation, f: float, f_d: float) -> float:
        """Advance the controller's own path coordinate (feed_override, traverse only); returns the
        feed factor in [0, 1]. Outside the traverse the place on the path is the reference's."""
        self._ds = 0.0
        if not self.p.feed_override or obs.phase != "traverse" or not self.contact:
            if self.s_feed == self.s_feed and obs.phase == "traverse":
                # out of contact in the traverse (re-approaching): the feed goes on at its fastest, never ahead
                self.s_feed = min(self.s_feed + self.feed_v * self.dt, obs.s)
            elif obs.phase != "traverse":
                self.s_feed = float("nan")
            return 1.0
        if self.s_feed != self.s_feed:
            self.s_feed = obs.s
        s_before = self.s_feed
        self.feed_err += self.feed_alpha * (f - f_d - self.feed_err)
        target = min(1.0, max(0.0, 1.0 - (self.feed_err - self.feed_start) / self.p.feed_f_span))
        if self.p.feed_tilt_start is not None:
            target = min(target, self._tilt_target(obs, f))
        self.feed_factor = min(target, self.feed_factor + self.feed_up)
        self.s_feed = min(self.s_feed + self.feed_factor * self.feed_v * self.dt, obs.s)
        self._ds = self.s_feed - s_before
        return self.feed_factor


def param_fields(params_type: type) -> list[str]:
    """Field names of a parameter dataclass."""
    return [f.name for f in fields(params_type)]
