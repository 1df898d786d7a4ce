"""TCP kinematics with Pinocchio, built from the same MJCF MuJoCo simulates.

Frames: poses are of the `tcp` site in the world (= UR base) frame; the Jacobian is the 6x6 map from
joint velocities (rad/s) to [linear velocity of the TCP origin (m/s); angular velocity (rad/s)], both
expressed in the world frame (Pinocchio's LOCAL_WORLD_ALIGNED, MuJoCo's `mj_jacSite`).

pin 4.1's MJCF parser misplaces sites that sit in bodies merged through fixed joints (it drops the
attachment body's pose), so the TCP and sensor frames are added here from their parent body frame,
which it does place correctly, and the site's local pose read from the compiled MuJoCo model.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from . import model as scene_model


@dataclass(frozen=True)
class IKParams:
    """Damped least-squares differential IK. damping: lambda (m, rad); gain: fraction of the pose
    error removed per call; max_step: joint step limit per call (rad)."""

    damping: float = 1e-3
    gain: float = 1.0
    max_step: float = 0.05


def _cached_file(xml: str) -> Path:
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
        full = pin.buildModelFromMJCF(str(_cached_file(xml)))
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
        self._damp_eye = ik.damping**2 * np.eye(6)

    def _add_site_frame(self, mj: mujoco.MjModel, site: str, name: str) -> int:
        sid = mj.site(site).id
        body = mj.body(mj.site_bodyid[sid]).name
        parent = self.model.frames[self.model.getFrameId(body)]
        local = pin.SE3(pin.Quaternion(*mj.site_quat[sid]).toRotationMatrix(), mj.site_pos[sid].copy())
        frame = pin.Frame(name, parent.parentJoint, self.model.getFrameId(body),
                          parent.placement * local, pin.FrameType.OP_FRAME)
        return self.model.addFrame(frame)

    def _update(self, q: np.ndarray) -> None:
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.tcp_id)

    def tcp_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position (m, world) and rotation matrix (world <- tcp) at joint angles q (rad)."""
        pin.forwardKinematics(self.model, self.data, q)
        # one conversion of the 4x4 pose (each Pinocchio -> numpy conversion costs ~0.5 us)
        H = pin.updateFramePlacement(self.model, self.data, self.tcp_id).homogeneous
        return H[:3, 3], H[:3, :3]

    def sensor_rotation(self, q: np.ndarray) -> np.ndarray:
        """Rotation world <- F/T sensor frame at q."""
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.sensor_id)
        return self.data.oMf[self.sensor_id].rotation.copy()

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
        """One damped least-squares step from q towards the TCP pose (p_des, R_des); returns new q."""
        # one kinematics pass gives both the pose and the Jacobian (this runs every control tick)
        pin.computeJointJacobians(self.model, self.data, q)
        H = pin.updateFramePlacement(self.model, self.data, self.tcp_id).homogeneous
        err = np.concatenate([p_des - H[:3, 3], pin.log3(R_des @ H[:3, :3].T)])
        J = pin.getFrameJacobian(self.model, self.data, self.tcp_id, pin.LOCAL_WORLD_ALIGNED)
        A = J @ J.T + self._damp_eye
        # J J^T + lambda^2 I is symmetric positive definite: LAPACK's Cholesky solve, called directly,
        # costs ~2 us against ~9 us for np.linalg.solve's wrapper on a 6 x 6 system
        _, x, info = lapack.dposv(A, self.ik.gain * err)
        dq = J.T @ (x if info == 0 else np.linalg.solve(A, self.ik.gain * err))
        step = max(map(abs, dq.tolist()))  # ndarray.max's Python wrapper costs more than this on 6 values
        if step > self.ik.max_step:
            dq *= self.ik.max_step / step
        return np.minimum(np.maximum(q + dq, self.q_lower), self.q_upper)

    def solve_ik(self, q0: np.ndarray, p_des: np.ndarray, R_des: np.ndarray, iters: int = 200,
                 tol: float = 1e-10) -> np.ndarray:
        """Iterate `ik_step` to convergence (for start poses; the control loop takes one step a tick)."""
        q = np.array(q0, dtype=float)
        for _ in range(iters):
            q = self.ik_step(q, p_des, R_des)
            if np.linalg.norm(self.pose_error(q, p_des, R_des)) < tol:
                break
        return q
