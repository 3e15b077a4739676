"""Gait runs on either body model, and the sweeps that make the control-to-action maps.

A *run* drives one gait at one parameter value for whole cycles, starting at the origin
facing +x, and reports the net motion and the time-averaged body velocity. The two models:

- ``continuous`` — the gait's body curve itself (:class:`sim.sources.CurveSource`), with
  the paper's contact schedule (Turn-in-Place: ``ground_margin_mm = 0``);
- ``articulated`` — the 13-link chain (:class:`sim.sources.ChainSource`) driven by the joint
  angles the backbone fit gives for the gait's chain variant (one link of ground margin and
  servo-friendly timing, see :mod:`gaits.fit`, :func:`gaits.tip.chain_variant`), fitted at
  ``fit_phases`` instants per cycle and splined — or by what the drives reach for them
  (``RunConfig.servo``);
- ``mujoco`` — the same joints driving the 13 rigid links of the rigid-body world
  (:mod:`sim.mujoco_world`, :mod:`sim.mujoco_runs`; ``RunConfig.world``): Coulomb contact
  instead of the shape-centric model.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gaits import rectilinear, tip
from gaits.errors import check_range
from gaits.fit import fit_cycle
from gaits.names import Gait
from gaits.registry import get_gait
from gaits.robot import Robot
from gaits.timing import chain_timing
from sim import sources
from sim.batch import simulate_batch
from sim.contact_weighting import WeightedChainSource
from sim.dynamics import Model, Trajectory, simulate
from sim.errors import SimulationError
from sim.mujoco_runs import simulate_joints, world_parameters
from sim.mujoco_world import WorldConfig
from sim.sources import ChainSource, CurveSource, Periodic, sampled_joints
from sim.world import World

ServoResponse = Callable[[Robot, np.ndarray, np.ndarray, float], tuple[np.ndarray, np.ndarray]]
#: the models whose body is the 13-link chain (driven by the fitted joints)
CHAIN_MODELS: tuple[World, ...] = (World.ARTICULATED, World.MUJOCO)
#: sweeps look past the robot's ±120 mm to ±150 mm, as the paper's Figure 4 does
WIDE_AMPLITUDE_LIMIT_MM = 160.0
WIDE_CURVATURE_LIMIT_PER_MM = 2.0e-3


@dataclass(frozen=True, slots=True)
class RunConfig:
    """How to discretise a run. Defaults: 200 steps per cycle (25 ms for Turn-in-Place;
    halving it moves the 10-cycle rotation by about 0.1 %, the tests bound it by 0.5 %),
    160 samples along the continuous body (5 mm; 320 moves the rotation by 0.1 %), 6 per
    link on the chain."""

    steps_per_cycle: int = 200
    samples: int = 160
    samples_per_link: int = 6
    fit_phases: int = 100
    model: Model = field(default_factory=Model)
    #: gait period; None keeps the gait's own (the paper's on the continuous model:
    #: Turn-in-Place 5 s, Rectilinear 2.5 s from f = −0.4 Hz; on the chain the robot's,
    #: from its joint limits, gaits.timing; the sign of f, the wave's direction, is kept)
    period_s: float | None = None
    #: articulated model: what the drives reach for the fitted joint targets over one
    #: period, ``servo(robot, t_s, q_rad, period_s) -> (t_s, q_rad)`` (the snakectl command
    #: line passes the joint smoother's steady response); None: the targets themselves
    servo: ServoResponse | None = None
    #: articulated model: contact weighting of the samples (sim.contact_weighting):
    #: "band" (height band, the default and the maps'), "ground", "load"
    contact: str = "band"
    #: mujoco model: the rigid-body world
    world: WorldConfig = field(default_factory=WorldConfig)


@dataclass(frozen=True, slots=True, eq=False)
class RunResult:
    """One gait run: its trajectory, and its mean body velocity once steady."""

    gait: str
    param: float
    body_model: str
    cycles: int
    period_s: float
    trajectory: Trajectory
    xi_mean: np.ndarray  # (3,) mm/s, mm/s, deg/s, averaged after ``steady_from_s``
    steady_from_s: float

    @property
    def net(self) -> np.ndarray:
        """Net motion of the body frame: dx_mm, dy_mm (world), dθ in degrees."""
        g = self.trajectory.pose[-1]
        return np.array([g[0], g[1], math.degrees(g[2])])

    @property
    def duration_s(self) -> float:
        """Simulated time of the run (s)."""
        return float(self.trajectory.t_s[-1] - self.trajectory.t_s[0])


def gait_params(gait: str, value: float, robot: Robot, body_model: str, wide: bool = False,
                period_s: float | None = None) -> Any:
    """Checked gait parameters for a model; ``wide`` lifts the parameter limit for sweeps
    (Turn-in-Place and Rectilinear); ``period_s`` replaces the gait's period.

    Raises:
        SimulationError: a turning gait of :mod:`gaits.turning` on the continuous model.
    """
    spec = get_gait(gait)
    chain = body_model in CHAIN_MODELS
    if spec.name not in (Gait.TIP, Gait.RECTILINEAR):  # a turning gait's joint waves
        if not chain:
            raise SimulationError(
                f"gait {spec.name} is given by its joint angles and has no continuous body "
                f"curve of its own: run it on the chain (--model "
                f"{' or '.join(w.value for w in CHAIN_MODELS)})")
        shape = spec.make_shape(value, robot)
        return spec.with_period(shape, period_s if period_s is not None
                                else chain_timing(spec.name, robot).period_s)
    if chain and period_s is None:  # the robot's timing, from its joint limits
        period_s = chain_timing(spec.name, robot).period_s
    if spec.name is Gait.TIP:
        tp = tip.TipParams(value, body_length_mm=robot.body_length_mm,
                           amplitude_limit_mm=WIDE_AMPLITUDE_LIMIT_MM if wide
                           else tip.AMPLITUDE_LIMIT_MM,
                           period_s=tip.PAPER_PERIOD_S if period_s is None else period_s)
        return tip.chain_variant(tp, robot.link_length_mm) if chain else tp
    p = rectilinear.RectilinearParams(
        value, body_length_mm=robot.body_length_mm,
        curvature_limit_per_mm=WIDE_CURVATURE_LIMIT_PER_MM if wide
        else rectilinear.CURVATURE_LIMIT_PER_MM)
    if chain:
        p = rectilinear.chain_variant(p)
    if period_s is not None:
        check_range("period_s", period_s, 0.2, 1000.0, "s")
        p = dataclasses.replace(p, frequency_hz=math.copysign(1.0 / period_s, p.frequency_hz))
    return p


def fitted_joints(gait: str, params: Any, robot: Robot, phases: int) -> tuple[np.ndarray,
                                                                              np.ndarray]:
    """Joint angles of the chain fitted to the gait at ``phases`` instants of one cycle."""
    spec = get_gait(gait)
    q, _ = fit_cycle(spec, params, robot, phases)
    return float(params.period_s) * np.arange(phases) / phases, q


def chain_joints(gait: str, params: Any, robot: Robot,
                 config: RunConfig) -> Callable[[float], np.ndarray]:
    """The chain's joint angles over time (periodic): fitted, through ``config.servo``."""
    period = float(params.period_s)
    t, q = fitted_joints(get_gait(gait).name, params, robot, config.fit_phases)
    if config.servo is not None:
        t, q = config.servo(robot, t, q, period)
    return sampled_joints(t, q, period)


def body_source(gait: str, params: Any, robot: Robot, body_model: str,
                config: RunConfig) -> Periodic:
    """The prepared, one-cycle-tabulated body of a gait on the chosen model."""
    spec = get_gait(gait)
    period = float(params.period_s)
    if body_model == "continuous":
        src: Any = CurveSource(spec.body_curve, params, robot.body_length_mm, config.samples)
    elif body_model == "articulated" and config.contact != "band":
        src = WeightedChainSource(chain_joints(spec.name, params, robot, config), robot,
                                  config.samples_per_link, weighting=config.contact)
    elif body_model == "articulated":
        src = ChainSource(chain_joints(spec.name, params, robot, config), robot,
                          config.samples_per_link)
    else:
        raise SimulationError(f"unknown body model {body_model!r}; known: "
                              f"{', '.join(w.value for w in World)}")
    return Periodic(src, period, config.steps_per_cycle)


def run_gait(gait: str, value: float, robot: Robot, body_model: str = "continuous",
             cycles: int = 10, config: RunConfig | None = None, warmup_cycles: int = 0,
             wide: bool = False) -> RunResult:
    """Run ``cycles`` whole gait cycles from the origin; average ξ after ``warmup_cycles``."""
    cfg = config or RunConfig()
    spec = get_gait(gait)
    body_model = World.parse(body_model, "body model")
    if cycles < 1 or not 0 <= warmup_cycles < cycles:
        raise SimulationError(f"cycles = {cycles}, warmup_cycles = {warmup_cycles}: need "
                              "cycles ≥ 1 and 0 ≤ warmup < cycles")
    params = gait_params(spec.name, value, robot, body_model, wide, cfg.period_s)
    period = float(params.period_s)
    if body_model == "mujoco":
        traj = simulate_joints(robot, cfg.world,
                               chain_joints(spec.name, params, robot, cfg), cycles * period,
                               period / cfg.steps_per_cycle)
    else:
        source = body_source(spec.name, params, robot, body_model, cfg)
        traj = simulate(source, cfg.model, cycles * period, period / cfg.steps_per_cycle)
    start = warmup_cycles * period
    xi = traj.mean_xi(start)
    return RunResult(spec.name, float(value), body_model, cycles, period, traj,
                     np.array([xi[0], xi[1], math.degrees(xi[2])]), start)


def default_values(gait: str) -> np.ndarray:
    """The sweep grid: Ā from −150 to 150 mm by 10 (paper Fig. 4), κ over the robot's
    ±1.5e−3 1/mm by 2.5e−4, a turning gait's amplitude over ± its limit in eighths (its
    parameters refuse a wider one: the limit keeps the joints inside ±80°)."""
    spec = get_gait(gait)
    if spec.name is Gait.TIP:
        return np.linspace(-150.0, 150.0, 31)
    if spec.name is Gait.RECTILINEAR:
        return np.linspace(-1.5e-3, 1.5e-3, 13)
    return np.linspace(-spec.limit, spec.limit, 17)


def sweep_point(gait: str, value: float, robot: Robot, body_model: str, cycles: int,
                warmup_cycles: int, config: RunConfig) -> dict[str, float]:
    """One point of a control-to-action sweep (a plain dict, cheap to send between
    processes): the steady mean body velocity at one parameter value."""
    r = run_gait(gait, value, robot, body_model, cycles, config, warmup_cycles, wide=True)
    return {"param": float(value), "xi_x_mm_s": float(r.xi_mean[0]),
            "xi_y_mm_s": float(r.xi_mean[1]), "xi_omega_deg_s": float(r.xi_mean[2])}


def model_parameters(gait: str, robot: Robot, body_model: str, config: RunConfig,
                     cycles: int, warmup_cycles: int) -> dict[str, Any]:
    """What a map or a run came from, for its file."""
    m = config.model
    params = gait_params(gait, 0.0, robot, body_model, period_s=config.period_s)
    out: dict[str, Any]
    if body_model == "mujoco":
        out = {"body_model": body_model, "robot": robot.name,
               **world_parameters(config.world),
               "period_s": float(params.period_s), "cycles": cycles,
               "warmup_cycles": warmup_cycles, "steps_per_cycle": config.steps_per_cycle,
               "fit_phases": config.fit_phases,
               "servo": ("ideal" if config.servo is None
                         else getattr(config.servo, "__name__", "custom"))}
        return _gait_parameters(gait, params, out)
    out = {
        "body_model": body_model,
        "robot": robot.name,
        "density_kg_per_mm": m.density_kg_per_mm,
        "mu_f_N_s_per_m2": m.friction.mu_f,
        "mu_b_N_s_per_m2": m.friction.mu_b,
        "mu_n_N_s_per_m2": m.friction.mu_n,
        "quasi_static": m.quasi_static,
        "period_s": float(params.period_s),
        "cycles": cycles,
        "warmup_cycles": warmup_cycles,
        "steps_per_cycle": config.steps_per_cycle,
        "integrator": "quasi-static exact" if m.quasi_static else
        "implicit-friction (backward Euler) momentum, trapezoidal SE(2) exponential pose",
    }
    if body_model == "continuous":
        out["samples"] = config.samples
    else:
        out["samples_per_link"] = config.samples_per_link
        out["fit_phases"] = config.fit_phases
        out["servo"] = ("ideal" if config.servo is None
                        else getattr(config.servo, "__name__", "custom"))
        out["contact_band_mm"] = [sources.CONTACT_FULL_MM, sources.CONTACT_NONE_MM]
        if config.contact != "band":
            out["contact_weighting"] = config.contact
    return _gait_parameters(gait, params, out)


def _gait_parameters(gait: str, params: Any, out: dict[str, Any]) -> dict[str, Any]:
    if get_gait(gait).name is Gait.TIP:
        out["ground_margin_mm"] = params.ground_margin_mm
        out["amplitude_profile"] = params.amplitude_profile
        out["ramp_mm"] = params.ramp_mm
        out["contact_blend_mm"] = params.contact_blend_mm
    return out


def sweep_chunk(gait: str, values: Sequence[float], robot: Robot, body_model: str,
                cycles: int, warmup_cycles: int, config: RunConfig) -> list[dict[str, float]]:
    """:func:`sweep_point` for several values at once, integrated in lockstep
    (:func:`sim.batch.simulate_batch`): the same numbers, a fraction of the time."""
    if body_model == "mujoco":  # one world per value: nothing to batch
        return [sweep_point(gait, float(v), robot, body_model, cycles, warmup_cycles, config)
                for v in values]
    spec = get_gait(gait)
    params = [gait_params(spec.name, float(v), robot, body_model, True, config.period_s)
              for v in values]
    period = float(params[0].period_s)
    sources = [body_source(spec.name, p, robot, body_model, config) for p in params]
    out = []
    for v, tr in zip(values, simulate_batch(sources, config.model, cycles * period),
                     strict=True):
        xi = tr.mean_xi(warmup_cycles * period)
        out.append({"param": float(v), "xi_x_mm_s": float(xi[0]), "xi_y_mm_s": float(xi[1]),
                    "xi_omega_deg_s": math.degrees(float(xi[2]))})
    return out
