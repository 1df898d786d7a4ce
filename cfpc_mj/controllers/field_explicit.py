"""Explicit force control over the position servo: direct PI force control and parallel force/position control.

Heights h (m) along the nominal outward normal (up positive), depths x = -h; forces compressive (N,
> 0 pressing); world frame, m, s, N. Both start with the guarded approach of field_base.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cfpc_mj.api import Command, Observation
from cfpc_mj.controllers.field_base import GuardedApproach, check_approach, check_positive


@dataclass(frozen=True)
class ForcePIParams:
    """Direct PI force control along the nominal normal.

    kp (m/s/N): proportional gain, commanded velocity into the part per newton of force error.
    ki (m/s^2/N): integral gain, velocity per newton-second of integrated force error (0: P only).
    i_band (N): the integrator runs only while the force error is within this band, conditional
    integration (None: always in contact). v_max (m/s): bound on the commanded velocity along the normal.
    guard_height (m): height above the nominal surface where the guarded approach begins.
    approach_speed (m/s): the guarded approach's fixed speed (at most the path's).
    debounce (ticks): ticks over the contact threshold before contact is declared.
    """

    kp: float = 8.0e-4
    ki: float = 2.0e-4
    i_band: float | None = 1.0
    v_max: float = 0.02
    guard_height: float = 0.003
    approach_speed: float = 0.005
    debounce: int = 2

    def __post_init__(self) -> None:
        check_positive(self, "kp", "v_max")
        if not (math.isfinite(self.ki) and self.ki >= 0):
            raise ValueError(f"ki must be a finite number >= 0 m/s^2/N, got {self.ki}")
        if self.i_band is not None:
            check_positive(self, "i_band")
        check_approach(self)


class ForcePI(GuardedApproach):
    """Direct (explicit) PI force control over the position servo (Whitney 1977; Volpe and Khosla 1993).

    Along the nominal normal, with e_f = f_d - f (N) and x the command depth (m, into the part):

        v_c = K_P e_f + K_I integral(e_f dt),    x_c(t + dt) = x_c(t) + v_c dt,    |v_c| <= v_max

    P on force giving a velocity is already integral action in position (zero steady-state error on a
    static surface); the I term removes the error a moving surface leaves, (dx_e/dt) / K_P. The
    integrator is frozen until contact (in free space e_f = f_d would wind it up), runs only while
    |e_f| < i_band (conditional integration: the engagement's large error never enters it, so it needs
    no overshoot to unwind) and holds while v_c saturates. Tangential axes follow the path.

    Channels: h_cmd (m), v_cmd (m/s, into the part), i_f (N s: the integral).
    """

    Params = ForcePIParams

    def channels(self) -> dict[str, tuple[int, ...]]:
        return {"h_cmd": (), "v_cmd": (), "i_f": ()}

    def reset(self, ctx) -> None:
        super().reset(ctx)
        self.i_f, self.v = 0.0, 0.0

    def _touch(self, obs: Observation) -> None:
        self.i_f, self.v = 0.0, 0.0

    def _law(self, obs: Observation) -> Command:
        p, dt = self.p, self.dt
        e = obs.f_d - obs.f_n
        v = p.kp * e + p.ki * self.i_f
        inside = p.i_band is None or abs(e) < p.i_band
        if abs(v) < p.v_max and inside:
            self.i_f += e * dt
            v = p.kp * e + p.ki * self.i_f
        self.v = min(p.v_max, max(-p.v_max, v))
        self.h -= self.v * dt
        vals = {"h_cmd": self.h, "v_cmd": self.v, "i_f": self.i_f}
        return Command.along_normal(obs, self.h, contact=True, values=vals)

    def _free(self, obs: Observation) -> Command:
        vals = {"h_cmd": self.h, "v_cmd": 0.0, "i_f": 0.0}
        return Command.along_normal(obs, self.h, contact=False, values=vals)


@dataclass(frozen=True)
class ParallelParams:
    """Parallel force/position control, the force error a world-frame 3-vector.

    kf (m/N): proportional force gain, position offset per newton of force error (0: integral only).
    ki (m/s/N): integral force gain, offset rate per newton of force error.
    guard_height (m): height above the nominal surface where the guarded approach begins.
    approach_speed (m/s): the guarded approach's fixed speed (at most the path's).
    debounce (ticks): ticks over the contact threshold before contact is declared.
    """

    kf: float = 0.0
    ki: float = 1.0e-3
    guard_height: float = 0.003
    approach_speed: float = 0.005
    debounce: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.kf) and self.kf >= 0):
            raise ValueError(f"kf must be a finite number >= 0 m/N, got {self.kf}")
        check_positive(self, "ki")
        check_approach(self)


class ParallelForcePosition(GuardedApproach):
    """Parallel force/position control (Chiaverini and Sciavicco, IEEE T-RA 9(4), 1993 (check);
    Siciliano et al., Robotics: Modelling, Planning and Control, 2009, ch. 9).

    World frame, no selection matrix: with the contact force the robot applies f_app = -F (F: the
    filtered contact force on the tool, world, N) and the desired one f_d_vec = -f_d n (f_d along the
    nominal inward normal -n),

        e_F = f_d_vec - f_app = F - f_d n,    x_F = K_F e_F + K_I integral(e_F dt),    x_c = x_d + x_F

    x_d is the path's reference, its height along the normal frozen at contact (where the approach
    stopped, less the P term's first offset: bumpless); the force integral dominates along whatever
    direction is constrained, free directions track x_d. Both terms start at contact (x_c = x_d before).
    Friction is a tangential force error too: the integral lets the tool trail the path by K_I mu f per
    second (see docs/field-controllers.md).

    Channels: h_cmd (m), x_f (3, m: the force loop's offset), e_f (3, N).
    """

    Params = ParallelParams

    def channels(self) -> dict[str, tuple[int, ...]]:
        return {"h_cmd": (), "x_f": (3,), "e_f": (3,)}

    def reset(self, ctx) -> None:
        super().reset(ctx)
        self.i_f = np.zeros(3)

    def _error(self, obs: Observation) -> np.ndarray:
        return np.asarray(obs.wrench_world[:3], dtype=float) - obs.f_d * np.asarray(obs.normal, dtype=float)

    def _command(self, obs: Observation, e: np.ndarray, contact: bool, p_term: bool = True) -> Command:
        x_f = (self.p.kf * e if p_term else 0.0) + self.p.ki * self.i_f
        (bx, by, bz), n = obs.surface_point, np.asarray(obs.normal, dtype=float)
        pos = np.array([bx, by, bz]) + self.h * n + x_f
        vals = {"h_cmd": float((pos - np.array([bx, by, bz])) @ n), "x_f": x_f, "e_f": e}
        return Command(pos, obs.ref_rot, contact, vals)

    def _touch(self, obs: Observation) -> None:
        # bumpless: x_d's height is where the approach stopped less the P term's first offset, so that x_c
        # along the normal is continuous (in free space x_c = x_d: a K_F f_d offset there would jolt the arm
        # at the start, and its inertial force trip the contact detector in the air)
        self.i_f = np.zeros(3)
        self.h -= self.p.kf * float(self._error(obs) @ np.asarray(obs.normal, dtype=float))

    def _law(self, obs: Observation) -> Command:
        e = self._error(obs)
        self.i_f += e * self.dt
        return self._command(obs, e, True)

    def _free(self, obs: Observation) -> Command:
        return self._command(obs, self._error(obs), False, p_term=False)
