"""TCP kinematics with Pinocchio, built from the same MJCF MuJoCo simulates.

Frames: poses are of the `tcp` site in the world (= UR base) frame; the Jacobian is the 6x6 map from
joint velocities (rad/s) to [linear velocity of the TCP origin (m/s); angular velocity (rad/s)], both
expressed in the world frame (Pinocchio's LOCAL_WORLD_ALIGNED, MuJoCo's `mj_jacSite`).

The per-tick IK step is Pinocchio (pose and Jacobian) plus a small numba-compiled kernel for the
damped least-squares arithmetic: on 6-vectors numpy's per-call overhead (0.5-2 us a call here) is
most of the cost, and the kernel does the ten operations in one call (about 20 us less a tick).

pin 4.1's MJCF parser misplaces sites that sit in bodies merged through fixed joints (it drops the
attachment body's pose), so the TCP and sensor frames are added here from their parent body frame,
which it does place correctly, and the site's local pose read from the compiled MuJoCo model.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
from numba import njit

from cfpc_mj.scene import model as scene_model


@dataclass(frozen=True)
class IKParams:
    """Damped least-squares differential IK. damping: lambda (m, rad); gain: fraction of the pose
    error removed per call; max_step: joint step limit per call (rad)."""

    damping: float = 1e-3
    gain: float = 1.0
    max_step: float = 0.05


def cached_mjcf_file(xml: str) -> Path:
    digest = hashlib.sha1(xml.encode()).hexdigest()[:16]
    path = Path(tempfile.gettempdir()) / f"cfpc_robot_{digest}.xml"
    if not path.exists():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(xml)
        tmp.replace(path)
    return path


class Kinematics:
    """Forward kinematics, Jacobian and DLS IK of the TCP (and the F/T sensor frame)."""

    def __init__(self, xml: str | None = None, ik: IKParams = IKParams()) -> None:
        xml = xml or scene_model.robot_xml()
        full = pin.buildModelFromMJCF(str(cached_mjcf_file(xml)))
        # The spindle's hinge does not move the TCP (the TCP sits on the non-spinning tool body):
        # lock every joint that is not one of the arm's six.
        locked = [full.getJointId(n) for n in full.names[1:] if n not in scene_model.JOINT_NAMES]
        self.model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        self.ik = ik
        mj = mujoco.MjModel.from_xml_string(xml)
        self.tcp_id = self._add_site_frame(mj, scene_model.TCP_SITE, "cfpc_tcp")
        self.sensor_id = self._add_site_frame(mj, scene_model.FT_SITE, "cfpc_ft_sensor")
        self.data = self.model.createData()
        self.q_lower = np.asarray(self.model.lowerPositionLimit, dtype=float)
        self.q_upper = np.asarray(self.model.upperPositionLimit, dtype=float)

    def _add_site_frame(self, mj: mujoco.MjModel, site: str, name: str) -> int:
        sid = mj.site(site).id
        body = mj.body(mj.site_bodyid[sid]).name
        parent = self.model.frames[self.model.getFrameId(body)]
        local = pin.SE3(pin.Quaternion(*mj.site_quat[sid]).toRotationMatrix(), mj.site_pos[sid].copy())
        frame = pin.Frame(name, parent.parentJoint, self.model.getFrameId(body),
                          parent.placement * local, pin.FrameType.OP_FRAME)
        return self.model.addFrame(frame)

    def tcp_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (m, world) and rotation matrix (world <- tcp) at joint angles q (rad)."""
        pin.forwardKinematics(self.model, self.data, q)
        # one conversion of the 4x4 pose (each Pinocchio -> numpy conversion costs ~0.5 us)
        H = pin.updateFramePlacement(self.model, self.data, self.tcp_id).homogeneous
        return H[:3, 3], H[:3, :3]

    def tcp_pose_vel(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TCP position (m, world), rotation (world <- tcp) and linear velocity (m/s, world) at joint
        angles q (rad) and velocities qd (rad/s)."""
        pin.forwardKinematics(self.model, self.data, q, qd)
        H = pin.updateFramePlacement(self.model, self.data, self.tcp_id).homogeneous
        v = pin.getFrameVelocity(self.model, self.data, self.tcp_id, pin.LOCAL_WORLD_ALIGNED).linear
        return H[:3, 3], H[:3, :3], v

    def sensor_rotation(self, q: np.ndarray) -> np.ndarray:
        """Rotation world <- F/T sensor frame at q."""
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.sensor_id)
        return self.data.oMf[self.sensor_id].rotation.copy()

    def sensor_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F/T sensor origin (m, world) and rotation (world <- sensor) at joint angles q (rad)."""
        pin.forwardKinematics(self.model, self.data, q)
        H = pin.updateFramePlacement(self.model, self.data, self.sensor_id).homogeneous
        return H[:3, 3].copy(), H[:3, :3].copy()

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """6 x nv TCP Jacobian (world-aligned, linear rows first) at q."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        return pin.getFrameJacobian(self.model, self.data, self.tcp_id, pin.LOCAL_WORLD_ALIGNED)

    def pose_error(self, q: np.ndarray, p_des: np.ndarray, R_des: np.ndarray) -> np.ndarray:
        """[p_des - p; rotation vector of R_des R^T] (m, rad), world frame."""
        p, R = self.tcp_pose(q)
        return np.concatenate([p_des - p, pin.log3(R_des @ R.T)])

    def ik_step(self, q: np.ndarray, p_des: np.ndarray, R_des: np.ndarray) -> np.ndarray:
        """One damped least-squares step from q towards the TCP pose (p_des, R_des); returns new q:
        dq = J^T (J J^T + damping^2 I)^-1 gain [p_des - p; log3(R_des R^T)], scaled so that
        max |dq| <= max_step, then clipped to the joint limits."""
        # one kinematics pass gives both the pose and the Jacobian (this runs every control tick)
        pin.computeJointJacobians(self.model, self.data, q)
        H = pin.updateFramePlacement(self.model, self.data, self.tcp_id).homogeneous
        J = pin.getFrameJacobian(self.model, self.data, self.tcp_id, pin.LOCAL_WORLD_ALIGNED)
        return _dls_step(J, H, np.asarray(q, dtype=float), np.asarray(p_des, dtype=float),
                         np.asarray(R_des, dtype=float), self.q_lower, self.q_upper,
                         self.ik.damping**2, self.ik.gain, self.ik.max_step)

    def solve_ik(self, q0: np.ndarray, p_des: np.ndarray, R_des: np.ndarray, iters: int = 200,
                 tol: float = 1e-10) -> np.ndarray:
        """Iterate `ik_step` to convergence (for start poses; the control loop takes one step a tick)."""
        q = np.array(q0, dtype=float)
        for _ in range(iters):
            q = self.ik_step(q, p_des, R_des)
            if np.linalg.norm(self.pose_error(q, p_des, R_des)) < tol:
                break
        return q


# Explicit signatures (any layout): compiled at import, never in the middle of a real-time loop.
@njit("float64[:](float64[:, :])", cache=True)
def log3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (rad) of the rotation matrix R (3 x 3), as pin.log3 (tested against it)."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)  # cos(theta)
    wx, wy, wz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]  # 2 sin(theta) x axis
    s = 0.5 * math.sqrt(wx * wx + wy * wy + wz * wz)  # sin(theta)
    th = math.atan2(s, c)  # well conditioned at 0 and at pi, unlike acos(c)
    out = np.empty(3)
    if th < math.pi - 1e-2:
        k = 0.5 if s < 1e-300 else 0.5 * th / s
        out[0], out[1], out[2] = k * wx, k * wy, k * wz
        return out
    # near pi the skew part vanishes: the axis from the diagonal (its largest component taken
    # positive, the sign of the others from the symmetric part), the overall sign from the skew part
    d = 1.0 - c
    ax = math.sqrt(max((R[0, 0] - c) / d, 0.0))
    ay = math.sqrt(max((R[1, 1] - c) / d, 0.0))
    az = math.sqrt(max((R[2, 2] - c) / d, 0.0))
    if ax >= ay and ax >= az:
        ay, az = math.copysign(ay, R[0, 1] + R[1, 0]), math.copysign(az, R[0, 2] + R[2, 0])
        flip = wx < 0.0
    elif ay >= az:
        ax, az = math.copysign(ax, R[0, 1] + R[1, 0]), math.copysign(az, R[1, 2] + R[2, 1])
        flip = wy < 0.0
    else:
        ax, ay = math.copysign(ax, R[0, 2] + R[2, 0]), math.copysign(ay, R[1, 2] + R[2, 1])
        flip = wz < 0.0
    k = (-th if flip else th) / math.sqrt(ax * ax + ay * ay + az * az)
    out[0], out[1], out[2] = k * ax, k * ay, k * az
    return out


@njit("float64[:](float64[:, :], float64[:])", cache=True)
def _cholesky_solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b for a symmetric positive definite A (n x n, small): Cholesky A = L L^T, then two
    triangular solves. Written out: numba's np.linalg.solve took 8-12 s to compile here."""
    n = b.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            v = A[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v / L[j, j]
    y = np.empty(n)
    for i in range(n):
        v = b[i]
        for k in range(i):
            v -= L[i, k] * y[k]
        y[i] = v / L[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        v = y[i]
        for k in range(i + 1, n):
            v -= L[k, i] * x[k]
        x[i] = v / L[i, i]
    return x


@njit("float64[:](float64[:, :], float64[:, :], float64[:], float64[:], float64[:, :], float64[:], float64[:], "
      "float64, float64, float64)", cache=True)
def _dls_step(J: np.ndarray, H: np.ndarray, q: np.ndarray, p_des: np.ndarray, R_des: np.ndarray,
              lo: np.ndarray, hi: np.ndarray, damping2: float, gain: float, max_step: float) -> np.ndarray:
    """Kinematics.ik_step's arithmetic. J: 6 x n world-aligned Jacobian; H: 4 x 4 TCP pose (world).
    Plain loops: these sizes need no BLAS, and numba compiles loops in a fraction of the time."""
    n = q.shape[0]
    R_err = np.empty((3, 3))  # R_des R^T
    for i in range(3):
        for j in range(3):
            R_err[i, j] = R_des[i, 0] * H[j, 0] + R_des[i, 1] * H[j, 1] + R_des[i, 2] * H[j, 2]
    w = log3(R_err)
    err = np.empty(6)
    for i in range(3):
        err[i] = gain * (p_des[i] - H[i, 3])
        err[3 + i] = gain * w[i]
    A = np.empty((6, 6))  # J J^T + damping^2 I
    for i in range(6):
        for j in range(6):
            v = 0.0
            for k in range(n):
                v += J[i, k] * J[j, k]
            A[i, j] = v + (damping2 if i == j else 0.0)
    x = _cholesky_solve(A, err)
    dq = np.empty(n)
    step = 0.0
    for k in range(n):
        v = 0.0
        for i in range(6):
            v += J[i, k] * x[i]
        dq[k] = v
        step = max(step, abs(v))
    scale = max_step / step if step > max_step else 1.0
    out = np.empty(n)
    for k in range(n):
        out[k] = min(max(q[k] + scale * dq[k], lo[k]), hi[k])
    return out


def kinematics_for(scn) -> Kinematics:
    """Pinocchio kinematics of a scenario's arm and tool (robot.arm, grinder.tool_mass / tool_com: the same
    MJCF the simulation runs)."""
    if scn.robot.arm == "ur5e" and scn.grinder.tool_mass is None and scn.grinder.tool_com is None:
        return Kinematics()
    return Kinematics(scene_model.robot_xml(scn.robot.arm, scn.grinder.tool_mass, scn.grinder.tool_com))
