"""Parametric surfaces: the geometry a path follows and the compliant workpiece that MuJoCo simulates.

Frames: world frame, z up, metres. A surface is parametrised by the path coordinate `s` (m, arc length
along the traverse, measured from the surface origin along +x). `point(s)` is the surface point and
`normal(s)` the unit outward normal (pointing out of the material, towards the tool).

Stiffness in physical units (see assets/ur5e/README.md): the workpiece is a light rigid body on a slide
joint along `mount_axis` with joint stiffness `k_e` (N/m) and damping `c_e` (N s/m); the geom contact
itself is made very stiff, so the force/deflection the tool sees is `k_e` (in series with a much
stiffer contact). On the curved surface the stiffness along the local normal is `k_e cos^2(phi)`,
phi being the angle between the normal and the mount axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SURFACE_KINDS = ("plane", "slope", "curved", "stepped")

#: Workpiece contact: a stiff contact (time constant 2 ms, solimp close to 1) so that the compliant
#: mount dominates the series stiffness (measured in tests/test_surfaces.py).
CONTACT_SOLREF = (0.002, 1.0)
CONTACT_SOLIMP = (0.99, 0.999, 0.0005, 0.5, 2.0)
WORKPIECE_MASS = 0.2  # kg, moving part of the compliant mount


@dataclass(frozen=True)
class SurfaceGeometry:
    """Geometry of one surface (nominal or true: the true one is the nominal shifted by `offset`).

    kind: one of SURFACE_KINDS. origin: world point (m) of the surface at s = 0.
    angle: slope angle (rad), rising along +x. radius: cylinder radius (m), axis along world y.
    step_height (m) and step_at (m along s): a step up on the stepped surface.
    offset: shift of the whole surface along `mount_axis` (m), true minus nominal.
    """

    kind: str
    origin: tuple[float, float, float]
    angle: float = 0.0
    radius: float = 0.25
    step_height: float = 0.0
    step_at: float = 0.0
    offset: float = 0.0
    half_width: float = 0.08
    half_length: float = 0.15

    def __post_init__(self) -> None:
        # Floats precomputed once: point/normal run every control tick, and numpy costs ~1 us a call on
        # 3-vectors (frozen dataclass: set through object.__setattr__; not fields, not in eq or repr).
        ax, ay, az = self._mount_axis_xyz()
        ox, oy, oz = (float(v) for v in self.origin)
        object.__setattr__(self, "_axis", (ax, ay, az))
        object.__setattr__(self, "_base_xyz", (ox + self.offset * ax, oy + self.offset * ay, oz + self.offset * az))
        object.__setattr__(self, "_dir", (float(np.cos(self.angle)), 0.0, float(np.sin(self.angle))))

    def _mount_axis_xyz(self) -> tuple[float, float, float]:
        if self.kind == "slope":
            return -float(np.sin(self.angle)), 0.0, float(np.cos(self.angle))
        return 0.0, 0.0, 1.0

    @property
    def mount_axis(self) -> np.ndarray:
        """Unit axis of the workpiece's compliant slide (world): the plane/slope normal, else z."""
        return np.array(self._axis)

    def point_xyz(self, s: float) -> tuple[float, float, float]:
        """Surface point (world, m) at path coordinate s (m), as floats."""
        bx, by, bz = self._base_xyz
        if self.kind == "slope":
            dx, _, dz = self._dir
            return bx + s * dx, by, bz + s * dz
        if self.kind == "curved":
            phi, r = s / self.radius, self.radius
            return bx + r * math.sin(phi), by, (bz - r) + r * math.cos(phi)
        if self.kind == "stepped" and s >= self.step_at:
            return bx + s, by, bz + self.step_height
        return bx + s, by, bz

    def normal_xyz(self, s: float) -> tuple[float, float, float]:
        """Unit outward normal (world) at path coordinate s, as floats; the stepped surface reports its
        flat normal."""
        if self.kind == "slope":
            return self._axis
        if self.kind == "curved":
            phi = s / self.radius
            return math.sin(phi), 0.0, math.cos(phi)
        return 0.0, 0.0, 1.0

    def point(self, s: float) -> np.ndarray:
        """Surface point (world, m) at path coordinate s (m)."""
        return np.array(self.point_xyz(s))

    def normal(self, s: float) -> np.ndarray:
        """Unit outward normal (world) at path coordinate s; the stepped surface reports its flat normal."""
        return np.array(self.normal_xyz(s))

    def tangent_xyz(self, s: float) -> tuple[float, float, float]:
        """Unit tangent (world) along +s, as floats (the surfaces curve in the world x-z plane only)."""
        nx, _, nz = self.normal_xyz(s)
        return nz, 0.0, -nx

    def tangent(self, s: float) -> np.ndarray:
        """Unit tangent (world) along +s."""
        return np.array(self.tangent_xyz(s))


def add_workpiece(worldbody, geom: SurfaceGeometry, k_e: float, c_e: float, friction: float) -> None:
    """Add the compliant workpiece for `geom` (the true surface) to a dm_control mjcf worldbody.

    k_e: mount stiffness (N/m); c_e: mount damping (N s/m); friction: sliding friction coefficient.
    """
    axis = geom.mount_axis
    base = np.asarray(geom.origin, dtype=float) + geom.offset * axis
    # The slide lives in a frame whose z is the mount axis; the body origin sits at the surface origin.
    if geom.kind == "slope":
        quat = [np.cos(-geom.angle / 2), 0.0, np.sin(-geom.angle / 2), 0.0]
    else:
        quat = [1.0, 0.0, 0.0, 0.0]
    body = worldbody.add("body", name="workpiece", pos=base.tolist(), quat=quat, gravcomp=1)
    body.add("joint", name="workpiece_mount", type="slide", axis=[0, 0, 1],
             stiffness=k_e, damping=c_e, armature=0.0)
    body.add("inertial", pos=[0, 0, -0.01], mass=WORKPIECE_MASS, diaginertia=[1e-3, 1e-3, 1e-3])
    # condim 1: the solver's soft friction cone chatters (stick-slip at the timestep) when a tool held
    # by a compliant arm slides; Coulomb friction is applied by the backend instead (sim.py).
    contact = dict(contype=0, conaffinity=1, condim=1, friction=[friction, 0.005, 0.0001],
                   solref=list(CONTACT_SOLREF), solimp=list(CONTACT_SOLIMP), density=0,
                   rgba=[0.62, 0.64, 0.68, 1.0], group=1)
    hl, hw, t = geom.half_length, geom.half_width, 0.01
    if geom.kind in ("plane", "slope"):
        body.add("geom", name="surface", type="box", size=[hl, hw, t], pos=[0, 0, -t], **contact)
    elif geom.kind == "curved":
        body.add("geom", name="surface", type="cylinder", size=[geom.radius, hw],
                 pos=[0, 0, -geom.radius], quat=[np.sqrt(0.5), np.sqrt(0.5), 0, 0], **contact)
    elif geom.kind == "stepped":
        lo_len = (geom.step_at + hl) / 2
        hi_len = (hl - geom.step_at) / 2
        body.add("geom", name="surface", type="box", size=[lo_len, hw, t],
                 pos=[geom.step_at - lo_len, 0, -t], **contact)
        body.add("geom", name="surface_step", type="box", size=[hi_len, hw, t + geom.step_height / 2],
                 pos=[geom.step_at + hi_len, 0, -t + geom.step_height / 2], **contact)
    else:
        raise ValueError(f"unknown surface kind {geom.kind!r}; allowed: {', '.join(SURFACE_KINDS)}")
