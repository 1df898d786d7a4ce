"""Scene assembly with dm_control's `mjcf`: UR5e arm + F/T sensor and grinder + workpiece.

`robot_xml()` is the arm with the tool attached at the flange (the model Pinocchio loads);
`scene_xml(...)` adds the floor, light and the compliant workpiece of one surface.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")  # headless machines: dm_control probes a GL backend on import

from dm_control import mjcf  # noqa: E402

from cfpc_mj.resources import arm_file, assets_dir  # noqa: E402
from cfpc_mj.scene.surfaces.base import (
    Surface,  # noqa: E402
    add_workpiece,  # noqa: E402
)

JOINT_NAMES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "elbow_joint",
    "wrist_1_joint",
    "wrist_2_joint",
    "wrist_3_joint",
)
HOME_Q = (-1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0)

#: Names in the assembled model (the tool is attached under the `grinder/` namespace).
TCP_SITE = "grinder/tcp"
FT_SITE = "grinder/ft_sensor"
TOOL_BODY = "grinder/tool"
FORCE_SENSOR = "grinder/ft_force"
TORQUE_SENSOR = "grinder/ft_torque"
TOOL_GEOM = "grinder/disc_face"
SPINDLE_JOINT = "grinder/spindle"
SPINDLE_ACTUATOR = "grinder/spindle_motor"
#: Arm models (assets/<arm>/<arm>.xml), with the same joint, actuator and site names.
ARMS = ("ur5e", "ur10e")
#: Mass on the tool side of the F/T sensor in the shipped grinder (kg): tool body 1.15 + disc 0.2.
GRINDER_TOOL_MASS = 1.35
#: The grinder's body that takes a heavier tool's extra mass (at its own centre of mass).
TOOL_MASS_BODY = "tool"


def robot_prefix(arm: str = "ur5e") -> str:
    """In the full scene the robot is attached under its model name: scene names are prefix + robot names."""
    return f"{arm}/"


#: The UR5e's prefix (the default arm).
ROBOT_PREFIX = robot_prefix("ur5e")


@dataclass(frozen=True)
class PhysicsOptions:
    """MuJoCo options of a scene. timestep in s."""

    timestep: float = 0.001


def _robot(arm_name: str = "ur5e", tool_mass: float | None = None,
           tool_com: tuple[float, float, float] | None = None) -> mjcf.RootElement:
    if arm_name not in ARMS:
        raise ValueError(f"unknown arm {arm_name!r}; known: {', '.join(ARMS)}")
    arm = mjcf.from_path(str(arm_file(arm_name)))
    tool = mjcf.from_path(str(assets_dir() / "grinder.xml"))
    if tool_com is not None:
        _set_tool_load(tool, GRINDER_TOOL_MASS if tool_mass is None else tool_mass, tool_com)
    elif tool_mass is not None:
        _add_tool_mass(tool, tool_mass - GRINDER_TOOL_MASS)
    arm.find("site", "attachment_site").attach(tool)
    # the arm's `home` key knows six joints; the tool adds the spindle (at rest in the key)
    home = arm.find("key", "home")
    home.qpos = [*HOME_Q, 0.0]
    home.ctrl = [*HOME_Q, 0.0]
    return arm


def _add_tool_mass(tool: mjcf.RootElement, extra: float) -> None:
    """A heavier tool (e.g. a flange-mounted actuator left on the arm): `extra` kg added to the tool
    body at its own centre of mass, its inertia scaled with its mass."""
    if extra < -1.0:
        raise ValueError(f"tool mass must be at least {GRINDER_TOOL_MASS - 1.0:.2f} kg (the disc and sensor half)")
    inertial = tool.find("body", TOOL_MASS_BODY).inertial
    scale = (inertial.mass + extra) / inertial.mass
    inertial.mass = inertial.mass + extra
    inertial.diaginertia = [x * scale for x in inertial.diaginertia]


def _set_tool_load(tool: mjcf.RootElement, mass: float, com: tuple[float, float, float]) -> None:
    """A tool side of `mass` kg with its centre of mass at `com` (m, sensor frame = the tool body's frame:
    the `ft_sensor` site sits at its origin): the tool body's mass and centre of mass are set so that it and
    the disc (unchanged) together have them; its inertia is scaled with its mass."""
    body = tool.find("body", TOOL_MASS_BODY)
    disc = tool.find("body", "disc")
    m_d = float(disc.inertial.mass)
    c_d = [float(a) + float(b) for a, b in zip(disc.pos, disc.inertial.pos, strict=True)]
    m_t = mass - m_d
    if m_t < 0.05:
        raise ValueError(f"tool mass {mass:g} kg: at least {m_d + 0.05:.2f} kg (the disc and the sensor's tool side)")
    inertial = body.inertial
    scale = m_t / inertial.mass
    inertial.mass = m_t
    inertial.pos = [(mass * c - m_d * cd) / m_t for c, cd in zip(com, c_d, strict=True)]
    inertial.diaginertia = [x * scale for x in inertial.diaginertia]


def robot_xml(arm: str = "ur5e", tool_mass: float | None = None,
              tool_com: tuple[float, float, float] | None = None) -> str:
    """MJCF of the arm with sensor and tool (no workpiece): what kinematics and Pinocchio use.
    arm: one of ARMS; tool_mass: kg on the tool side of the sensor (None: the shipped grinder); tool_com: its
    centre of mass (m, sensor frame; None: the grinder's, a heavier tool's extra mass at the tool body's)."""
    return _robot(arm, tool_mass, tool_com).to_xml_string()


def scene_xml(true_surface: Surface, k_e: float, c_e: float, friction: float,
              options: PhysicsOptions = PhysicsOptions(), arm: str = "ur5e", tool_mass: float | None = None,
              tool_com: tuple[float, float, float] | None = None) -> str:
    """MJCF of the full cell: robot, floor, light and the compliant workpiece on its true location."""
    scene = mjcf.RootElement(model=f"cfpc_{true_surface.kind}")
    scene.option.timestep = options.timestep
    scene.option.integrator = "implicitfast"
    scene.compiler.angle = "radian"
    scene.visual.get_children("global").offwidth = 640
    scene.worldbody.add("light", pos=[0, 0, 2.0], dir=[0, 0, -1], directional=True)
    scene.worldbody.add("geom", name="floor", type="plane", size=[1.5, 1.5, 0.05],
                        rgba=[0.3, 0.32, 0.35, 1], contype=0, conaffinity=0)
    scene.worldbody.attach(_robot(arm, tool_mass, tool_com))
    add_workpiece(scene.worldbody, true_surface, k_e=k_e, c_e=c_e, friction=friction)
    return scene.to_xml_string()
