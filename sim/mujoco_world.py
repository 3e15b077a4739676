"""The rigid-body world of the simulated robot (MuJoCo): 13 links, Coulomb contact, servos.

What the paper's Gazebo row is to its shape-centric model: a world the dynamics was *not*
derived in, so the whole-robot simulation can find out where the model is wrong.

The body (:func:`build_mjcf`, from the robot description and a :class:`WorldConfig`):

- 13 equal links in series, each a rigid body of mass ``m/13`` along its own x axis, joined
  by hinges about the axes of :mod:`gaits.chain` (yaw: the previous link's z, pitch: its y,
  right-hand rule, yaw first at the tail). The middle link carries the free joint.
- The belly of each link is two capsules along the link, side by side ``body_width`` apart
  (outer edges): it rests on two rails and cannot roll.
- Ground contact is explicit ``<pair>`` contacts between each capsule and the floor, and no
  other contact (the links do not touch each other). A capsule–plane contact has its frame
  along the capsule (MuJoCo's capsule–plane collider), so the pair's five friction
  coefficients give *anisotropic Coulomb friction*: axial ``μ_a`` along the link, lateral
  ``μ_n`` across it, an elliptic friction cone (condim 3, ``cone = elliptic``). Forward and
  backward axial friction are the same in MuJoCo's cones (symmetric); with
  ``backward_friction_ratio`` > 1 the world raises each capsule's axial coefficient while
  the floor holds it back from sliding tail first (:mod:`sim.directional_friction`, which
  says how and why so).
- Each joint is driven by a position servo (``kp``, ``kv``, the servo's reflected rotor
  inertia as joint armature), whose set point is what the simulated drives *reached*,
  interpolated linearly across each step the caller makes. With ``servo_model = "geared"``
  the joint is a real geared servo instead (:mod:`sim.geared_servo`: stall torque and
  torque–speed line, position loop, backlash, encoder counts), its set point what the
  drive demands, and :meth:`MujocoWorld.joints_reached_rad` what its encoder reads, for
  the drive to report (a stalled or lagging joint shows on the bus).
- With ``patch_size_mm > 0`` the floor's friction varies over seeded patches
  (:mod:`sim.floor_patches`, which says how the pairs carry it).
- The pairs' coefficients are set before every substep (patches, direction) and nowhere
  else; with neither the world's pairs keep the model's coefficients.

The world file's profiles (``[profiles.NAME]``, :func:`world_from_mapping`): ``default``
is its own sections, today's world; ``varied`` adds the patches, backward friction above
forward and the geared servo.

:class:`MujocoWorld` implements :class:`sim.world.BodyWorld`, as
:class:`sim.robot_physics.RobotPhysics` does (``step``, ``pose``, ``pose_mm_deg``, ``xi``,
``links_xy_mm``), so :class:`sim.robot.SimRobot` moves it the same way; it also exposes the
ground contact forces and the links' frames.

Body frame (as :func:`sim.sources.ground_chain` defines it for the other models): origin at
the ground projection of the middle link's midpoint, x along the projected chord from the
tail end to the head end. Units at the interface: mm, rad, s (MuJoCo works in SI inside).

The IMU (a robot description with ``[imu]``): MuJoCo's gyro and accelerometer on the IMU's
site, averaged over the substeps of each :meth:`MujocoWorld.step`, then given the part's
noise and bias (:class:`sim.imu.ImuErrors`, seeded by ``imu_seed``): :attr:`MujocoWorld.imu`
is the last reading, :attr:`MujocoWorld.imu_true` the perfect sensor's.

Deterministic: MuJoCo is deterministic for the same model and inputs; the only noise is the
IMU's, from its seed, and the floor's patches are drawn from theirs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from gaits.errors import ConfigError, GaitParameterError, check_range
from gaits.robot import Robot
from sim.directional_friction import DirectionalFriction
from sim.errors import SimulationError
from sim.floor_patches import FrictionPatches, PatchField
from sim.geared_servo import (
    XM430_BACKLASH_DEG,
    XM430_COUNTS_PER_REV,
    XM430_P_GAIN,
    XM430_W350_NO_LOAD_RAD_S,
    XM430_W350_STALL_NM,
    GearedServo,
)
from sim.imu import ImuErrors, ImuSample

MM = 1e-3  # m per mm


@dataclass(frozen=True, slots=True)
class WorldConfig:
    """The rigid-body world's settings (``config/world_mujoco.toml``; defaults here).

    Body: total mass, each link's height (its inertia, not its contact), belly rail radius.
    Friction: Coulomb coefficients axial (along the link, forward) and lateral (across it);
    condim 3 has no torsional or rolling friction; backward axial over forward
    (``backward_friction_ratio``, 1: symmetric; > 1 needs the elliptic cone,
    :class:`sim.directional_friction.DirectionalFriction`). Servos: stiffness, damping, rotor
    inertia reflected through the gear. Solver: time step, cone, solver, iterations,
    tolerance, ``impratio`` (friction-to-normal impedance ratio: > 1 makes sticking harder),
    contact ``solref`` time constant (must be ≥ 2 steps). Patches (``patch_size_mm`` 0:
    none): side, spread, seed and repeat period of the floor's friction patches
    (:class:`sim.floor_patches.FrictionPatches`). Servo model: ``position`` (MuJoCo's
    position servo of ``kp``, ``kv``) or ``geared`` (:class:`sim.geared_servo.GearedServo`
    of the stall torque, no-load speed, encoder counts, backlash and P gain, defaults the
    XM430-W350's; and its integral time, velocity and acceleration feedforward, 0 as the
    part ships).
    """

    mass_kg: float = 2.4
    link_height_mm: float = 40.0
    rail_radius_mm: float = 8.0
    mu_axial: float = 0.3
    mu_lateral: float = 0.3
    backward_friction_ratio: float = 1.0
    kp_nm_per_rad: float = 300.0
    kv_nm_s_per_rad: float = 5.0
    armature_kg_m2: float = 1.0e-2
    timestep_s: float = 0.00625
    cone: str = "elliptic"
    solver: str = "Newton"
    iterations: int = 30
    tolerance: float = 1e-5
    impratio: float = 1.0
    jacobian: str = "sparse"
    ls_iterations: int = 10
    noslip_iterations: int = 0
    contact_timeconst_s: float = 0.0125
    gravity_m_s2: float = 9.81
    patch_size_mm: float = 0.0
    patch_spread: float = 0.3
    patch_seed: int = 0
    patch_period_m: float = 20.0
    servo_model: str = "position"
    stall_torque_nm: float = XM430_W350_STALL_NM
    no_load_speed_rad_s: float = XM430_W350_NO_LOAD_RAD_S
    encoder_counts_per_rev: int = XM430_COUNTS_PER_REV
    backlash_deg: float = XM430_BACKLASH_DEG
    position_p_gain: float = XM430_P_GAIN
    integral_time_s: float = 0.0
    velocity_feedforward: float = 0.0
    acceleration_feedforward_kg_m2: float = 0.0

    def __post_init__(self) -> None:
        check_range("mass_kg", self.mass_kg, 1e-3, 1e3, "kg")
        check_range("link_height_mm", self.link_height_mm, 1.0, 500.0, "mm")
        check_range("rail_radius_mm", self.rail_radius_mm, 0.5, 100.0, "mm")
        check_range("mu_axial", self.mu_axial, 0.0, 10.0, "")
        check_range("mu_lateral", self.mu_lateral, 0.0, 10.0, "")
        check_range("kp_nm_per_rad", self.kp_nm_per_rad, 1e-3, 1e6, "N·m/rad")
        check_range("kv_nm_s_per_rad", self.kv_nm_s_per_rad, 0.0, 1e5, "N·m·s/rad")
        check_range("armature_kg_m2", self.armature_kg_m2, 0.0, 10.0, "kg·m²")
        check_range("timestep_s", self.timestep_s, 1e-5, 0.02, "s")
        check_range("iterations", self.iterations, 1, 1000, "")
        check_range("tolerance", self.tolerance, 0.0, 1e-2, "")
        check_range("impratio", self.impratio, 1.0, 1e3, "")
        check_range("contact_timeconst_s", self.contact_timeconst_s, 2.0 * self.timestep_s,
                    1.0, "s (at least 2 time steps)")
        check_range("gravity_m_s2", self.gravity_m_s2, 0.0, 100.0, "m/s²")
        for key in ("iterations", "ls_iterations", "noslip_iterations"):
            if not isinstance(getattr(self, key), int):
                raise ConfigError(key, getattr(self, key), "must be an integer")
        if self.cone not in ("elliptic", "pyramidal"):
            raise ConfigError("cone", self.cone, "must be elliptic or pyramidal")
        if self.jacobian not in ("sparse", "dense", "auto"):
            raise ConfigError("jacobian", self.jacobian, "must be sparse, dense or auto")
        check_range("ls_iterations", self.ls_iterations, 1, 1000, "")
        check_range("noslip_iterations", self.noslip_iterations, 0, 1000, "")
        if self.solver not in ("Newton", "CG", "PGS"):
            raise ConfigError("solver", self.solver, "must be Newton, CG or PGS")
        for key in ("patch_seed", "encoder_counts_per_rev"):
            if not isinstance(getattr(self, key), int):
                raise ConfigError(key, getattr(self, key), "must be an integer")
        check_range("patch_size_mm", self.patch_size_mm, 0.0, 10_000.0, "mm (0: none)")
        _ = self.patches, self.geared_servo, self.directional  # each checks its own
        if self.directional is not None and self.cone != "elliptic":
            raise ConfigError("backward_friction_ratio", self.backward_friction_ratio,
                              "needs cone = elliptic (the contact forces it reads are the "
                              "elliptic cone's)")
        if self.servo_model not in SERVO_MODELS:
            raise ConfigError("servo_model", self.servo_model,
                              f"must be one of {', '.join(SERVO_MODELS)}")
        if self.servo_model == "geared":
            # the servo's torque is set once a substep from the joint's rate: its back-EMF
            # damping b is explicit, stable on the rotor's inertia J only while dt < 2J/b
            # (the links add inertia, so this is the safe side; an XM540-W270's 3.4
            # N·m·s/rad on 0.01 kg·m² at 6.25 ms ran away, docs/validation.md#the-trade-off)
            b = self.geared_servo.damping_nm_s_per_rad
            limit_s = 2.0 * self.armature_kg_m2 / b
            if self.timestep_s >= limit_s:
                raise ConfigError("timestep_s", self.timestep_s,
                                  f"must be below 2·armature/damping = {limit_s:.4g} s for the "
                                  f"geared servo (back-EMF damping {b:.3g} N·m·s/rad, "
                                  f"armature {self.armature_kg_m2:g} kg·m²)")

    @property
    def patches(self) -> FrictionPatches | None:
        """The floor's friction patches (None: one coefficient everywhere)."""
        if self.patch_size_mm == 0.0:
            return None
        return FrictionPatches(self.patch_size_mm, self.patch_spread, self.patch_seed,
                               self.patch_period_m)

    @property
    def directional(self) -> DirectionalFriction | None:
        """Backward friction above forward (None: the ratio is 1, friction is symmetric)."""
        d = DirectionalFriction(self.backward_friction_ratio)  # checks the ratio
        return None if self.backward_friction_ratio == 1.0 else d

    @property
    def geared_servo(self) -> GearedServo:
        """The geared servo's model (used where ``servo_model == "geared"``)."""
        return GearedServo(self.stall_torque_nm, self.no_load_speed_rad_s,
                           self.encoder_counts_per_rev, self.backlash_deg,
                           self.position_p_gain, integral_time_s=self.integral_time_s,
                           velocity_feedforward=self.velocity_feedforward,
                           acceleration_feedforward_kg_m2=self.acceleration_feedforward_kg_m2)

    def replace(self, **changes: Any) -> WorldConfig:
        import dataclasses

        return dataclasses.replace(self, **changes)

    def as_mapping(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: the joints' servo models: MuJoCo's ideal position servo (kp, kv), or a real geared one
SERVO_MODELS = ("position", "geared")

#: the sections of the world file and the fields they hold
_SECTIONS = {
    "body": ("mass_kg", "link_height_mm", "rail_radius_mm"),
    "friction": ("mu_axial", "mu_lateral", "backward_friction_ratio"),
    "patches": ("patch_size_mm", "patch_spread", "patch_seed", "patch_period_m"),
    "servo": ("servo_model", "kp_nm_per_rad", "kv_nm_s_per_rad", "armature_kg_m2",
              "stall_torque_nm", "no_load_speed_rad_s", "encoder_counts_per_rev",
              "backlash_deg", "position_p_gain", "integral_time_s", "velocity_feedforward",
              "acceleration_feedforward_kg_m2"),
    "solver": ("timestep_s", "cone", "solver", "iterations", "tolerance", "impratio",
               "jacobian", "ls_iterations", "noslip_iterations", "contact_timeconst_s",
               "gravity_m_s2"),
}


#: the profile that is the world file's own sections, unchanged
DEFAULT_PROFILE = "default"


def profile_names(data: Mapping[str, Any]) -> list[str]:
    """The world file's profiles: ``default`` and those under ``[profiles.NAME]``."""
    extra = data.get("profiles", {})
    return [DEFAULT_PROFILE] + [n for n in extra if n != DEFAULT_PROFILE] \
        if isinstance(extra, Mapping) else [DEFAULT_PROFILE]


def world_from_mapping(data: Mapping[str, Any], source: str | None = None,
                       profile: str = DEFAULT_PROFILE) -> WorldConfig:
    """A :class:`WorldConfig` from the world file's content (sections body, friction,
    patches, servo, solver; anything left out keeps its default), in ``profile``: the
    file's own sections (``default``), or with ``[profiles.NAME.SECTION]`` tables over
    them (a profile changes only the keys it names).

    Raises:
        ConfigError: an unknown profile, section or key, or a value out of range (named).
    """
    data = dict(data)
    profiles = data.pop("profiles", {})
    if not isinstance(profiles, Mapping):
        raise ConfigError("[profiles]", profiles, "must be a table of profiles", source)
    if profile != DEFAULT_PROFILE:
        if profile not in profiles or not isinstance(profiles[profile], Mapping):
            raise ConfigError("--world-profile", profile, "not a profile of the world file; "
                              f"known: {', '.join(profile_names({'profiles': profiles}))}",
                              source)
        merged = {k: dict(v) if isinstance(v, Mapping) else v for k, v in data.items()}
        for section, table in profiles[profile].items():
            if not isinstance(table, Mapping):
                raise ConfigError(f"[profiles.{profile}.{section}]", table,
                                  "must be a table", source)
            base = merged.setdefault(section, {})
            if isinstance(base, dict):
                base.update(table)
        data = merged
    kw: dict[str, Any] = {}
    for section, table in data.items():
        if section not in _SECTIONS or not isinstance(table, Mapping):
            raise ConfigError(f"[{section}]", table if not isinstance(table, Mapping) else "",
                              f"not a section of the world file; known: "
                              f"{', '.join(_SECTIONS)}", source)
        for key, value in table.items():
            if key not in _SECTIONS[section]:
                raise ConfigError(f"{section}.{key}", value, "unknown key; known: "
                                  f"{', '.join(_SECTIONS[section])}", source)
            kw[key] = value
    try:
        return WorldConfig(**kw)
    except GaitParameterError as exc:
        raise ConfigError(exc.name, exc.value, str(exc), source) from exc
    except ConfigError as exc:
        raise ConfigError(exc.key, exc.value, exc.rule, source) from exc


def world_tables(world: WorldConfig) -> dict[str, dict[str, Any]]:
    """The world file's sections that :func:`world_from_mapping` reads into ``world`` again."""
    return {section: {key: getattr(world, key) for key in keys}
            for section, keys in _SECTIONS.items()}


def _f(v: float) -> str:
    return f"{v:.9g}"


def build_mjcf(robot: Robot, world: WorldConfig) -> str:
    """The MJCF text of the robot on flat ground (see the module doc). Bodies ``link0`` …
    ``link12`` (tail to head), each with its origin at its midpoint; joints ``j01`` …;
    capsules ``link<i>_l``/``_r``; actuators named as the joints. A robot with an IMU has
    the site ``imu`` in its link (the sensor's origin and axes) carrying MuJoCo's ``<gyro>``
    ``imu_gyro`` and ``<accelerometer>`` ``imu_accel``."""
    return _model_xml(robot.name, world, [_robot_parts(robot, world)])


def _model_xml(name: str, world: WorldConfig, parts: list[tuple[str, str, str, str]]) -> str:
    """The model of the floor and the robots' ``parts`` (body, pairs, actuators, sensors)."""
    tc = world.contact_timeconst_s
    sensors = "".join(p[3] for p in parts)
    return (
        f'<mujoco model="{name}"><compiler angle="radian"/>'
        f'<option timestep="{_f(world.timestep_s)}" gravity="0 0 {_f(-world.gravity_m_s2)}" '
        f'cone="{world.cone}" solver="{world.solver}" iterations="{int(world.iterations)}" '
        f'tolerance="{_f(world.tolerance)}" impratio="{_f(world.impratio)}" '
        f'integrator="implicitfast" jacobian="{world.jacobian}" '
        f'ls_iterations="{world.ls_iterations}" '
        f'noslip_iterations="{world.noslip_iterations}"/>'
        f'<default><geom contype="0" conaffinity="0" solref="{_f(tc)} 1"/>'
        f'<pair solref="{_f(tc)} 1"/></default>'
        f'<worldbody><geom name="floor" type="plane" size="0 0 1"/>'
        + "".join(p[0] for p in parts) + '</worldbody>'
        f'<contact>{"".join(p[1] for p in parts)}</contact>'
        f'<actuator>{"".join(p[2] for p in parts)}</actuator>'
        + (f'<sensor>{sensors}</sensor>' if sensors else "")
        + '</mujoco>')


def _robot_parts(robot: Robot, world: WorldConfig, prefix: str = "",
                 contact: tuple[int, int] | None = None) -> tuple[str, str, str, str]:
    """One robot's body, floor pairs, actuators and sensors, every name after ``prefix``;
    ``contact`` (contype, conaffinity) of its capsules: bodies of other robots it touches
    (None: it touches nothing but the floor, through its pairs)."""
    n = robot.link_count
    m = robot.link_count // 2
    ell = robot.link_length_mm * MM
    r = world.rail_radius_mm * MM
    half_w = 0.5 * robot.body_width_mm * MM
    y_rail = half_w - r
    if y_rail <= 0.0:
        raise SimulationError(f"rail_radius_mm = {world.rail_radius_mm}: wider than half the "
                              f"body ({robot.body_width_mm} mm)")
    link_mass = world.mass_kg / n
    h = world.link_height_mm * MM
    w = robot.body_width_mm * MM
    # a box of the link's size for the inertia (the capsules carry no mass)
    ixx = link_mass * (w * w + h * h) / 12.0
    iyy = link_mass * (ell * ell + h * h) / 12.0
    izz = link_mass * (ell * ell + w * w) / 12.0
    half = 0.5 * ell - r  # capsule half-length: the capsule spans the whole link

    imu = robot.imu
    # another robot's capsules: Coulomb contact with the floor's lateral coefficient
    touch = ("" if contact is None else f' contype="{contact[0]}" conaffinity="{contact[1]}" '
             f'friction="{_f(world.mu_lateral)} 0.005 0.0001"')

    def link_body(i: int, pos: str, joint: str) -> str:
        return (
            f'<body name="{prefix}link{i}" pos="{pos}">{joint}'
            f'<inertial pos="0 0 0" mass="{_f(link_mass)}" '
            f'diaginertia="{_f(ixx)} {_f(iyy)} {_f(izz)}"/>'
            + (imu_site() if imu is not None and i == imu.link else "") +
            f'<geom name="{prefix}link{i}_l" type="capsule" size="{_f(r)}"{touch} '
            f'fromto="{_f(-half)} {_f(y_rail)} 0 {_f(half)} {_f(y_rail)} 0"/>'
            f'<geom name="{prefix}link{i}_r" type="capsule" size="{_f(r)}"{touch} '
            f'fromto="{_f(-half)} {_f(-y_rail)} 0 {_f(half)} {_f(-y_rail)} 0"/>')

    def imu_site() -> str:
        # the sensor's frame in its link: origin at position_mm, axes the rotation's columns
        assert imu is not None
        rot = imu.rotation
        xy = " ".join(_f(v) for v in (*rot[:, 0], *rot[:, 1]))
        pos = " ".join(_f(v * MM) for v in imu.position_mm)
        return f'<site name="{prefix}imu" pos="{pos}" xyaxes="{xy}" size="0.005"/>'

    def hinge(k: int, sign: float) -> str:
        jt = robot.joints[k - 1]
        axis = "0 0 1" if jt.axis == "yaw" else "0 1 0"
        if sign < 0:
            axis = axis.replace("1", "-1")
        # the joint sits at the end of the link that is nearer the middle
        px = -0.5 * ell if sign > 0 else 0.5 * ell
        lim = jt.limits.position_rad
        return (f'<joint name="{prefix}{jt.name}" type="hinge" axis="{axis}" pos="{_f(px)} 0 0" '
                f'range="{_f(-lim)} {_f(lim)}" limited="true" '
                f'armature="{_f(world.armature_kg_m2)}"/>')

    # head side: link i is the child of link i-1 through joint i
    head = ""
    for i in range(n - 1, m, -1):
        head = link_body(i, f"{_f(ell)} 0 0", hinge(i, +1.0)) + head + "</body>"
    # tail side: link i is the child of link i+1 through joint i+1, rotating by −q
    tail = ""
    for i in range(m - 1, -1, -1):
        tail = tail + link_body(i, f"{_f(-ell)} 0 0", hinge(i + 1, -1.0))
    tail += "</body>" * m
    middle = (link_body(m, f"0 0 {_f(r)}", f'<freejoint name="{prefix}root"/>') + head + tail
              + "</body>")
    fr = world
    pairs = "".join(
        f'<pair geom1="{prefix}link{i}_{s}" geom2="floor" condim="3" '
        f'friction="{_f(fr.mu_axial)} {_f(fr.mu_lateral)} 0 0 0"/>'
        for i in range(n) for s in ("l", "r"))
    if world.servo_model == "geared":  # the torque is the servo model's (MujocoWorld)
        ts = world.stall_torque_nm
        acts = "".join(
            f'<motor name="{prefix}{jt.name}" joint="{prefix}{jt.name}" gear="1" '
            'ctrllimited="true" '
            f'ctrlrange="{_f(-ts)} {_f(ts)}"/>' for jt in robot.joints)
    else:
        acts = "".join(
            f'<position name="{prefix}{jt.name}" joint="{prefix}{jt.name}" '
            f'kp="{_f(fr.kp_nm_per_rad)}" '
            f'kv="{_f(fr.kv_nm_s_per_rad)}"/>' for jt in robot.joints)
    sensors = (f'<gyro name="{prefix}imu_gyro" site="{prefix}imu"/>'
               f'<accelerometer name="{prefix}imu_accel" site="{prefix}imu"/>'
               if imu is not None else "")
    return middle, pairs, acts, sensors


def _support_slope(pts: np.ndarray) -> float:
    """Slope dz/dx of the line under all points (x, z) that is highest under their mean x
    (equal links: the centre of mass) — the ground the chain rests on, in its own plane."""
    x, z = pts[:, 0], pts[:, 2]
    xc = float((0.5 * (x[1:] + x[:-1])).mean())
    i, j = np.triu_indices(x.size, 1)
    dx = x[j] - x[i]
    ok = np.abs(dx) > 1e-12
    slope = np.where(ok, (z[j] - z[i]) / np.where(ok, dx, 1.0), 0.0)
    icpt = z[i] - slope * x[i]
    below = z[None, :] - (icpt[:, None] + slope[:, None] * x[None, :])
    valid = ok & (below.min(axis=1) >= -1e-9)
    if not valid.any():
        raise SimulationError("cannot lay the chain on the ground (degenerate shape)")
    return float(slope[int(np.argmax(np.where(valid, icpt + slope * xc, -np.inf)))])


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as a slice where it counts up by one (the same elements), else itself."""
    if len(index) and bool((np.diff(index) == 1).all()):
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


def _body_frame(pts: np.ndarray, m: int) -> np.ndarray:
    """(x, y, θ) of the body frame of the chain points (tail end, joints, head end) in 3-D."""
    c = 0.5 * (pts[m, :2] + pts[m + 1, :2])
    d = pts[-1, :2] - pts[0, :2]
    return np.array([c[0], c[1], math.atan2(d[1], d[0])])


def _twist(g0: np.ndarray, g1: np.ndarray) -> np.ndarray:
    """The body twist (dx, dy, dθ) that takes pose g0 to g1 (SE(2) logarithm of g0⁻¹g1)."""
    c, s = math.cos(g0[2]), math.sin(g0[2])
    dxw, dyw = g1[0] - g0[0], g1[1] - g0[1]
    lx, ly = c * dxw + s * dyw, -s * dxw + c * dyw
    th = (g1[2] - g0[2] + math.pi) % (2.0 * math.pi) - math.pi
    if abs(th) < 1e-6:
        a, b = 1.0, 0.5 * th
    else:
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th
    det = a * a + b * b  # inverse of [[a, −b], [b, a]]
    return np.array([(a * lx + b * ly) / det, (-b * lx + a * ly) / det, th])


class MujocoWorld:
    """The robot in the rigid-body world, stepped by the joint angles the drives reached.

    Args:
        robot: the robot description (links, joints, width).
        world: the world's settings.
        pose0: start pose of the body frame (x_mm, y_mm, θ_rad).
        q0_rad: joint angles at the start (the servos hold them).
        settle_s: time the body is left to settle on the ground at ``q0_rad`` before t = 0.
        imu_seed: seed of the IMU's noise and bias (a robot with an IMU).

    Raises:
        SimulationError: the model does not build, or the simulation diverges.
    """

    def __init__(self, robot: Robot, world: WorldConfig | None = None,
                 pose0: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 q0_rad: np.ndarray | None = None, settle_s: float = 0.3,
                 imu_seed: int = 0) -> None:
        import mujoco

        world = world or WorldConfig()
        try:
            model = mujoco.MjModel.from_xml_string(build_mjcf(robot, world))
        except ValueError as exc:
            raise SimulationError(f"the MuJoCo model did not build: {exc}") from exc
        self._bind(robot, world, model, mujoco.MjData(model), "")
        q = self._placed(q0_rad, pose0)
        for _ in range(round(settle_s / self.model.opt.timestep)):
            self._substep(q)
        self._begin(imu_seed)

    @classmethod
    def in_shared_model(cls, robot: Robot, world: WorldConfig, model: Any, data: Any,
                        prefix: str, pose0: tuple[float, float, float],
                        q0_rad: np.ndarray | None = None) -> MujocoWorld:
        """The body of ``robot`` whose names start with ``prefix`` in a model of several
        (:class:`sim.mujoco_fleet.MujocoFleetWorld` builds it, settles it and steps it),
        placed at ``pose0``; the world it shares then calls :meth:`_begin`."""
        self = cls.__new__(cls)
        self._bind(robot, world, model, data, prefix)
        self._shared = True
        self._placed(q0_rad, pose0)
        return self

    def _bind(self, robot: Robot, world: WorldConfig, model: Any, data: Any,
              prefix: str) -> None:
        """The indices of this robot's bodies, joints, actuators, capsules and sensors in
        ``model`` (its names start with ``prefix``)."""
        import mujoco

        self._mj = mujoco
        self.robot = robot
        self.world = world
        self.model, self.data = model, data
        self._shared = False

        def idx(kind: Any, name: str) -> int:
            i = int(mujoco.mj_name2id(model, kind, prefix + name))
            if i < 0:
                raise SimulationError(f"the MuJoCo model has no {prefix + name!r}")
            return i

        obj = mujoco.mjtObj
        n = robot.link_count
        self._m = n // 2
        self._bodies = np.array([idx(obj.mjOBJ_BODY, f"link{i}") for i in range(n)])
        joints = [idx(obj.mjOBJ_JOINT, j.name) for j in robot.joints]
        self._qadr = np.array([model.jnt_qposadr[j] for j in joints])
        self._vadr = np.array([model.jnt_dofadr[j] for j in joints])
        self._free = int(model.jnt_qposadr[idx(obj.mjOBJ_JOINT, "root")])
        self._act = np.array([idx(obj.mjOBJ_ACTUATOR, j.name) for j in robot.joints])
        # the same elements as slices where they lie in a row (views, not copies: what each
        # substep reads at once)
        self._act_at, self._vadr_at = _as_slice(self._act), _as_slice(self._vadr)
        self._geom_link = {idx(obj.mjOBJ_GEOM, f"link{i}_{s}"): i
                           for i in range(n) for s in ("l", "r")}
        self._half = 0.5 * robot.link_length_mm * MM
        #: the geared servo's model, or None (MuJoCo's position servos follow the set point)
        self.servo: GearedServo | None = (self.world.geared_servo
                                          if self.world.servo_model == "geared" else None)
        patches = self.world.patches
        #: the floor's friction patches, or None (one coefficient everywhere)
        self.patches: PatchField | None = PatchField(patches) if patches else None
        floor = self._floor_id  # this robot's pairs and their capsules, in pair order
        g1, g2 = model.pair_geom1, model.pair_geom2
        capsules = np.where(g1 == floor, g2, g1)
        self._pairs = np.flatnonzero(np.isin(capsules, list(self._geom_link)))
        self._capsules = capsules[self._pairs]
        #: backward friction above forward, or None (symmetric)
        self.directional: DirectionalFriction | None = self.world.directional
        self._floor = floor
        #: each capsule's link body, in this robot's pair order; each geom's index in it
        #: (−1: not one of this robot's capsules)
        self._capsule_body = model.geom_bodyid[self._capsules]
        self._geom_pair = np.full(model.ngeom, -1)
        self._geom_pair[self._capsules] = np.arange(self._capsules.size)
        self._imu_names = (prefix + "imu_gyro", prefix + "imu_accel")

    def _placed(self, q0_rad: np.ndarray | None, pose0: tuple[float, float, float]
                ) -> np.ndarray:
        """Place the body (:meth:`_place`) with the servos holding ``q0_rad``; those angles."""
        q = (np.zeros(self.robot.joint_count) if q0_rad is None
             else np.asarray(q0_rad, dtype=float))
        self._place(q, np.asarray(pose0, dtype=float))
        self.q_cmd = q.copy()
        self.data.ctrl[self._act] = q
        n = self.robot.joint_count
        #: the set point's rate and acceleration over the current step (the geared servo's
        #: feedforward), and the servo's integral of its error (rad/s, rad/s², rad·s)
        self._v_set, self._a_set, self._integral = np.zeros(n), np.zeros(n), np.zeros(n)
        return q

    def _begin(self, imu_seed: int = 0) -> None:
        """Time zero: after the settling, the pose, the twist and the sensors start."""
        self.t_s = 0.0
        self.pose = self._frame()
        self.xi = np.zeros(3)
        self.newton_max = 0
        #: ∫ Σ_j |τ_j·q̇_j| dt of the joint servos since t = 0, J (every substep)
        self.actuator_work_j = 0.0
        robot = self.robot
        self._imu_errors = ImuErrors(robot.imu, imu_seed) if robot.imu is not None else None
        self.imu: ImuSample | None = None
        self.imu_true: ImuSample | None = None
        if self._imu_errors is not None:
            sensor = [self.model.sensor(name) for name in self._imu_names]
            self._imu_adr = [int(x.adr[0]) for x in sensor]
            g, a = self._imu_adr
            self.imu_true = ImuSample(0.0, self.data.sensordata[g:g + 3].copy(),
                                      self.data.sensordata[a:a + 3].copy())

    # ------------------------------------------------------------------ placement
    def _place(self, q: np.ndarray, pose0: np.ndarray) -> None:
        """Joints at q, the chain resting on the ground, its body frame at pose0.

        The chain is laid as :func:`sim.sources.ground_chain` lays it: on the supporting
        line of its points in the (x, z) plane of the middle link (the lower convex hull)
        where it passes under the centre of mass — the plane it comes to rest on — and
        then dropped until its lowest rail touches the floor.
        """
        mj = self._mj
        d = self.data
        f = self._free  # the free joint: position, then orientation
        d.qpos[self._qadr] = q
        d.qpos[f + 3:f + 7] = (1.0, 0.0, 0.0, 0.0)
        d.qpos[f:f + 3] = 0.0
        mj.mj_kinematics(self.model, d)
        pitch = math.atan(_support_slope(self.points_3d_m()))
        # pitch the middle link so that the supporting line is level
        qp = np.array([math.cos(0.5 * pitch), 0.0, math.sin(0.5 * pitch), 0.0])
        d.qpos[f + 3:f + 7] = qp
        mj.mj_kinematics(self.model, d)
        g = _body_frame(self.points_3d_m(), self._m)
        # turn about z by pose0.θ − g.θ, then move the frame's origin to pose0
        dth = float(pose0[2] - g[2])
        c, s = math.cos(dth), math.sin(dth)
        tx = pose0[0] * MM - (c * g[0] - s * g[1])
        ty = pose0[1] * MM - (s * g[0] + c * g[1])
        qz = np.array([math.cos(0.5 * dth), 0.0, 0.0, math.sin(0.5 * dth)])
        quat = np.empty(4)
        mj.mju_mulQuat(quat, qz, qp)
        d.qpos[f:f + 3] = (tx, ty, 0.0)
        d.qpos[f + 3:f + 7] = quat
        mj.mj_kinematics(self.model, d)
        d.qpos[f + 2] -= min(self._capsule_bottom(gi) for gi in self._geom_link)
        d.qvel[:] = 0.0
        mj.mj_forward(self.model, d)

    def _capsule_bottom(self, gi: int) -> float:
        d = self.data
        axis = d.geom_xmat[gi].reshape(3, 3)[:, 2]  # a capsule's axis is its local z
        half = float(self.model.geom_size[gi][1])
        r = float(self.model.geom_size[gi][0])
        return float(d.geom_xpos[gi][2]) - abs(float(axis[2])) * half - r

    # ------------------------------------------------------------------ stepping
    def _substep(self, q_set: np.ndarray) -> None:
        self._set_inputs(q_set)
        self._mj.mj_step(self.model, self.data)

    def _set_inputs(self, q_set: np.ndarray) -> None:
        """The actuators' input for the servos' set point ``q_set``, and each capsule's
        friction (its patch's, its slip's direction) for the next substep."""
        d = self.data
        if self.servo is None:
            d.ctrl[self._act] = q_set
        else:
            d.ctrl[self._act], self._integral = self.servo.step(
                q_set, d.qpos[self._qadr], d.qvel[self._vadr], self._v_set, self._a_set,
                self._integral, self.model.opt.timestep)
        if self.patches is None and self.directional is None:
            return
        mu_a, mu_l = self.world.mu_axial, self.world.mu_lateral
        if self.patches is not None:
            fa, fl = self.patches.at(d.geom_xpos[self._capsules, :2])
            mu_a, mu_l = mu_a * fa, mu_l * fl
        if self.directional is not None:
            f_axial, normal = self.capsule_contact_forces()
            mu_a = mu_a * self.directional.axial_factor(f_axial, mu_a * normal,
                                                         self.capsule_axial_velocity_m_s())
        self.model.pair_friction[self._pairs, 0] = mu_a
        self.model.pair_friction[self._pairs, 1] = mu_l

    def capsule_axial_velocity_m_s(self) -> np.ndarray:
        """Each pair's capsule's velocity along its link (m/s, positive towards the head) at
        its centre, as MuJoCo computed it at the start of the last substep: its link's twist
        (``cvel``, about its tree's centre of mass) moved to the capsule's centre."""
        d = self.data
        body = self._capsule_body
        cvel = d.cvel[body]
        arm = d.geom_xpos[self._capsules] - d.subtree_com[self.model.body_rootid[body]]
        v = cvel[:, 3:] + np.cross(cvel[:, :3], arm)
        forward = d.xmat[body].reshape(-1, 3, 3)[:, :, 0]
        return np.asarray(np.einsum("ij,ij->i", v, forward), dtype=float)

    def capsule_contact_forces(self) -> tuple[np.ndarray, np.ndarray]:
        """The floor's force on each pair's capsule in the last substep (the elliptic cone's
        contact forces): along its link (N, positive towards the head) and normal (N)."""
        d = self.data
        n = self._capsules.size
        axial, normal = np.zeros(n), np.zeros(n)
        if d.ncon == 0:
            return axial, normal
        c = d.contact
        adr = np.asarray(c.efc_address)
        geom = np.asarray(c.geom)
        floor_first = geom[:, 0] == self._floor
        on_floor = floor_first | (geom[:, 1] == self._floor)  # not another robot's body
        pair = self._geom_pair[np.where(floor_first, geom[:, 1], geom[:, 0])]
        ok = on_floor & (adr >= 0) & (pair >= 0) & (np.asarray(c.dim) == 3)  # pairs' condim
        adr, pair, sign = adr[ok], pair[ok], np.where(floor_first[ok], 1.0, -1.0)
        frame = np.asarray(c.frame)[ok].reshape(-1, 3, 3)  # rows: normal, tangent 1, 2
        f = d.efc_force[adr[:, None] + np.arange(3)]  # in the contact frame
        world = sign[:, None] * np.einsum("ij,ijk->ik", f, frame)  # on the capsule
        forward = d.xmat[self._capsule_body[pair]].reshape(-1, 3, 3)[:, :, 0]
        np.add.at(axial, pair, np.einsum("ij,ij->i", world, forward))
        np.add.at(normal, pair, f[:, 0])
        return axial, normal

    def step(self, dt_s: float, q_rad: np.ndarray) -> np.ndarray:
        """Advance by ``dt_s`` with the servos' set point moving linearly to ``q_rad`` (the
        angles the drives reached at its end); the new pose (x_mm, y_mm, θ_rad). The world
        integrates in whole substeps of at most its time step that add up to ``dt_s``.

        Raises:
            SimulationError: a bad step or angles, the world diverged, or this body shares
                its model with others (their world steps them all at once).
        """
        if self._shared:
            raise SimulationError(f"the body of {self.robot.name!r} shares its MuJoCo model "
                                  "with other robots: the world they share steps them all "
                                  "(MujocoFleetWorld.step)")
        k = substeps(dt_s, self.world.timestep_s)
        self.model.opt.timestep = dt_s / k
        ramp = self._ramp(k, q_rad, dt_s)
        step, model, d = self._mj.mj_step, self.model, self.data
        for i in range(k):
            self._set_inputs(ramp[i])
            step(model, d)
            self._after_substep()
        return self._finish(dt_s, k)

    def _ramp(self, k: int, q_rad: np.ndarray, dt_s: float) -> np.ndarray:
        """The servos' set points of the next ``k`` substeps of a step of ``dt_s``, linear
        from the last to ``q_rad`` (their rate and its change since the last step: the
        geared servo's feedforward); the step's sums start."""
        q = np.asarray(q_rad, dtype=float)
        if q.shape != (self.robot.joint_count,) or not np.isfinite(q).all():
            raise SimulationError(f"q_rad = {q!r}: need {self.robot.joint_count} finite angles")
        self._sensed = np.zeros(6)
        self._work = 0.0
        self._niter = 0
        self._q_next = q.copy()
        v = (q - self.q_cmd) / dt_s
        self._a_set = (v - self._v_set) / dt_s
        self._v_set = v
        ramp: np.ndarray = self.q_cmd + np.outer(np.arange(1, k + 1) / k, q - self.q_cmd)
        return ramp

    def _after_substep(self) -> None:
        """What each substep adds: the solver's iterations, the servos' work, the sensors."""
        d = self.data
        self._niter = max(self._niter, int(d.solver_niter[0]))
        self._work += float(np.abs(d.actuator_force[self._act_at] * d.qvel[self._vadr_at]).sum())
        if self._imu_errors is not None:  # each substep's state: their mean over the step
            g, a = self._imu_adr
            self._sensed[:3] += d.sensordata[g:g + 3]
            self._sensed[3:] += d.sensordata[a:a + 3]

    def _finish(self, dt_s: float, k: int) -> np.ndarray:
        """After the ``k`` substeps of a step of ``dt_s`` (their last set point the one the
        step was given): the pose, the twist, the sensors; the new pose."""
        d = self.data
        self.newton_max = max(self.newton_max, self._niter)
        self.actuator_work_j += self._work * dt_s / k
        if not np.isfinite(d.qpos).all():
            raise SimulationError(f"the MuJoCo world diverged at t = {self.t_s:.3f} s")
        self.q_cmd = self._q_next
        pose = self._frame()
        self.xi = _twist(self.pose, pose) / dt_s
        self.pose = pose
        self.t_s += dt_s
        if self._imu_errors is not None:
            sensed = self._sensed / k
            self.imu_true = ImuSample(self.t_s, sensed[:3], sensed[3:])
            self.imu = self._imu_errors.apply(self.t_s, dt_s, sensed[:3], sensed[3:])
        return self.pose

    # ------------------------------------------------------------------ what it exposes
    def points_3d_m(self) -> np.ndarray:
        """The 14 chain points (tail end, 12 joints, head end) in the world, m."""
        return self._chain_points(self._bodies)

    def _chain_points(self, bodies: np.ndarray) -> np.ndarray:
        """The tail end of each of the link bodies ``bodies`` and the head end of the last,
        in the world, m."""
        d = self.data
        xpos = d.xpos[bodies]
        xaxis = d.xmat[bodies].reshape(-1, 3, 3)[:, :, 0]
        tails = xpos - self._half * xaxis
        return np.vstack([tails, xpos[-1:] + self._half * xaxis[-1:]])

    def _frame(self) -> np.ndarray:
        m, n = self._m, len(self._bodies)
        if m + 1 < n:  # only the points _body_frame reads: the ends and the middle link's
            g = _body_frame(self._chain_points(self._bodies[[0, m, m + 1, n - 1]]), 1)
        else:
            g = _body_frame(self.points_3d_m(), m)
        g[:2] /= MM
        # keep θ continuous across ±π (the pose integrates turns)
        if hasattr(self, "pose"):
            g[2] = self.pose[2] + ((g[2] - self.pose[2] + math.pi) % (2 * math.pi) - math.pi)
        return g

    @property
    def q_rad(self) -> np.ndarray:
        """The joint angles the body has (not the set point)."""
        return np.array(self.data.qpos[self._qadr], dtype=np.float64)  # a copy

    def joints_reached_rad(self) -> np.ndarray | None:
        """What the joints' encoders read now (the geared servo: the joint angles to the
        nearest count), for the drives to report; None with ideal position servos (the
        joints are where the drives put them)."""
        return None if self.servo is None else self.servo.quantise(self.q_rad)

    @property
    def pose_mm_deg(self) -> tuple[float, float, float]:
        """The pose as the pose stream carries it: x_mm, y_mm, θ in degrees."""
        return float(self.pose[0]), float(self.pose[1]), math.degrees(float(self.pose[2]))

    def links_xy_mm(self) -> np.ndarray:
        """The 14 chain points in the world, ground plane (mm)."""
        return np.asarray(self.points_3d_m()[:, :2] / MM, dtype=np.float64)

    def link_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """Each link's midpoint (13, 3) in mm and rotation (13, 3, 3; columns x, y, z)."""
        d = self.data
        return d.xpos[self._bodies] / MM, d.xmat[self._bodies].reshape(-1, 3, 3).copy()

    @property
    def upright(self) -> float:
        """The least cosine of any link's tilt now (its z axis against the world's): 1 flat,
        0 on its side, < 0 upside down — the body has rolled over."""
        return float(self.data.xmat[self._bodies, 8].min())

    @property
    def side_tilt_deg(self) -> float:
        """The largest tilt now of any link's y axis (across the belly) out of the ground
        plane, in degrees: how far the body leans over, 180 once a link is upside down.
        (A link pitched up and yawed against it tilts its y axis too: the chain's own
        geometry, a few degrees in the Rectilinear humps.)"""
        if self.upright < 0.0:
            return 180.0
        y_up = np.abs(self.data.xmat[self._bodies, 7]).max()  # z component of each y axis
        return math.degrees(math.asin(min(1.0, float(y_up))))

    def contact_forces(self) -> np.ndarray:
        """Ground force on each link now, world axes, N: (13, 3) — x, y friction, z normal."""
        mj = self._mj
        out = np.zeros((self.robot.link_count, 3))
        f6 = np.zeros(6)
        d = self.data
        floor = self._floor_id
        for i in range(d.ncon):
            con = d.contact[i]
            link = self._geom_link.get(int(con.geom1), self._geom_link.get(int(con.geom2)))
            if link is None or floor not in (int(con.geom1), int(con.geom2)):
                continue  # another robot's, or one with another robot (not the ground)
            mj.mj_contactForce(self.model, d, i, f6)
            frame = con.frame.reshape(3, 3)  # rows: normal, tangent 1, tangent 2
            f = frame.T @ f6[:3]  # on geom2 from geom1, world axes
            out[link] += f if int(con.geom1) == floor else -f
        return out

    @property
    def _floor_id(self) -> int:
        return int(self._mj.mj_name2id(self.model, self._mj.mjtObj.mjOBJ_GEOM, "floor"))

    def joint_velocities_rad_s(self) -> np.ndarray:
        return np.array(self.data.qvel[self._vadr], dtype=np.float64)  # a copy

    @property
    def imu_gyro_bias_rad_s(self) -> np.ndarray | None:
        """The simulated gyro's bias now (sensor axes), the truth an estimate is judged by."""
        e = self._imu_errors
        return None if e is None else e.gyro_bias_rad_s.copy()


def substeps(dt_s: float, timestep_s: float) -> int:
    """The whole substeps of at most ``timestep_s`` that make a step of ``dt_s`` exactly.

    Raises:
        SimulationError: ``dt_s`` is not > 0.
    """
    if not dt_s > 0.0:
        raise SimulationError(f"dt_s = {dt_s!r}: must be > 0")
    return max(1, math.ceil(dt_s / timestep_s - 1e-9))


def mujoco_version() -> str:
    import mujoco

    return str(mujoco.__version__)

