"""MuJoCo backend: the UR5e grinding cell, with an F/T sensor model (noise, quantisation, bias, delay)
and a servo model between the commanded joint targets and MuJoCo's position servos.

Servo (scenario `robot:`): "ideal" sends the targets straight to the position actuators; "ur-servoj"
models a UR control box running servoJ: the target waits `robot.delay_cycles` control-box cycles
(rounded to physics steps), then passes a first-order smoothing with time constant
`robot.smoothing_tau` (s), updated every physics step, and only then reaches the joint servos.

Sensor profiles (scenario `sensor:`) add, when set: a random-walk drift of the bias (N/sqrt(s), drawn
from a generator of its own so the noise stream is the same with or without it), a first-order
low-pass on the output (white noise scaled so that the output's std is `noise_*`), and a sample
rate slower than the control rate (the last sample is held). With none of them set the sensor model
is the original one, bit for bit.

Physics runs at `timing.physics_dt`; one control tick is `n_sub` physics steps. The raw reading is
MuJoCo's force/torque sensor at the `ft_sensor` site (sensor frame), plus the sensor model.
Friction: MuJoCo's soft friction cone chatters when a tool on a compliant arm slides (measured:
4-9 N peak-to-peak on a 10 N contact at 5-20 mm/s, gone with a frictionless contact), so contacts are
frictionless in the solver and the backend applies a regularised Coulomb force instead, each physics
step: F_t = -mu F_n v_t / sqrt(|v_t|^2 + v_eps^2) at the contact point, on the disc and (opposite) on
the workpiece, F_n from the previous step, as Cartesian applied wrenches (which the F/T sensor sees).
With the disc spinning (sliding speed >> v_eps) it is updated once per control tick instead.

Ground truth `f_true`: the tool-workpiece contact force along the tool axis (N, compressive > 0).
"""

from __future__ import annotations

import math
from collections import deque

import mujoco
import numpy as np
from numba import njit

from cfpc_mj.backends.base import PhysicsUnstable, Reading
from cfpc_mj.backends.control_box import SimForceMode
from cfpc_mj.robot.estimator import tool_params_for
from cfpc_mj.robot.force_mode import ForceModeParams
from cfpc_mj.scene import model as scene_model
from cfpc_mj.scene.scenario import Scenario
from cfpc_mj.scene.surfaces.base import Surface

ARM_ACTUATORS = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
#: Sliding speed (m/s) below which friction fades out linearly; keeps the explicit friction stable.
FRICTION_V_EPS = 0.005
#: Sensor-noise samples drawn per call to the generator (the same stream as one draw per tick, fewer calls).
NOISE_BLOCK = 1024


def _as_slice(idx: np.ndarray) -> slice | np.ndarray:
    """A contiguous ascending index array as a slice (numpy's basic indexing is several times cheaper)."""
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def true_surface(scn: Scenario) -> Surface:
    """The surface as it really is (the scenario's surface layer: surface.true_surface())."""
    return scn.surface.true_surface()


def nominal_surface(scn: Scenario) -> Surface:
    """The surface as the controller believes it to be (surface.nominal_surface(); e.g. the stepped
    surface without its step, a file's part where the file says)."""
    return scn.surface.nominal_surface()


class SimBackend:
    """MuJoCo simulation of the cell behind the Backend interface."""

    def __init__(self, scn: Scenario, seed: int | None = None) -> None:
        t = scn.timing
        self.scenario = scn
        self.control_dt = 1.0 / t.control_rate
        self.n_sub = int(round(self.control_dt / t.physics_dt))
        geom = true_surface(scn)
        xml = scene_model.scene_xml(geom, k_e=scn.surface.k_e, c_e=scn.surface.damping,
                                    friction=scn.surface.friction,
                                    options=scene_model.PhysicsOptions(timestep=t.physics_dt),
                                    arm=scn.robot.arm, tool_mass=scn.grinder.tool_mass,
                                    tool_com=scn.grinder.tool_com)
        self.xml = xml
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        P = scene_model.robot_prefix(scn.robot.arm)
        self._qadr = np.array([m.joint(P + j).qposadr[0] for j in scene_model.JOINT_NAMES])
        self._dadr = np.array([m.joint(P + j).dofadr[0] for j in scene_model.JOINT_NAMES])
        self._f_adr = m.sensor(P + scene_model.FORCE_SENSOR).adr[0]
        self._t_adr = m.sensor(P + scene_model.TORQUE_SENSOR).adr[0]
        self._tool_geom = m.geom(P + scene_model.TOOL_GEOM).id
        self._tcp = m.site(P + scene_model.TCP_SITE).id
        self._arm_act = np.array([m.actuator(P + a).id for a in ARM_ACTUATORS])
        self._q_sl, self._qd_sl, self._act_sl = _as_slice(self._qadr), _as_slice(self._dadr), _as_slice(self._arm_act)
        self._ctrl_lo = m.actuator_ctrlrange[self._arm_act, 0].copy()
        self._ctrl_hi = m.actuator_ctrlrange[self._arm_act, 1].copy()
        self._spindle_act = m.actuator(P + scene_model.SPINDLE_ACTUATOR).id
        self._spindle_dof = m.joint(P + scene_model.SPINDLE_JOINT).dofadr[0]
        self.spindle_speed = scn.grinder.spindle_rpm * 2 * np.pi / 60.0  # rad/s
        # When the disc's own sliding speed dwarfs the regularisation speed, friction is a force of
        # constant size along a direction set by the spin: holding it over one control tick is safe
        # (and 2-8x cheaper). Without spin it is viscous near zero speed and must be updated each step.
        self._friction_per_tick = scn.grinder.contact_radius * self.spindle_speed > 20 * FRICTION_V_EPS
        sc = scn.sensor
        self._noise = np.array([sc.noise_force] * 3 + [sc.noise_torque] * 3)
        self._quant = np.array([sc.quant_force] * 3 + [sc.quant_torque] * 3)
        self._bias = np.array([*sc.bias_force, *sc.bias_torque])
        self._rng = np.random.default_rng(scn.seed if seed is None else seed)
        self._noise_buf = np.empty((0, 6))
        self._noise_i = 0
        # force then torque, adjacent in sensordata (the model declares them in that order): one slice
        self._ft_sl = (slice(self._f_adr, self._f_adr + 6) if self._t_adr == self._f_adr + 3 else
                       np.r_[self._f_adr:self._f_adr + 3, self._t_adr:self._t_adr + 3].astype(np.intp))
        # The F/T sensor is only read after a tick's last physics step: the steps before it run with
        # sensors off (sensors do not feed back into the dynamics; the sensor stage costs ~25% of a step).
        self._flags_on = m.opt.disableflags
        self._flags_nosensor = m.opt.disableflags | mujoco.mjtDisableBit.mjDSBL_SENSOR.value
        self._lag: deque[np.ndarray] = deque(maxlen=sc.lag_ticks + 1)
        # -- the extended sensor model (profiles): off unless one of its effects is set
        rate = sc.sample_rate_hz if 0.0 < sc.sample_rate_hz < t.control_rate else t.control_rate
        self._sens_ext = (sc.bias_drift_force > 0 or sc.bias_drift_torque > 0 or sc.bandwidth_hz > 0
                          or rate < t.control_rate)
        self._sens_per_tick = rate * self.control_dt  # sensor samples per control tick (<= 1)
        self._sens_phase = 0.0
        sample_dt = 1.0 / rate
        self._lp_a = 1.0 - math.exp(-2 * math.pi * sc.bandwidth_hz * sample_dt) if sc.bandwidth_hz > 0 else 1.0
        # white noise into the low-pass such that its output has the std of the profile
        # (a first-order discrete low-pass passes a / (2 - a) of the variance of white noise)
        self._noise_in = self._noise * math.sqrt((2.0 - self._lp_a) / self._lp_a)
        self._walk_step = np.array([sc.bias_drift_force] * 3 + [sc.bias_drift_torque] * 3) * math.sqrt(sample_dt)
        self._walk = np.zeros(6)
        self._lp_y = np.zeros(6)
        self._held: np.ndarray | None = None
        self._drift_rng = np.random.default_rng([scn.seed if seed is None else seed, 0xD21F7])
        self._drift_buf = np.empty((0, 6))
        self._drift_i = 0
        # -- the servo model
        rb = scn.robot
        self._servoj = rb.servo == "ur-servoj"
        self._sj_n = int(round(rb.delay_s / t.physics_dt)) + 1  # delay line: delay in physics steps + 1
        self._sj_ring = np.zeros((self._sj_n, len(self._arm_act)))
        self._sj_i = 0
        self._sj_target = np.zeros(len(self._arm_act))
        self._sj_y = np.zeros(len(self._arm_act))
        self._sj_a = 1.0 - math.exp(-t.physics_dt / rb.smoothing_tau)
        self._cf = np.zeros(6)
        self._mu = scn.surface.friction
        self._tool_body = int(m.geom_bodyid[self._tool_geom])
        self._jac_a = np.zeros((3, m.nv))
        self._jac_b = np.zeros((3, m.nv))
        # -- the control box's force mode (off until a controller asks for it; costs nothing until then)
        self._fm: SimForceMode | None = None
        self._fm_step = 0
        self._bad_qacc = int(mujoco.mjtWarning.mjWARN_BADQACC)
        self._fm_every = max(1, int(round(1.0 / (rb.cycle_hz * t.physics_dt))))  # physics steps per box cycle
        self._q_motion = np.zeros(len(self._arm_act))
        self._ft_site = m.site(P + scene_model.FT_SITE).id
        self._tool_params = tool_params_for(scn.grinder.tool_mass, scn.grinder.tool_com)

    # -- Backend interface -------------------------------------------------------------------------
    def reset(self, q0: np.ndarray) -> Reading:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[self._qadr] = q0
        self.data.ctrl[self._arm_act] = q0
        # the spindle is up to speed before the run starts, as on the cell
        self.data.ctrl[self._spindle_act] = self.spindle_speed
        self.data.qvel[self._spindle_dof] = self.spindle_speed
        if self._servoj:
            self._sj_ring[:] = q0
            self._sj_target[:] = q0
            self._sj_y[:] = q0
            self._sj_i = 0
        mujoco.mj_forward(self.model, self.data)
        self._lag.clear()
        self._walk[:] = 0.0
        self._held = None
        self._sens_phase = 0.0
        self._sample()
        while len(self._lag) < self._lag.maxlen:
            self._lag.append(self._lag[0])
        return self.read()

    def _next_noise(self) -> np.ndarray:
        """The next tick's sensor noise (N, N m): std times the generator's next 6 standard-normal draws,
        drawn NOISE_BLOCK ticks at a time."""
        if self._noise_i >= len(self._noise_buf):
            self._noise_buf = self._noise * self._rng.standard_normal((NOISE_BLOCK, 6))
            self._noise_i = 0
        self._noise_i += 1
        return self._noise_buf[self._noise_i - 1]

    def _next_drift(self) -> np.ndarray:
        """The next sensor sample's standard-normal draws for the bias random walk (own generator)."""
        if self._drift_i >= len(self._drift_buf):
            self._drift_buf = self._drift_rng.standard_normal((NOISE_BLOCK, 6))
            self._drift_i = 0
        self._drift_i += 1
        return self._drift_buf[self._drift_i - 1]

    def _sample(self) -> None:
        """One F/T reading of the sensor model, into the delay line (once per control tick)."""
        if not self._sens_ext:
            self._lag.append(_sensor_sample(self.data.sensordata[self._ft_sl], self._bias, self._next_noise(),
                                            self._quant))
            return
        # the sensor's own clock: a new sample when its phase wraps, else the last one held
        if self._held is not None:
            self._sens_phase += self._sens_per_tick
            if self._sens_phase < 1.0 - 1e-9:
                self._lag.append(self._held)
                return
            self._sens_phase -= 1.0
        first = self._held is None
        self._held = _sensor_sample_ext(self.data.sensordata[self._ft_sl], self._bias, self._next_noise(),
                                        self._noise_in, self._noise, self._quant, self._walk, self._walk_step,
                                        self._next_drift(), self._lp_y, self._lp_a, first)
        self._lag.append(self._held)

    def read(self) -> Reading:
        d = self.data
        return Reading(t=d.time, q=d.qpos[self._q_sl].copy(), qd=d.qvel[self._qd_sl].copy(),
                       wrench=self._lag[0], f_true=self.contact_force())  # samples are never modified

    def command(self, q_target: np.ndarray) -> None:
        """Joint position targets (rad), clipped to the actuators' range; through the servo model. In
        force mode: the motion target, to which the control box adds its force-mode offset."""
        q = _clip(np.asarray(q_target, dtype=float), self._ctrl_lo, self._ctrl_hi)
        if self._fm is not None and self._fm.active:
            self._q_motion[:] = q
            return
        if self._servoj:
            self._sj_target[:] = q
        else:
            self.data.ctrl[self._act_sl] = q

    def step(self) -> None:
        """One control tick: n_sub physics steps. With force mode on, the control box's law runs every
        `_fm_every` physics steps; the program's motion goes through the servoJ model (transport delay,
        lookahead smoothing) as ever, and the force mode's offset, computed on the box itself, reaches the
        joint servos directly."""
        m, d, opt = self.model, self.data, self.model.opt
        box = self._fm if self._fm is not None and self._fm.active else None
        if box is not None and self._servoj:
            self._sj_target[:] = self._q_motion
        last = self.n_sub - 1
        for i in range(self.n_sub):
            if box is not None:
                if self._fm_step % self._fm_every == 0:
                    box.cycle(self._lag[0], self._q_motion)
                self._fm_step += 1
            if i == 0 or not self._friction_per_tick:
                self._apply_friction()
            if self._servoj:
                self._sj_i = _servoj_step(self._sj_ring, self._sj_i, self._sj_target, self._sj_y, self._sj_a,
                                          d.ctrl, self._arm_act)
                if box is not None:
                    d.ctrl[self._act_sl] = _clip(self._sj_y + box.offset, self._ctrl_lo, self._ctrl_hi)
            elif box is not None:
                d.ctrl[self._act_sl] = _clip(box.target(self._q_motion), self._ctrl_lo, self._ctrl_hi)
            opt.disableflags = self._flags_on if i == last else self._flags_nosensor
            mujoco.mj_step(m, d)
        self._check_physics()
        self._sample()

    # -- UR force mode on the simulated control box (cfpc_mj.backends.control_box) -----------------------
    def _box(self) -> SimForceMode:
        if self._fm is None:
            law = ForceModeParams(**self.scenario.robot.force_mode.model_dump())
            self._fm = SimForceMode(self.model, self.data, self._qadr, self._dadr, self._tcp, self._ft_site,
                                    self._tool_params, self._fm_every * self.model.opt.timestep, law)
        return self._fm

    @property
    def events(self) -> list[str]:
        """What the control box did (force mode on/off), for the run's meta."""
        return list(self._fm.events) if self._fm is not None else []

    def zero_ft_sensor(self) -> None:
        """zero_ftsensor(): the robot's own TCP wrench (what force mode acts on) reads zero from now."""
        self._box().zero_ftsensor(self._lag[0])

    def force_mode(self, spec: object) -> None:
        """force_mode(...): the control box regulates the spec's wrench on its compliant axes from the
        next tick; the joint commands that follow are the motion under it."""
        box = self._box()
        if not box.active:
            self._q_motion[:] = self._sj_target if self._servoj else self.data.ctrl[self._act_sl]
        box.force_mode(spec)

    def end_force_mode(self) -> None:
        """end_force_mode(): the offset is dropped; the servo returns the arm to the motion target."""
        if self._fm is not None and self._fm.active:
            self._fm.end_force_mode()
            self._send(self._q_motion)

    def _send(self, q: np.ndarray) -> None:
        if self._servoj:
            self._sj_target[:] = q
        else:
            self.data.ctrl[self._act_sl] = q

    def _check_physics(self) -> None:
        """Stop when MuJoCo's integrator diverged: it resets the state (time back to 0) and warns only."""
        if self.data.warning[self._bad_qacc].number:
            raise PhysicsUnstable(f"the simulated physics diverged at t = {self.data.time:.3f} s (MuJoCo: bad "
                                  "acceleration; a contact too stiff for the physics step? lower "
                                  "timing.physics_dt)")

    def _apply_friction(self) -> None:
        """Regularised Coulomb friction at the tool contact, as applied wrenches (see module doc).
        The arithmetic is a compiled kernel (`_add_friction`): this runs every tick or physics step."""
        d, m = self.data, self.model
        xf = d.xfrc_applied
        xf[:] = 0.0
        if self._mu <= 0.0:
            return
        tool = self._tool_geom
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = c.geom1, c.geom2
            if g1 != tool and g2 != tool:
                continue
            if c.efc_address < 0:
                continue
            fn = float(d.efc_force[c.efc_address])  # condim 1: the contact's one row is its normal force (N)
            if fn <= 0.0:
                continue
            pos = c.pos
            wp_body = int(m.geom_bodyid[g1 if g2 == tool else g2])
            mujoco.mj_jac(m, d, self._jac_a, None, pos, self._tool_body)
            mujoco.mj_jac(m, d, self._jac_b, None, pos, wp_body)
            _add_friction(xf, d.xipos, d.qvel, self._jac_a, self._jac_b, self._tool_body, wp_body, c.frame, pos,
                          fn, self._mu, FRICTION_V_EPS)

    def close(self) -> None:
        pass

    # -- ground truth ------------------------------------------------------------------------------
    def contact_force_world(self) -> np.ndarray:
        """Total force (N, world) the workpiece exerts on the tool's disc face, contact by contact."""
        d, m = self.data, self.model
        total = np.zeros(3)
        for i in range(d.ncon):
            c = d.contact[i]
            if c.geom1 != self._tool_geom and c.geom2 != self._tool_geom:
                continue
            mujoco.mj_contactForce(m, d, i, self._cf)
            f_world = c.frame.reshape(3, 3).T @ self._cf[:3]  # force on geom2, world
            total += f_world if c.geom2 == self._tool_geom else -f_world
        return total

    def contact_force(self) -> float:
        """Compressive contact force along the tool axis (N).

        From MuJoCo's own sum over the disc's contacts: cfrc_ext (the external force on the disc body,
        world frame) minus the friction this backend put into xfrc_applied. cfrc_ext is computed with
        the F/T sensor (sensors on at a tick's last step, see step); equal to the contact-by-contact
        sum `contact_force_world` (1e-15 N apart in runs; tested to 1e-9 N) and a few us cheaper a tick."""
        d = self.data
        return _axial_contact_force(d.cfrc_ext, d.xfrc_applied, d.site_xmat, self._tool_body, self._tcp)


@njit("void(float64[:, :], float64[:, :], float64[:], float64[:, :], float64[:, :], int64, int64, float64[:], "
      "float64[:], float64, float64, float64)", cache=True)
def _add_friction(xfrc: np.ndarray, xipos: np.ndarray, qvel: np.ndarray, jac_tool: np.ndarray, jac_wp: np.ndarray,
                  tool_body: int, wp_body: int, frame: np.ndarray, pos: np.ndarray, fn: float, mu: float,
                  v_eps: float) -> None:
    """Add one contact's friction to xfrc (nbody x 6, world: force, torque about each body's centre of
    mass xipos). F_t = -mu fn v_t / sqrt(|v_t|^2 + v_eps^2) on the tool, -F_t on the workpiece, at
    the contact point pos; v_t: the tool-minus-workpiece velocity there (jac_tool, jac_wp: 3 x nv
    point Jacobians) without its part along the contact normal frame[:3]. N, m, m/s."""
    v = np.zeros(3)
    for i in range(3):
        for j in range(qvel.shape[0]):
            v[i] += (jac_tool[i, j] - jac_wp[i, j]) * qvel[j]
    vn = v[0] * frame[0] + v[1] * frame[1] + v[2] * frame[2]
    t = np.empty(3)
    for i in range(3):
        t[i] = v[i] - vn * frame[i]
    scale = -mu * fn / math.sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2] + v_eps * v_eps)
    # xfrc_applied (a wrench at the body's centre of mass), not qfrc_applied: MuJoCo's force
    # sensors see Cartesian applied wrenches, so the F/T sensor feels the friction
    for body, sign in ((tool_body, 1.0), (wp_body, -1.0)):
        gx, gy, gz = sign * scale * t[0], sign * scale * t[1], sign * scale * t[2]
        rx, ry, rz = pos[0] - xipos[body, 0], pos[1] - xipos[body, 1], pos[2] - xipos[body, 2]
        xfrc[body, 0] += gx
        xfrc[body, 1] += gy
        xfrc[body, 2] += gz
        xfrc[body, 3] += ry * gz - rz * gy
        xfrc[body, 4] += rz * gx - rx * gz
        xfrc[body, 5] += rx * gy - ry * gx


@njit("float64(float64[:, :], float64[:, :], float64[:, :], int64, int64)", cache=True)
def _axial_contact_force(cfrc_ext: np.ndarray, xfrc: np.ndarray, site_xmat: np.ndarray, body: int,
                         site: int) -> float:
    """-(F . z): F the external force on `body` less the applied one (world, N), z the third column
    of `site`'s rotation (row-major 3 x 3 in site_xmat)."""
    f = 0.0
    for i in range(3):
        f -= (cfrc_ext[body, 3 + i] - xfrc[body, i]) * site_xmat[site, 3 * i + 2]
    return f


# The sensor model's and the servo command's arithmetic, compiled (numpy costs ~1 us a call on
# 6-vectors); explicit signatures compile at import.
@njit("float64[:](float64[:], float64[:], float64[:], float64[:])", cache=True)
def _sensor_sample(ideal: np.ndarray, bias: np.ndarray, noise: np.ndarray, quant: np.ndarray) -> np.ndarray:
    """ideal + bias + noise, rounded to the resolution quant where quant > 0 (half to even, as np.round)."""
    w = np.empty(ideal.shape[0])
    for i in range(w.shape[0]):
        v = ideal[i] + bias[i] + noise[i]
        w[i] = np.rint(v / quant[i]) * quant[i] if quant[i] > 0.0 else v
    return w


@njit("float64[:](float64[:], float64[:], float64[:], float64[:], float64[:], float64[:], float64[:], "
      "float64[:], float64[:], float64[:], float64, boolean)", cache=True)
def _sensor_sample_ext(ideal: np.ndarray, bias: np.ndarray, noise: np.ndarray, noise_in: np.ndarray,
                       noise_std: np.ndarray, quant: np.ndarray, walk: np.ndarray, walk_step: np.ndarray,
                       drift: np.ndarray, lp_y: np.ndarray, lp_a: float, first: bool) -> np.ndarray:
    """One sample of the profiled sensor: (ideal + white noise) through the first-order low-pass lp_y
    (gain lp_a per sample; the noise rescaled from std noise_std to noise_in, so the output's std is
    noise_std), plus bias plus the random walk (walk += walk_step * drift), rounded to quant where
    quant > 0. `noise` holds the generator's draws times noise_std. first: start the low-pass at the
    input (no transient) and the walk at 0. Updates walk and lp_y in place. N, N m, sensor frame."""
    w = np.empty(ideal.shape[0])
    for i in range(w.shape[0]):
        n = noise[i] * noise_in[i] / noise_std[i] if noise_std[i] > 0.0 else 0.0
        x = ideal[i] + n
        if first:
            lp_y[i] = ideal[i] + noise[i]
        else:
            lp_y[i] += lp_a * (x - lp_y[i])
            walk[i] += walk_step[i] * drift[i]
        v = lp_y[i] + bias[i] + walk[i]
        w[i] = np.rint(v / quant[i]) * quant[i] if quant[i] > 0.0 else v
    return w


@njit("int64(float64[:, :], int64, float64[:], float64[:], float64, float64[:], int64[:])", cache=True)
def _servoj_step(ring: np.ndarray, i: int, target: np.ndarray, y: np.ndarray, a: float, ctrl: np.ndarray,
                 act: np.ndarray) -> int:
    """One physics step of the ur-servoj model: push target (rad) into the delay line ring (n rows:
    the delay is n - 1 steps), take the row pushed n - 1 steps ago, smooth it into y (first order,
    y += a (x - y)) and write y into ctrl at the actuator ids act. Returns the next ring index."""
    n = ring.shape[0]
    for j in range(target.shape[0]):
        ring[i, j] = target[j]
    k = (i + 1) % n
    for j in range(target.shape[0]):
        y[j] += a * (ring[k, j] - y[j])
        ctrl[act[j]] = y[j]
    return k


@njit("float64[:](float64[:], float64[:], float64[:])", cache=True)
def _clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    out = np.empty(x.shape[0])
    for i in range(x.shape[0]):
        out[i] = min(max(x[i], lo[i]), hi[i])
    return out
