"""The one small interface every backend (MuJoCo simulation, RTDE robot) implements.

A backend owns time. The runner calls, once per control tick:
    reading = backend.read()      # joint angles and the raw F/T wrench now
    backend.command(q_target)     # joint position targets (rad), like UR's servoJ
    backend.step()                # advance to the next tick (simulate, or wait for the period)
Controllers never see the backend; they see readings and return commands.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass(slots=True)
class Reading:
    """One sample. t: s since start. q: joint angles (rad). qd: joint velocities (rad/s).
    wrench: raw F/T reading [Fx Fy Fz Tx Ty Tz] (N, N m) in the sensor frame, as the sensor gives it
    (bias and tool gravity included; sign: the wrench the tool exerts on the sensor's flange side).
    f_true: ground-truth contact force along the tool axis (N, compressive > 0); NaN if unknown."""

    t: float
    q: np.ndarray
    qd: np.ndarray
    wrench: np.ndarray
    f_true: float = float("nan")


class BackendError(RuntimeError):
    """A backend failed (link lost, watchdog, safety stop); the message says why."""


class Backend(Protocol):
    """Read state and wrench, send a joint command, advance one control tick."""

    control_dt: float  #: control period (s)

    def reset(self, q0: np.ndarray) -> Reading:
        """Bring the arm to q0 (rad), at rest, and return the first reading."""
        ...

    def read(self) -> Reading:
        """The latest sample."""
        ...

    def command(self, q_target: np.ndarray) -> None:
        """Joint position targets (rad) for the servo."""
        ...

    def step(self) -> None:
        """Advance to the next control tick."""
        ...

    def close(self) -> None:
        """Stop motion and release resources (safe to call twice)."""
        ...
