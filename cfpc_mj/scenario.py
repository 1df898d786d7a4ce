"""Scenarios are data: `scenarios/*.yaml`, validated on load with pydantic.

Units: N, m, s, Hz. Frames: world (robot base), z up. Errors name the file, the field and what is
allowed (`ScenarioError`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .paths import scenarios_dir

PROFILE_NAMES = ("constant", "variable")


class ScenarioError(ValueError):
    """A scenario could not be found or is invalid; the message is meant for the user."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SurfaceCfg(_Strict):
    """The true surface and what the controller is told about it."""

    kind: Literal["plane", "slope", "curved", "stepped"]
    origin: tuple[float, float, float] = Field(description="nominal surface point at s = 0, world (m)")
    angle_deg: float = Field(0.0, ge=-45, le=45, description="slope angle, rising along +x (deg)")
    radius: float = Field(0.25, gt=0.05, le=5.0, description="curved: cylinder radius (m)")
    step_height: float = Field(0.0, ge=0.0, le=0.01, description="stepped: height of the step up (m)")
    step_at: float = Field(0.0, description="stepped: path coordinate of the step (m)")
    k_e: float = Field(2.0e4, gt=0, le=1e6, description="true contact stiffness (N/m)")
    damping: float = Field(40.0, ge=0, description="contact damping (N s/m)")
    friction: float = Field(0.3, ge=0, le=2, description="sliding friction coefficient")
    offset: float = Field(-0.004, ge=-0.02, le=0.02,
                          description="true minus nominal location along the surface normal (m)")
    k_e_nominal_factor: float = Field(3.0, gt=0,
                                      description="controller's nominal stiffness = k_e x this factor")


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
            raise ValueError("1 / (control_rate * physics_dt) must be an integer number of physics steps")
        return self


class SensorCfg(_Strict):
    """F/T sensor model (MuJoCo adds no noise of its own)."""

    noise_force: float = Field(0.2, ge=0, description="Gaussian std (N)")
    noise_torque: float = Field(0.005, ge=0, description="Gaussian std (N m)")
    quant_force: float = Field(0.015, ge=0, description="resolution (N)")
    quant_torque: float = Field(0.0003, ge=0, description="resolution (N m)")
    bias_force: tuple[float, float, float] = (0.8, -0.5, 1.2)
    bias_torque: tuple[float, float, float] = (0.02, -0.01, 0.015)
    lag_ticks: int = Field(1, ge=0, le=5, description="transport delay of the reading (control ticks)")


class GrinderCfg(_Strict):
    """The grinding spindle and the material-removal model (cfpc_mj/grinding.py)."""

    spindle_rpm: float = Field(3000.0, ge=0, le=6000, description="disc speed (rev/min; 0 = not spinning)")
    preston_k: float = Field(5.0e-12, ge=0, le=1e-9, description="Preston coefficient k_p (1/Pa)")
    contact_radius: float = Field(0.0087, gt=0, le=0.1,
                                  description="distance of the contact from the spin axis (m); the shipped disc: "
                                              "50 mm cap x sin(10 deg) inclination")


class SafetyCfg(_Strict):
    force_limit: float = Field(120.0, gt=0, description="|F| that stops the run (N)")


class Scenario(_Strict):
    name: str
    description: str = ""
    surface: SurfaceCfg
    profiles: dict[Literal["constant", "variable"], ProfileCfg]
    default_profile: Literal["constant", "variable"] = "constant"
    path: PathCfg = PathCfg()
    timing: TimingCfg = TimingCfg()
    sensor: SensorCfg = SensorCfg()
    grinder: GrinderCfg = GrinderCfg()
    safety: SafetyCfg = SafetyCfg()
    seed: int = 0

    @model_validator(mode="after")
    def _check(self) -> Scenario:
        if self.default_profile not in self.profiles:
            raise ValueError(f"default_profile {self.default_profile!r} is not among profiles")
        if self.path.s_end <= self.path.s_start:
            raise ValueError("path.s_end must be greater than path.s_start")
        return self


def builtin_names() -> list[str]:
    """Names of the shipped scenarios (file stems in scenarios/)."""
    return sorted(p.stem for p in scenarios_dir().glob("*.yaml"))


def _format_error(path: Path, err: ValidationError) -> str:
    lines = [f"invalid scenario {path}:"]
    for e in err.errors():
        loc = ".".join(str(x) for x in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "literal_error":
            msg = f"got {e.get('input')!r}; allowed: {e['ctx']['expected']}"
        elif e["type"] == "missing":
            msg = "field required"
        elif e["type"] == "extra_forbidden":
            msg = "unknown field"
        lines.append(f"  {loc}: {msg}")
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
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path} is not valid YAML: {exc}") from None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: the top level must be a mapping of fields")
    raw.setdefault("name", path.stem)
    try:
        return Scenario.model_validate(raw)
    except ValidationError as exc:
        raise ScenarioError(_format_error(path, exc)) from None
