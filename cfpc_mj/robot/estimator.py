"""Contact-wrench estimation: sensor zeroing, tool gravity compensation, Kalman filter (method §1).

Frames: every wrench here is [Fx Fy Fz Tx Ty Tz] (N, N m) in the F/T sensor frame; torques about the
sensor origin. `R_ws` is the rotation world <- sensor. The compensated wrench is the wrench the
environment exerts on the tool.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from filterpy.kalman import KalmanFilter
from numba import njit

GRAVITY_Z = -9.81  # m/s^2, world z (gravity has no other component)


@dataclass(frozen=True)
class ToolParams:
    """Tool-side load of the sensor: mass (kg) and centre of mass (m, sensor frame).
    Defaults are the shipped grinder (assets/ur5e/grinder.xml, body `tool`)."""

    mass: float = 1.35
    com: tuple[float, float, float] = (0.00118338, 0.0, 0.07122988)


def tool_params_for(tool_mass: float | None, tool_com: tuple[float, float, float] | None = None) -> ToolParams:
    """The tool-side load of a scenario's tool (grinder.tool_mass, grinder.tool_com): the shipped grinder
    (both None), the grinder with its tool body made heavier to `tool_mass` kg (cfpc_mj.scene.model: the
    extra mass sits at the tool body's centre of mass, 62.174 mm from the sensor along its z), or, with
    `tool_com` (m, sensor frame), that centre of mass (and tool_mass, or the grinder's mass)."""
    base = ToolParams()
    if tool_com is not None:
        return ToolParams(mass=float(base.mass if tool_mass is None else tool_mass),
                          com=(float(tool_com[0]), float(tool_com[1]), float(tool_com[2])))
    if tool_mass is None:
        return base
    extra = tool_mass - base.mass
    com = [(base.mass * c + extra * e) / tool_mass for c, e in zip(base.com, TOOL_BODY_COM, strict=True)]
    return ToolParams(mass=float(tool_mass), com=(com[0], com[1], com[2]))


#: Centre of mass of the grinder's tool body (m, sensor frame): assets/ur5e/grinder.xml.
TOOL_BODY_COM = (0.0, 0.0, 0.062174)


class GravityCompensator:
    """Removes sensor bias and the tool's weight from raw F/T readings.

    The sensor reads the wrench that holds the tool: at rest, -(tool weight). With a contact wrench
    W_c on the tool, reading = bias - W_gravity - W_c, hence W_c = bias - reading - W_gravity.
    """

    def __init__(self, tool: ToolParams = ToolParams()) -> None:
        self.tool = tool
        self.bias = np.zeros(6)
        self._mg = tool.mass * GRAVITY_Z
        self._com = np.array(tool.com, dtype=float)

    def gravity_wrench(self, R_ws: np.ndarray) -> np.ndarray:
        """Wrench of the tool's weight about the sensor origin, sensor frame."""
        return _gravity_wrench(R_ws, self._mg, self._com)

    def zero(self, readings: np.ndarray, R_ws: np.ndarray) -> None:
        """Zero the sensor from readings (k x 6) taken at rest, free of contact, at rotation R_ws."""
        self.bias = np.mean(np.atleast_2d(readings), axis=0) + self.gravity_wrench(R_ws)

    def compensate(self, reading: np.ndarray, R_ws: np.ndarray) -> np.ndarray:
        """Contact wrench on the tool (sensor frame) from one raw reading."""
        return _compensate(self.bias, np.asarray(reading, dtype=float), R_ws, self._mg, self._com)


# The per-tick arithmetic of the estimator, compiled: on 6- and 12-vectors numpy's per-call overhead
# (0.5-2 us a call on this machine) is most of the cost of a few operations. Explicit signatures
# (any layout) compile at import, never in the middle of a real-time loop.
@njit("float64[:](float64[:, :], float64, float64[:])", cache=True)
def _gravity_wrench(R_ws: np.ndarray, mg: float, com: np.ndarray) -> np.ndarray:
    """[f; c x f] with f = m R^T g, g along world z only (m g_z times the third row of R), about the
    sensor origin in the sensor frame."""
    w = np.empty(6)
    fx, fy, fz = mg * R_ws[2, 0], mg * R_ws[2, 1], mg * R_ws[2, 2]
    cx, cy, cz = com[0], com[1], com[2]
    w[0], w[1], w[2] = fx, fy, fz
    w[3], w[4], w[5] = cy * fz - cz * fy, cz * fx - cx * fz, cx * fy - cy * fx
    return w


@njit("float64[:](float64[:], float64[:], float64[:, :], float64, float64[:])", cache=True)
def _compensate(bias: np.ndarray, reading: np.ndarray, R_ws: np.ndarray, mg: float, com: np.ndarray) -> np.ndarray:
    return bias - reading - _gravity_wrench(R_ws, mg, com)


@njit("Tuple((float64[:], float64[:]))(float64[:, :], float64[:, :], float64[:], float64[:])", cache=True)
def _kalman_steady_step(A: np.ndarray, K: np.ndarray, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One steady-state Kalman step: x_pred = A x, innovation = y - H x_pred (H picks the first m of
    the n states), x = x_pred + K innovation. Returns (x, innovation). Plain loops (12 x 12)."""
    n, m = x.shape[0], y.shape[0]
    x_pred = np.empty(n)
    for i in range(n):
        v = 0.0
        for j in range(n):
            v += A[i, j] * x[j]
        x_pred[i] = v
    innovation = np.empty(m)
    for i in range(m):
        innovation[i] = y[i] - x_pred[i]
    x_new = np.empty(n)
    for i in range(n):
        v = x_pred[i]
        for j in range(m):
            v += K[i, j] * innovation[j]
        x_new[i] = v
    return x_new, innovation


@dataclass(frozen=True)
class KalmanParams:
    """Constant-rate Kalman filter per wrench channel (state: value and its rate).

    meas_std_force/torque: measurement noise std (N, N m). bandwidth_hz: sets the process noise so
    the steady-state filter's natural frequency is about this (q = (2 pi f)^4 r^2 dt).
    steady_state: use the precomputed steady-state gain (fast path, same filter once converged)
    instead of filterpy's full predict/update."""

    meas_std_force: float = 0.2
    meas_std_torque: float = 0.005
    bandwidth_hz: float = 6.0
    steady_state: bool = True


class WrenchKalman:
    """Linear Kalman filter of method §1: X = [W (6); dW/dt (6)], Y = W, A = [[I, dt I], [0, I]]."""

    def __init__(self, params: KalmanParams, dt: float) -> None:
        self.params = params
        self.dt = dt
        I6 = np.eye(6)
        self.A = np.block([[I6, dt * I6], [np.zeros((6, 6)), I6]])
        self.H = np.hstack([I6, np.zeros((6, 6))])
        r = np.array([params.meas_std_force] * 3 + [params.meas_std_torque] * 3)
        self.R = np.diag(np.maximum(r, 1e-6) ** 2)
        w4 = (2 * np.pi * params.bandwidth_hz) ** 4
        q_ch = w4 * np.diag(self.R) * dt  # spectral density of the rate's random walk, per channel
        G = np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        self.Q = np.zeros((12, 12))
        for i in range(6):
            idx = np.ix_([i, i + 6], [i, i + 6])
            self.Q[idx] = q_ch[i] * G
        P = scipy.linalg.solve_discrete_are(self.A.T, self.H.T, self.Q, self.R)
        self.K_ss = np.ascontiguousarray(P @ self.H.T @ np.linalg.inv(self.H @ P @ self.H.T + self.R))
        self.P_ss = P
        self._kf = KalmanFilter(dim_x=12, dim_z=6)
        self._kf.F, self._kf.H, self._kf.Q, self._kf.R = self.A, self.H, self.Q, self.R
        self.x = np.zeros(12)
        self.innovation = np.zeros(6)

    def output_noise_std(self, channel: int = 2, taps: int = 2000) -> float:
        """Std of the steady-state filter's output (N or N m) for white measurement noise of the
        configured std on one channel: sqrt(sum h_k^2) x r, h the filter's impulse response."""
        i = channel
        A2 = self.A[np.ix_([i, i + 6], [i, i + 6])]
        K2 = self.K_ss[[i, i + 6], i]
        x = np.zeros(2)
        energy, y = 0.0, 1.0  # unit impulse on the measurement at k = 0
        for _ in range(taps):
            pred = A2 @ x
            x = pred + K2 * (y - pred[0])
            energy += x[0] ** 2
            y = 0.0
        return float(np.sqrt(energy * self.R[i, i]))

    def reset(self, w0: np.ndarray) -> None:
        """Start at wrench w0 with zero rate (and the steady-state covariance)."""
        self.x = np.concatenate([np.asarray(w0, dtype=float), np.zeros(6)])
        self._kf.x = self.x.copy()
        self._kf.P = self.P_ss.copy()

    def update(self, y: np.ndarray) -> np.ndarray:
        """Filter one measurement y (6); returns the filtered wrench (6). Sets `innovation`."""
        if self.params.steady_state:
            self.x, self.innovation = _kalman_steady_step(self.A, self.K_ss, self.x, np.asarray(y, dtype=float))
        else:
            self._kf.predict()
            self._kf.update(y)
            self.innovation = np.asarray(self._kf.y).ravel()
            self.x = np.asarray(self._kf.x).ravel()
        return self.x[:6]


class WrenchEstimator:
    """Gravity compensation followed by the Kalman filter; `step` returns (raw, filtered) wrenches."""

    def __init__(self, kalman: KalmanParams, dt: float, tool: ToolParams = ToolParams()) -> None:
        self.gravity = GravityCompensator(tool)
        self.kalman = WrenchKalman(kalman, dt)

    def zero(self, readings: np.ndarray, R_ws: np.ndarray) -> None:
        """Zero the sensor at rest (see GravityCompensator.zero) and reset the filter to zero wrench."""
        self.gravity.zero(readings, R_ws)
        self.kalman.reset(np.zeros(6))

    def step(self, reading: np.ndarray, R_ws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(compensated, filtered) wrench of one raw reading at rotation R_ws; the same as
        gravity.compensate then kalman.update, in one compiled call on the steady-state path."""
        g, k = self.gravity, self.kalman
        if not k.params.steady_state:
            raw = g.compensate(reading, R_ws)
            return raw, k.update(raw)
        raw, k.x, k.innovation = _compensate_and_filter(np.asarray(reading, dtype=float), R_ws, g.bias, g._mg,
                                                        g._com, k.A, k.K_ss, k.x)
        return raw, k.x[:6]


@njit("Tuple((float64[:], float64[:], float64[:]))(float64[:], float64[:, :], float64[:], float64, float64[:], "
      "float64[:, :], float64[:, :], float64[:])", cache=True)
def _compensate_and_filter(reading: np.ndarray, R_ws: np.ndarray, bias: np.ndarray, mg: float, com: np.ndarray,
                           A: np.ndarray, K: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """WrenchEstimator.step on the steady-state path: (compensated wrench, new state, innovation)."""
    raw = _compensate(bias, reading, R_ws, mg, com)
    x_new, innovation = _kalman_steady_step(A, K, x, raw)
    return raw, x_new, innovation
