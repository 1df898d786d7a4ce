"""MuJoCo model geometry as Rerun primitives, and the arm posed per control tick from joint angles.

Frames: every entity here lives directly under `world/` (world frame = robot base, z up, metres).
Each geom gets its own entity whose static shape is expressed in the geom's local frame (MuJoCo's
convention: cylinders and capsules along local z, centred); a per-tick `Transform3D` on the same
entity places that frame in the world (`geom_xpos`, `geom_xmat` from `mj_kinematics`).

Entity names (stable, see `cfpc_mj.viz.rerun_log`):
  world/arm/<body>/<geom>     UR5e links (posed every tick)
  world/tool/<body>/<geom>    F/T sensor, spindle, disc (posed every tick)
  world/surface/<geom>        workpiece at its model pose (static; the mount deflection is not traced)
  world/floor                 floor plane (static)
`<body>` is the MuJoCo body name without the attachment prefix (`ur5e/`, `grinder/`); `<geom>` is the
geom name, or `geom<k>` (k-th geom of that body) for unnamed geoms.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation

from ..model import JOINT_NAMES

#: Thickness (m) used to draw MuJoCo planes (infinite in MuJoCo, a flat box in the viewer).
PLANE_THICKNESS = 0.001


@dataclass(frozen=True)
class GeomEntity:
    """One drawable geom: its entity path, MuJoCo id and whether it moves with the joints."""

    path: str
    geom_id: int
    moving: bool


def _short(name: str) -> str:
    """Body name without the mjcf attachment prefixes ('ur5e/grinder/tool' -> 'tool')."""
    return name.rsplit("/", 1)[-1] or "world"


def geom_entities(m: mujoco.MjModel) -> list[GeomEntity]:
    """Entity paths of all drawable geoms of a scene (see the module docstring)."""
    out: list[GeomEntity] = []
    per_body: dict[int, int] = {}
    for g in range(m.ngeom):
        body = int(m.geom_bodyid[g])
        k = per_body.get(body, 0)
        per_body[body] = k + 1
        body_name = m.body(body).name
        geom_name = m.geom(g).name
        # Unnamed geoms get mjcf names like 'ur5e//unnamed_geom_3': use a per-body index instead.
        leaf = geom_name.rsplit("/", 1)[-1] if geom_name and "unnamed" not in geom_name else f"geom{k}"
        moving = _has_dof_ancestor(m, body)
        if body == 0:
            path = "world/floor" if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE else f"world/static/{leaf}"
        elif "workpiece" in body_name:
            path, moving = f"world/surface/{leaf}", False  # the slide deflection is not in the trace
        elif "grinder/" in body_name:
            path = f"world/tool/{_short(body_name)}/{leaf}"
        else:
            path = f"world/arm/{_short(body_name)}/{leaf}"
        out.append(GeomEntity(path, g, moving))
    return out


def _has_dof_ancestor(m: mujoco.MjModel, body: int) -> bool:
    while body > 0:
        if m.body_dofnum[body] > 0:
            return True
        body = int(m.body_parentid[body])
    return False


def _rgba(m: mujoco.MjModel, g: int) -> np.ndarray:
    return (np.clip(m.geom_rgba[g], 0.0, 1.0) * 255).astype(np.uint8)


def geom_archetype(m: mujoco.MjModel, g: int) -> rr.AsComponents | None:
    """The static shape of geom g in its own frame (m), or None for unsupported types (hfield, sdf)."""
    t = m.geom_type[g]
    size = m.geom_size[g]
    color = [_rgba(m, g)]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        return rr.Boxes3D(half_sizes=[size], colors=color, fill_mode="solid")
    if t == G.mjGEOM_PLANE:
        return rr.Boxes3D(half_sizes=[[size[0], size[1], PLANE_THICKNESS]], centers=[[0, 0, -PLANE_THICKNESS]],
                          colors=color, fill_mode="solid")
    if t == G.mjGEOM_CYLINDER:  # MuJoCo: radius, half-length; centred on local z like Rerun's
        return rr.Cylinders3D(lengths=[2 * size[1]], radii=[size[0]], colors=color, fill_mode="solid")
    if t == G.mjGEOM_CAPSULE:  # Rerun's capsule starts at the origin; MuJoCo's is centred
        return rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[[0, 0, -size[1]]],
                             colors=color)
    if t == G.mjGEOM_SPHERE:
        return rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], colors=color, fill_mode="solid")
    if t == G.mjGEOM_ELLIPSOID:
        return rr.Ellipsoids3D(half_sizes=[size], colors=color, fill_mode="solid")
    if t == G.mjGEOM_MESH:
        mid = int(m.geom_dataid[g])
        v0, nv = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
        f0, nf = m.mesh_faceadr[mid], m.mesh_facenum[mid]
        return rr.Mesh3D(vertex_positions=m.mesh_vert[v0:v0 + nv], triangle_indices=m.mesh_face[f0:f0 + nf],
                         albedo_factor=color[0])
    return None


def arm_qpos_adr(m: mujoco.MjModel) -> np.ndarray:
    """qpos addresses of the six arm joints (JOINT_NAMES order), whatever the attachment prefix."""
    adr = []
    for jn in JOINT_NAMES:
        ids = [j for j in range(m.njnt) if m.joint(j).name == jn or m.joint(j).name.endswith("/" + jn)]
        if not ids:
            raise KeyError(f"joint {jn!r} not found in the MuJoCo model")
        adr.append(int(m.jnt_qposadr[ids[0]]))
    return np.asarray(adr)


class ArmPoser:
    """Computes world poses of the moving geoms for a batch of joint-angle rows (rad)."""

    def __init__(self, m: mujoco.MjModel) -> None:
        self.m = m
        self.d = mujoco.MjData(m)
        self.adr = arm_qpos_adr(m)
        self.entities = [e for e in geom_entities(m) if geom_archetype(m, e.geom_id) is not None]
        self.moving = [e for e in self.entities if e.moving]
        self._ids = np.array([e.geom_id for e in self.moving], dtype=int)

    def static_pose(self, g: int) -> tuple[np.ndarray, np.ndarray]:
        """World translation (m) and quaternion (x, y, z, w) of geom g at the model's qpos0."""
        self.d.qpos[:] = self.m.qpos0
        mujoco.mj_kinematics(self.m, self.d)
        quat = Rotation.from_matrix(self.d.geom_xmat[g].reshape(3, 3)).as_quat()
        return self.d.geom_xpos[g].copy(), quat

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For q (n,6) rad: translations (k,n,3) m and quaternions (k,n,4) xyzw of the k moving geoms."""
        n = len(q)
        pos = np.empty((n, len(self._ids), 3))
        mat = np.empty((n, len(self._ids), 9))
        self.d.qpos[:] = self.m.qpos0
        for i in range(n):
            # Kinematics only (no dynamics): ~1 us per tick; NaN rows (unfilled) keep the last pose.
            if np.all(np.isfinite(q[i])):
                self.d.qpos[self.adr] = q[i]
                mujoco.mj_kinematics(self.m, self.d)
            pos[i] = self.d.geom_xpos[self._ids]
            mat[i] = self.d.geom_xmat[self._ids]
        quat = Rotation.from_matrix(mat.reshape(-1, 3, 3)).as_quat().reshape(n, len(self._ids), 4)
        return pos.transpose(1, 0, 2), quat.transpose(1, 0, 2)
