"""Scenarios are data: `scenarios/*.yaml`, validated on load with pydantic.

Units: N, m, s, Hz. Frames: world (robot base), z up. Errors name the file, the field and what is
allowed (`ScenarioError`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, ValidationInfo, model_validator

from cfpc_mj.errors import CfpcError
from cfpc_mj.resources import scenarios_dir
from cfpc_mj.scene.surfaces.base import SURFACE_REGISTRY, SurfaceCfgBase, SurfaceFileError, surface_cfg_union

PROFILE_NAMES = ("constant", "variable")


class ScenarioError(CfpcError, ValueError):
    """A scenario could not be found or is invalid; the message is meant for the user."""


class _Strict(BaseModel):
    """Base of every scenario section: unknown fields are errors, and so is a NaN or an infinity in
    any float field (tuples and lists of floats included): `.nan` in a YAML would otherwise reach the
    physics and the metrics."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


#: The scenario's `surface:` section: one config class per kind, chosen by `kind` (cfpc_mj/scene/surfaces/base.py
#: registers plane, slope, curved, stepped; cfpc_mj/scene/surfaces/kinds.py complex, heightfield, mesh). Each
#: builds the true surface (what is there) and the nominal one (what the controller is told).
SurfaceCfg = surface_cfg_union()


class SineCfg(_Strict):
    amplitude: float = Field(ge=0, description="N")
    freq_hz: float = Field(gt=0, le=5)
    start: float = Field(0.0, ge=0, description="s after first contact")


class ProfileCfg(_Strict):
    """Desired contact force against time since first contact (s). `knots` are (t, f) pairs,
    linearly interpolated and held after the last; `sine` is added from its start on."""

    knots: list[tuple[float, float]] = Field(min_length=1)
    sine: SineCfg | None = None

    @model_validator(mode="after")
    def _check(self) -> ProfileCfg:
        ts = [t for t, _ in self.knots]
        if any(b < a for a, b in zip(ts, ts[1:], strict=False)):
            raise ValueError("knot times must be non-decreasing")
        if any(f < 0 or f > 100 for _, f in self.knots):
            raise ValueError("knot forces must be in [0, 100] N")
        return self


class PathCfg(_Strict):
    """Approach along the nominal normal, contact, dwell, then traverse along the nominal surface."""

    s_start: float = Field(-0.06, description="path coordinate of the approach (m)")
    s_end: float = Field(0.06, description="path coordinate where the traverse ends (m)")
    start_height: float = Field(0.02, gt=0, le=0.1, description="start above the nominal surface (m)")
    approach_speed: float = Field(0.01, gt=0, le=0.05, description="m/s")
    approach_ramp: float = Field(0.2, ge=0, le=2.0,
                                 description="s to reach the approach speed (constant acceleration): a step in "
                                             "speed shakes the tool and its inertia reads as force")
    approach_depth: float = Field(0.01, ge=0, le=0.03,
                                  description="free-space reference aims this far below nominal (m)")
    dwell: float = Field(1.5, ge=0, description="s in contact before the traverse starts")
    traverse_speed: float = Field(0.02, gt=0, le=0.1, description="m/s")


class TimingCfg(_Strict):
    duration: float = Field(10.0, gt=0, le=600, description="s")
    control_rate: float = Field(500.0, ge=50, le=1000, description="Hz")
    physics_dt: float = Field(0.001, gt=0, le=0.004, description="s")

    @model_validator(mode="after")
    def _check(self) -> TimingCfg:
        ratio = 1.0 / (self.control_rate * self.physics_dt)
        if abs(ratio - round(ratio)) > 1e-6:
            # name the rates that work with this physics step (between the field's 50 and 1000 Hz)
            ok = [r for n in range(1, 201) if 50 <= (r := 1.0 / (n * self.physics_dt)) <= 1000
                  and abs(r - round(r)) < 1e-9]
            raise ValueError(f"control_rate {self.control_rate:g} Hz is not a whole number of physics steps of "
                             f"{self.physics_dt * 1e3:g} ms; allowed rates: {', '.join(f'{r:g}' for r in ok)} Hz")
        return self


#: Sensor profiles: datasheet figures (sources in docs/world-profiles.md). Each maps SensorCfg field
#: names to values; a field given explicitly in the scenario's `sensor:` overrides the profile's.
#: noise_*: std of the sensor's output at rest (N, N m); quant_*: resolution (N, N m); bias_*:
#: constant offset (N, N m, sensor frame); bias_drift_*: random-walk drift of the bias (N/sqrt(s),
#: N m/sqrt(s)); bandwidth_hz: first-order low-pass on the output (Hz, 0 = none); sample_rate_hz:
#: the sensor's own rate (Hz, 0 = a new sample every control tick; slower: the last sample is held).
SENSOR_PROFILES: dict[str, dict[str, Any]] = {
    # The paper's sensor (Sunrise NRS-6050-D80): +-500 N / +-10 N m, resolution 0.015 N / 0.31e-3 N m,
    # response < 1 kHz. The datasheet gives no noise std: 0.2 N / 5 mN m is the project's assumption
    # (today's default); no drift figure: none.
    "nrs-6050-d80": dict(noise_force=0.2, noise_torque=0.005, quant_force=0.015, quant_torque=0.00031,
                         bias_force=(0.8, -0.5, 1.2), bias_torque=(0.02, -0.01, 0.015),
                         bias_drift_force=0.0, bias_drift_torque=0.0, bandwidth_hz=1000.0,
                         sample_rate_hz=1000.0),
    # UR e-Series built-in F/T sensor (UR5e datasheet): force precision 3.5 N, accuracy 4.0 N; torque
    # precision 0.2 N m, accuracy 0.3 N m. Precision taken as the noise std (a UR5 CB internal sensor
    # was measured at std 3.6 N). Drift: the part of the accuracy precision does not explain,
    # sqrt(4.0^2 - 3.5^2) = 1.94 N (sqrt(0.3^2 - 0.2^2) = 0.22 N m), reached as one std of a random
    # walk after 600 s (an assumption: UR publishes no drift rate): 0.079 N/sqrt(s), 0.0091 N m/sqrt(s).
    # Read at the controller's 500 Hz (ft_raw_wrench); no published bandwidth, resolution: none modelled.
    "ur-e-builtin": dict(noise_force=3.5, noise_torque=0.2, quant_force=0.0, quant_torque=0.0,
                         bias_force=(2.0, -1.5, 3.0), bias_torque=(0.1, -0.05, 0.08),
                         bias_drift_force=0.079, bias_drift_torque=0.0091, bandwidth_hz=0.0,
                         sample_rate_hz=500.0),
    # Robotiq FT 300 (instruction manual: data stream at 100 Hz, forces sent as N x 100 and moments as
    # N m x 1000 in 16-bit integers: 0.01 N / 0.001 N m steps). Noise: std 0.6 N measured by a user
    # beside the UR5 internal sensor on the same load; torque noise 0.015 N m and the drift
    # (0.02 N/sqrt(s), 0.001 N m/sqrt(s)) are assumptions (no published figure).
    "robotiq-ft300": dict(noise_force=0.6, noise_torque=0.015, quant_force=0.01, quant_torque=0.001,
                          bias_force=(1.0, -0.8, 1.5), bias_torque=(0.03, -0.02, 0.02),
                          bias_drift_force=0.02, bias_drift_torque=0.001, bandwidth_hz=0.0,
                          sample_rate_hz=100.0),
}
SENSOR_PROFILE_NAMES = tuple(SENSOR_PROFILES)


#: The sections a world file (`cfpc-bench identify`'s world.yaml, `emulate --world`) may hold: `robot:` and
#: `sensor:` (whole profiles, as a scenario's sections), `surface:` (only the part's stiffness and damping),
#: `tool:` (the load on the F/T sensor: `mass` kg and `com` m in the sensor frame, the scenario's
#: grinder.tool_mass / grinder.tool_com).
WORLD_SECTIONS = ("robot", "sensor", "surface", "tool")
WORLD_SURFACE_FIELDS = ("k_e", "damping")
WORLD_TOOL_FIELDS = ("mass", "com")


def _is_world_path(name: object) -> bool:
    return isinstance(name, str) and name.endswith((".yaml", ".yml"))


def load_world(path: str | Path, base_dir: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """A world file: a mapping with a `robot:` and/or `sensor:` section (each a profile as in a
    scenario) and optionally `surface:` with k_e / damping; other top-level keys (e.g. `identified:`,
    what identify measured) are kept but not used. A relative path is taken from `base_dir` (the
    scenario's folder) if given and the file is there, else from the working directory.
    Raises ScenarioError (one line) when the file is missing or is not a world profile."""
    p = Path(path)
    if not p.is_absolute() and base_dir is not None and (Path(base_dir) / p).is_file():
        p = Path(base_dir) / p
    if not p.is_file():
        raise ScenarioError(f"world file not found: {p}")
    try:
        raw = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ScenarioError(f"{p} is not a readable YAML world file: {' '.join(str(exc).split())}") from None
    if not isinstance(raw, dict) or not any(isinstance(raw.get(k), dict) for k in ("robot", "sensor")):
        raise ScenarioError(f"{p} is not a world profile: it needs a `robot:` and/or `sensor:` section "
                            "(as `cfpc-bench identify` writes in world.yaml)")
    for k in WORLD_SECTIONS:
        if k in raw and not isinstance(raw[k], dict):
            raise ScenarioError(f"{p}: `{k}:` must be a mapping of fields")
    bad = set(raw.get("surface") or {}) - set(WORLD_SURFACE_FIELDS)
    if bad:
        raise ScenarioError(f"{p}: `surface:` of a world file may set only {', '.join(WORLD_SURFACE_FIELDS)}, "
                            f"got {sorted(bad)}")
    bad = set(raw.get("tool") or {}) - set(WORLD_TOOL_FIELDS)
    if bad:
        raise ScenarioError(f"{p}: `tool:` of a world file may set only {', '.join(WORLD_TOOL_FIELDS)}, "
                            f"got {sorted(bad)}")
    for k in ("robot", "sensor"):  # a profile file naming another profile file: not followed
        if isinstance(raw.get(k), dict) and _is_world_path(raw[k].get("profile")):
            raise ScenarioError(f"{p}: `{k}.profile` must name a built-in profile, not another file")
    return raw


def apply_world(scn: Scenario, path: str | Path) -> Scenario:
    """The scenario in the world of a world file (`run --world FILE`): its `robot:` and `sensor:`
    sections replace the scenario's, its `surface:` k_e / damping override the scenario's surface, its
    `tool:` mass / com set the scenario's grinder.tool_mass / tool_com (the simulated tool and the gravity
    compensation; a `tool:` without `com` keeps the grinder's model of where extra mass sits).
    Raises ScenarioError (one line) when the file is not a world profile or does not fit the scenario."""
    world = load_world(path)
    d = scn.model_dump()
    for k in ("robot", "sensor"):
        if isinstance(world.get(k), dict):
            d[k] = dict(world[k])
    if world.get("surface"):
        d["surface"] = {**d["surface"], **world["surface"]}
    if world.get("tool"):
        t = world["tool"]
        d["grinder"] = {**d["grinder"], "tool_mass": t.get("mass", d["grinder"].get("tool_mass")),
                        "tool_com": t.get("com")}
    try:
        return Scenario.model_validate(d)
    except ValidationError as exc:
        raise ScenarioError(_format_error(Path(path), exc).replace("invalid scenario", "world file", 1)) from None


def _merge_profile(data: Any, profiles: dict[str, dict[str, Any]], section: str | None = None,
                   info: ValidationInfo | None = None) -> Any:
    """Before validation: the named profile's figures, then the fields given explicitly over them.
    An unknown profile name is left for the field's Literal check (its error lists the allowed names).
    A profile that is a path to a world file (`profile: my-cell/world.yaml`) takes that file's `section`
    (robot or sensor; relative to the scenario's folder, else the working directory)."""
    if isinstance(data, dict) and section is not None and _is_world_path(data.get("profile")):
        base_dir = (info.context or {}).get("base_dir") if info is not None else None
        world = load_world(data["profile"], base_dir)
        sec = world.get(section)
        if not isinstance(sec, dict):
            raise ScenarioError(f"world file {data['profile']} has no `{section}:` section")
        rest = {k: v for k, v in data.items() if k != "profile"}
        return {**_merge_profile(dict(sec), profiles), **rest}
    if isinstance(data, dict) and data.get("profile") in profiles:
        return {**profiles[data["profile"]], **data}
    return data


class SensorCfg(_Strict):
    """F/T sensor model (MuJoCo adds no noise of its own). Sensor frame; N, N m, s, Hz.

    `profile` names a sensor of SENSOR_PROFILES whose datasheet figures replace the defaults below;
    fields given explicitly override the profile's. With no profile, the defaults are the project's
    idealised sensor (no drift, no low-pass, a sample every tick). Read the noise through
    `noise_std()`, not the fields."""

    profile: Literal["nrs-6050-d80", "ur-e-builtin", "robotiq-ft300"] | None = Field(
        None, description="named sensor (datasheet figures); explicit fields override it")
    noise_force: float = Field(0.2, ge=0, description="Gaussian std of the output at rest (N)")
    noise_torque: float = Field(0.005, ge=0, description="Gaussian std of the output at rest (N m)")
    quant_force: float = Field(0.015, ge=0, description="resolution (N)")
    quant_torque: float = Field(0.0003, ge=0, description="resolution (N m)")
    bias_force: tuple[float, float, float] = (0.8, -0.5, 1.2)
    bias_torque: tuple[float, float, float] = (0.02, -0.01, 0.015)
    bias_drift_force: float = Field(0.0, ge=0, description="random-walk drift of the bias (N/sqrt(s))")
    bias_drift_torque: float = Field(0.0, ge=0, description="random-walk drift of the bias (N m/sqrt(s))")
    bandwidth_hz: float = Field(0.0, ge=0, description="first-order low-pass on the output (Hz; 0 = none)")
    sample_rate_hz: float = Field(0.0, ge=0, le=10000,
                                  description="the sensor's sample rate (Hz; 0 = every control tick; slower "
                                              "than the control rate: the last sample is held)")
    lag_ticks: int = Field(1, ge=0, le=5, description="transport delay of the reading (control ticks)")

    @model_validator(mode="before")
    @classmethod
    def _profile(cls, data: Any, info: ValidationInfo) -> Any:
        return _merge_profile(data, SENSOR_PROFILES, "sensor", info)

    def noise_std(self) -> tuple[float, float]:
        """Effective noise of the reading (force N, torque N m): the std of the sensor's output at
        rest, profile and overrides resolved (the low-pass is scaled so that its output has this std;
        a slow sensor holds samples, which leaves the std per tick unchanged). Drift comes on top of
        it (bias_drift_*). What the Kalman filter and the contact threshold use."""
        return self.noise_force, self.noise_torque

    @property
    def world(self) -> str:
        """A label of the sensor for listings."""
        return {None: "idealised sensor", "nrs-6050-d80": "NRS-6050-D80 (paper)",
                "ur-e-builtin": "built-in sensor", "robotiq-ft300": "Robotiq FT 300"}[self.profile]


@dataclass(frozen=True)
class RobotProfileInfo:
    """What a robot profile is expected to measure like (the figures tests/test_profiles.py checks):
    delay_ms: command-to-actual delay of a joint (ms; time to half of a small joint step);
    bandwidth_hz: -3 dB bandwidth of actual against commanded joint position (Hz); source: where the
    figures come from."""

    delay_ms: float
    bandwidth_hz: float
    source: str


#: Robot profiles: servo model and servoJ parameters (sources in docs/world-profiles.md).
ROBOT_PROFILES: dict[str, dict[str, Any]] = {
    # today's simulation: the commanded joint targets go straight to MuJoCo's position servos
    "ideal": dict(servo="ideal", cycle_hz=500.0, delay_cycles=0, lookahead_time=0.1, gain=300.0),
    # the paper's UR5 (CB3, 125 Hz control box); servoJ parameters of the UR client library's defaults
    # (lookahead 0.03 s, gain 2000), one cycle (8 ms) of transport
    "ur5-cb3": dict(servo="ur-servoj", cycle_hz=125.0, delay_cycles=1, lookahead_time=0.03, gain=2000.0),
    # UR5e (500 Hz control box); the published UR10e figure's servoj(q, 0.002, 0.03, 1200): 34 ms
    # command to actual, of which 4-6 ms communication (2-3 cycles): 3 cycles
    "ur5e": dict(servo="ur-servoj", cycle_hz=500.0, delay_cycles=3, lookahead_time=0.03, gain=1200.0),
    # UR10e (e-Series, 500 Hz): the same servoJ figures (they were measured on a UR10e) on the UR10e arm
    "ur10e": dict(servo="ur-servoj", cycle_hz=500.0, delay_cycles=3, lookahead_time=0.03, gain=1200.0,
                  arm="ur10e"),
}
ROBOT_PROFILE_NAMES = tuple(ROBOT_PROFILES)
#: servoJ gain at which the smoothing's time constant equals lookahead_time (URScript's default gain)
SERVOJ_GAIN_REF = 300.0

ROBOT_PROFILE_INFO: dict[str, RobotProfileInfo] = {
    "ideal": RobotProfileInfo(13.5, 16.0, "measured on the simulated arm before the profiles existed "
                                          "(equivalent delay 13.5 ms at 1-2 Hz, -3 dB near 16 Hz)"),
    # bandwidth: the servo model is linear and in series, so |H| = |H_ideal| x first-order smoothing;
    # with the ideal arm's measured gain curve (a 15% resonance near 10 Hz) that puts -3 dB at 13.3 Hz
    # (tau 11.6 ms, 13.7 Hz corner) at 125 Hz control
    "ur5-cb3": RobotProfileInfo(35.0, 13.3, "delay: UR5 CB3, ~35 ms command to joint state "
                                            "(Universal_Robots_ROS2_Driver issue 1311); bandwidth: the model"),
    # the same with tau 15 ms (10.6 Hz corner) at 500 Hz control: 12.2 Hz
    "ur5e": RobotProfileInfo(34.0, 12.2, "delay: UR10e, ~34 ms with servoj lookahead 0.03 s gain 1200 "
                                         "(Universal_Robots_Client_Library issue 86); bandwidth: the model"),
}


class ForceModeCfg(_Strict):
    """The constants of the robot's own force_mode law that UR does not document (cfpc_mj.robot.force_mode,
    where each is explained; the defaults are the identified values, docs/ur-force-mode.md)."""

    k0_lin: float = Field(0.032, gt=0, le=1.0, description="force-error-to-velocity gain at gain scaling 1 "
                                                              "((m/s)/(N s))")
    k0_rot: float = Field(3.2, gt=0, le=100.0, description="the same, rotational axes ((rad/s)/(N m s))")
    c0: float = Field(0.0, ge=0, le=1.0, description="velocity decay per 2 ms cycle at damping 0 (1)")
    c1: float = Field(0.05, ge=0, le=1.0, description="velocity decay per 2 ms cycle per unit of damping (1)")
    kp_lin: float = Field(0.0, ge=0, le=1.0, description="proportional force-to-velocity gain ((m/s)/N)")
    wrench_lp_tau_s: float = Field(0.00246, ge=0, le=0.1, description="low-pass on the robot's wrench (s)")
    wrench_delay_ticks: int = Field(0, ge=0, le=20, description="delay of the robot's wrench before the law "
                                                               "(control-box cycles)")


class RobotCfg(_Strict):
    """The arm's servo interface. `profile` names one of ROBOT_PROFILES; fields given explicitly
    override the profile's.

    servo "ideal": joint position targets go straight to MuJoCo's position servos (today's behaviour).
    servo "ur-servoj": a model of a UR control box running servoJ: the target waits `delay_cycles`
    control-box cycles (1 / cycle_hz s each: transport and the box's own cycle), then passes a
    first-order smoothing with time constant tau = lookahead_time * sqrt(SERVOJ_GAIN_REF / gain)
    (tau = lookahead at URScript's default gain 300; a larger gain tracks more stiffly, as the time
    constant of a tracker whose gain is a stiffness goes as 1/sqrt(gain)), then the joint servo.
    lookahead_time and gain are also what the RTDE backend sends with servoJ. `servo_tau` (s), when set,
    is the smoothing's time constant itself (a measured one: `cfpc-bench identify` writes it beside the
    lookahead and gain it sent, so that a run over RTDE sends those and the simulation smooths as
    measured); it holds for those settings only."""

    profile: Literal["ideal", "ur5-cb3", "ur5e", "ur10e"] = Field("ideal", description="named robot")
    arm: Literal["ur5e", "ur10e"] = Field("ur5e", description="arm model (assets/<arm>/<arm>.xml)")
    servo: Literal["ideal", "ur-servoj"] = Field("ideal", description="servo model")
    cycle_hz: float = Field(500.0, ge=50, le=1000, description="control-box cycle rate (Hz)")
    delay_cycles: int = Field(0, ge=0, le=20, description="transport delay (control-box cycles)")
    lookahead_time: float = Field(0.1, ge=0.03, le=0.2, description="servoJ lookahead_time (s)")
    gain: float = Field(300.0, ge=100, le=2000, description="servoJ gain (1)")
    servo_tau: float | None = Field(None, gt=0, le=0.5,
                                    description="ur-servoj smoothing time constant (s), measured at this "
                                                "lookahead_time and gain; None: lookahead_time x "
                                                "sqrt(300 / gain)")
    force_mode: ForceModeCfg = Field(default_factory=ForceModeCfg, description="the robot's force_mode law")

    @model_validator(mode="before")
    @classmethod
    def _profile(cls, data: Any, info: ValidationInfo) -> Any:
        return _merge_profile(data, ROBOT_PROFILES, "robot", info)

    @property
    def delay_s(self) -> float:
        """Transport delay (s)."""
        return self.delay_cycles / self.cycle_hz

    @property
    def smoothing_tau(self) -> float:
        """Time constant of the servoJ smoothing (s; the ur-servoj model): servo_tau when measured, else
        lookahead_time x sqrt(300 / gain)."""
        if self.servo_tau is not None:
            return self.servo_tau
        return self.lookahead_time * (SERVOJ_GAIN_REF / self.gain) ** 0.5

    @property
    def world(self) -> str:
        """A label of the arm for listings."""
        return {"ideal": "idealised", "ur5-cb3": "UR5 CB3", "ur5e": "UR5e", "ur10e": "UR10e"}[self.profile]


class GrinderCfg(_Strict):
    """The grinding spindle and the material-removal model (cfpc_mj/analysis/grinding.py)."""

    spindle_rpm: float = Field(3000.0, ge=0, le=6000, description="disc speed (rev/min; 0 = not spinning)")
    preston_k: float = Field(5.0e-12, ge=0, le=1e-9, description="Preston coefficient k_p (1/Pa)")
    contact_radius: float = Field(0.0087, gt=0, le=0.1,
                                  description="distance of the contact from the spin axis (m); the shipped disc: "
                                              "50 mm cap x sin(10 deg) inclination")


    tool_mass: float | None = Field(None, gt=0.35, le=20,
                                    description="mass on the tool side of the F/T sensor (kg); None: the shipped "
                                                "grinder's 1.35 kg; more is added to the tool body at its centre "
                                                "of mass (e.g. a heavy flange-mounted actuator)")
    tool_com: tuple[float, float, float] | None = Field(
        None, description="centre of mass of everything on the tool side of the F/T sensor (m, sensor frame); "
                          "None: the grinder's, with tool_mass's extra mass at the tool body's centre of mass. "
                          "Set (e.g. by `cfpc-bench identify`'s `tool:` section of a world file): the simulated "
                          "tool body is placed so that the tool side has it, and gravity compensation uses it")

    @model_validator(mode="after")
    def _tool_com_in_reach(self) -> GrinderCfg:
        if self.tool_com is not None and max(abs(x) for x in self.tool_com) > 0.3:
            raise ValueError(f"tool_com {list(self.tool_com)} m: each coordinate within 0.3 m of the sensor")
        return self


class SafetyCfg(_Strict):
    force_limit: float = Field(120.0, gt=0, description="|F| that stops the run (N)")


class Scenario(_Strict):
    name: str
    description: str = ""
    surface: SurfaceCfg
    profiles: dict[str, ProfileCfg] = Field(..., description="desired-force profiles by name (e.g. constant, "
                                                                 "variable, f35)")
    default_profile: str = "constant"
    path: PathCfg = PathCfg()
    timing: TimingCfg = TimingCfg()
    sensor: SensorCfg = SensorCfg()
    robot: RobotCfg = RobotCfg()
    grinder: GrinderCfg = GrinderCfg()
    safety: SafetyCfg = SafetyCfg()
    seed: int = 0

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        bad = [k for k in self.profiles if not (k and k.replace("-", "_").isidentifier())]
        if bad:
            raise ValueError(f"profile names must be words (letters, digits, - or _), got {bad}")
        if self.default_profile not in self.profiles:
            raise ValueError(f"default_profile {self.default_profile!r} is not among profiles")
        if self.path.s_end <= self.path.s_start:
            raise ValueError("path.s_end must be greater than path.s_start")
        self.surface.check_path(self.path.s_start, self.path.s_end)
        if self.robot.servo == "ur-servoj" and self.timing.control_rate > self.robot.cycle_hz + 1e-9:
            raise ValueError(f"timing.control_rate {self.timing.control_rate:g} Hz is faster than the robot's "
                             f"control box (robot.cycle_hz {self.robot.cycle_hz:g} Hz, profile "
                             f"{self.robot.profile!r}): servoJ cannot take commands faster than its cycle")
        return self


class _SurfaceCommon(SurfaceCfgBase):
    """The fields every surface kind has (for the message of a scenario with an unknown kind)."""

    model_config = ConfigDict(extra="ignore", frozen=True)


def builtin_names() -> list[str]:
    """Names of the shipped scenarios (file stems in scenarios/)."""
    return sorted(p.stem for p in scenarios_dir().glob("*.yaml"))


def refresh_surface_kinds() -> None:
    """Rebuild the scenario model after a surface kind was registered (surfaces.register_surface)."""
    global SurfaceCfg
    SurfaceCfg = surface_cfg_union()
    Scenario.model_fields["surface"].annotation = SurfaceCfg
    Scenario.model_rebuild(force=True)


def _format_error(path: Path, err: ValidationError) -> str:
    for e in err.errors():  # a workpiece file or its path: one line says it all
        exc = (e.get("ctx") or {}).get("error")
        if isinstance(exc, SurfaceFileError):
            return f"invalid scenario {path}: {exc}"
    lines = [f"invalid scenario {path}:"]
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "union_tag_invalid" and e["loc"] == ("surface",):
            loc = "surface.kind"
            msg = f"got {e['ctx']['tag']!r}; allowed: {e['ctx']['expected_tags']}"
            lines.append(f"  {loc}: {msg}")
            try:  # the fields every kind has, checked all the same
                _SurfaceCommon.model_validate(e["input"])
            except ValidationError as common:
                lines += [f"  surface.{'.'.join(str(x) for x in c['loc'])}: field required"
                          for c in common.errors() if c["type"] == "missing"]
            continue
        if e["loc"][:1] == ("surface",) and len(e["loc"]) > 1 and e["loc"][1] in SURFACE_REGISTRY:
            loc = ".".join(str(x) for x in (e["loc"][0], *e["loc"][2:]))  # drop the union's tag
        if e["type"] == "literal_error":
            msg = f"got {e.get('input')!r}; allowed: {e['ctx']['expected']}"
        elif e["type"] == "missing":
            msg = "field required"
        elif e["type"] == "extra_forbidden":
            msg = "unknown field"
        elif e["type"] == "finite_number":
            msg = f"got {e.get('input')!r}; must be a finite number (no NaN or infinity)"
        lines.append(f"  {loc}: {msg}")
    if len(lines) == 2:  # one problem: one line
        return f"{lines[0]} {lines[1].strip()}"
    return "\n".join(lines)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name, or a YAML file by path. Raises ScenarioError for the user."""
    text = str(name_or_path)
    path = Path(text)
    if not (path.suffix in (".yaml", ".yml") or path.exists()):
        names = builtin_names()
        if text not in names:
            raise ScenarioError(f"unknown scenario {text!r}; built-in scenarios: {', '.join(names)} "
                                "(or give a path to a .yaml file)")
        path = scenarios_dir() / f"{text}.yaml"
    if not path.is_file():
        raise ScenarioError(f"scenario file not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ScenarioError(f"{path} is not a text (UTF-8) file; a scenario is a YAML file") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc.strerror or exc}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path} is not valid YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: the top level must be a mapping of fields")
    raw.setdefault("name", path.stem)
    try:  # base_dir: a workpiece file named relative to the scenario's folder
        return Scenario.model_validate(raw, context={"base_dir": str(path.parent.resolve())})
    except ValidationError as exc:
        raise ScenarioError(_format_error(path, exc)) from None
