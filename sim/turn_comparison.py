"""The turning gaits side by side in the rigid-body world (``snakectl compare turns``).

For each gait of :data:`gaits.names.TURNING_GAITS`:

1. *Grid.* Its amplitude at ``amplitudes`` points over (0, limit] and, at each, its period
   at ``period_factors`` times the fastest the servo limits allow there (the joints'
   velocity, acceleration and jerk within :data:`gaits.timing.LIMIT_FRACTION` of the
   limits, :func:`gaits.timing.period_for`, never faster than the gait's source; rounded
   up to whole control periods). Every grid point runs once (seed 0) for ``min_cycles``
   cycles, and on until the body has turned 90° (at most ``max_cycles`` cycles).
2. *Best setting.* The grid point with the highest turn rate whose joints stay within the
   limits (every point does by construction; a fit clipped at a joint's range would not
   count). The turn-rate/swept-area *front* is the grid points no other beats on both.
3. *Seeds.* The best setting runs from ``seeds`` starts: seed ``k`` draws the start heading
   (uniform on ±180°) and the gait's start phase (uniform over the cycle).

One run (:func:`run_turn`) drives the world by the gait's fitted joint targets (the
periodic spline of :func:`sim.runs.chain_joints`, no smoother: the targets are within the
limits already) in steps of ``period/steps_per_cycle`` and measures:

- ``deg_per_cycle``: the turn over the whole cycles after the first (a warm-up from the
  body at rest), per cycle; ``deg_per_s`` the same over the period.
- ``drift_mm_per_cycle``: the mean distance the body frame's origin moves from one cycle
  boundary to the next (same cycles); ``drift_mm_per_90deg``: from the start to the
  instant the turn reaches 90°.
- the swept region: the union of every link's footprint (a ``link length × body width``
  rectangle, 61.5 × 60 mm on this robot, about its midpoint along its ground-projected
  axis) sampled at ``sample_hz`` from the start to the 90° instant; its area in m² and in
  body lengths², and the radius of the smallest circle that holds it.
- ``energy_j_per_deg``: the servos' ∫ Σ|τ·q̇| dt (:attr:`sim.mujoco_world.MujocoWorld.
  actuator_work_j`) over the measured cycles, per degree turned.
- the joints' peak velocity, acceleration and jerk of the targets at that setting, with
  the limits.

Every run is one task (:mod:`sim.execution`: in this process, a process pool or a Dask
cluster), its result depending only on its setting and seed; the grids of all the gaits go
out as one map, the seeded runs at the bests as a second. Pure apart from the MuJoCo runs:
no files, no clock of its own; ``progress`` hears every run.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from gaits.fit import fit_cycle
from gaits.names import TURNING_GAITS
from gaits.registry import GaitSpec, get_gait
from gaits.robot import Robot
from gaits.timing import LIMIT_FRACTION, period_for, phase_peaks
from sim.errors import SimulationError
from sim.execution import Engine, ExecutionSettings, Progress, ProgressFn, Runner, SerialRunner
from sim.mujoco_world import MujocoWorld, WorldConfig
from sim.runs import RunConfig, chain_joints

MM2_PER_M2 = 1e6


@dataclass(frozen=True)
class ComparisonSettings:
    """The grid and the runs (defaults: the documented comparison; ``quick``: for tests)."""

    amplitudes: int = 4
    period_factors: tuple[float, ...] = (1.0, 1.5)
    seeds: int = 3
    turn_deg: float = 90.0
    #: whole cycles every run takes at least (the first is a warm-up, the rest are measured)
    min_cycles: int = 4
    max_cycles: int = 60
    steps_per_cycle: int = 200
    sample_hz: float = 20.0
    world: WorldConfig = field(default_factory=WorldConfig)
    gaits: tuple[str, ...] = tuple(str(g) for g in TURNING_GAITS)

    def __post_init__(self) -> None:
        if not 1 <= self.amplitudes <= 50:
            raise SimulationError(f"amplitudes = {self.amplitudes}: must be in 1..50")
        if not self.period_factors or any(not 1.0 <= f <= 10.0 for f in self.period_factors):
            raise SimulationError(f"period factors {self.period_factors}: each in [1, 10]")
        if not 1 <= self.seeds <= 100:
            raise SimulationError(f"seeds = {self.seeds}: must be in 1..100")
        if not 2 <= self.min_cycles <= self.max_cycles <= 1000:
            raise SimulationError(f"min_cycles = {self.min_cycles}, max_cycles = "
                                  f"{self.max_cycles}: need 2 ≤ min ≤ max ≤ 1000")
        if self.sample_hz < 20.0:
            raise SimulationError(f"sample_hz = {self.sample_hz}: the swept area needs ≥ 20 Hz")
        for g in self.gaits:
            if get_gait(g).name not in TURNING_GAITS:
                raise SimulationError(f"{g!r} is not a turning gait; they are: "
                                      + ", ".join(TURNING_GAITS))

    @classmethod
    def quick(cls, **changes: Any) -> ComparisonSettings:
        """A small grid for tests: 2 amplitudes, one period, 2 seeds, 45°, 3 to 40 cycles,
        100 steps a cycle."""
        kw: dict[str, Any] = {"amplitudes": 2, "period_factors": (1.0,), "seeds": 2,
                              "turn_deg": 45.0, "min_cycles": 3, "max_cycles": 40,
                              "steps_per_cycle": 100}
        kw.update(changes)
        return cls(**kw)


@dataclass(frozen=True)
class Setting:
    """One grid point: the gait's parameter, its period and its joints' peaks there."""

    gait: str
    value: float
    period_s: float
    peak_position_rad: float
    peaks: tuple[float, float, float]  # velocity, acceleration, jerk of the targets
    saturated: bool  # the fit clipped a joint at its range

    def within(self, robot: Robot) -> bool:
        lim = _limits(robot)
        return (not self.saturated and self.peak_position_rad
                <= float(robot.position_limits_rad.min())
                and all(p <= LIMIT_FRACTION * v * (1 + 1e-9) for p, v in zip(self.peaks, lim,
                                                                               strict=True)))


@dataclass(frozen=True, eq=False)
class TurnRun:
    """What one run measured (see the module doc); ``region`` is the swept region (a
    shapely geometry, in mm, in the world) and ``swept_*`` None when the turn never reached
    the target angle."""

    setting: Setting
    seed: int
    start_heading_deg: float
    start_phase: float
    cycles: int
    deg_per_cycle: float
    drift_mm_per_cycle: float
    drift_mm_per_turn: float | None
    swept_area_mm2: float | None
    swept_radius_mm: float | None
    energy_j_per_deg: float
    region: Any

    @property
    def deg_per_s(self) -> float:
        return self.deg_per_cycle / self.setting.period_s


def _limits(robot: Robot) -> tuple[float, float, float]:
    return (float(robot.velocity_limits_rad_s.min()),
            float(robot.acceleration_limits_rad_s2.min()), float(robot.jerk_limits_rad_s3.min()))


def settings_grid(spec: GaitSpec, robot: Robot, cfg: ComparisonSettings) -> list[Setting]:
    """The grid of one gait (module doc, step 1)."""
    return [s for k in range(1, cfg.amplitudes + 1)
            for s in amplitude_settings(spec.name, k, robot, cfg)]


def amplitude_settings(gait: str, k: int, robot: Robot, cfg: ComparisonSettings
                       ) -> list[Setting]:
    """The grid points of a gait's ``k``-th amplitude (of ``cfg.amplitudes``), one per period
    factor: its timing and its fit to the joints, a second of work or so (a task of its
    own in :func:`compare_turns`)."""
    spec = get_gait(gait)
    value = spec.limit * k / cfg.amplitudes
    shape = spec.make_shape(value, robot)
    cycle = phase_peaks(spec, shape, robot)  # rad per cycle^k, any period
    t_need, _ = period_for(cycle, robot, LIMIT_FRACTION)
    q, _ = fit_cycle(spec, shape, robot, 100)
    peak_q = float(np.abs(q).max())
    saturated = bool(np.any(np.abs(q) >= robot.position_limits_rad - 1e-12))
    out = []
    for f in cfg.period_factors:
        ticks = math.ceil(max(t_need, spec.paper_period_s) * f * robot.control_rate_hz - 1e-9)
        period = ticks / robot.control_rate_hz
        mx = cycle.max(axis=1)
        out.append(Setting(spec.name, value, period, peak_q,
                           (float(mx[0] / period), float(mx[1] / period ** 2),
                            float(mx[2] / period ** 3)), saturated))
    return out


def start_of(seed: int) -> tuple[float, float]:
    """(start heading in rad, start phase in [0, 1)) of a seed."""
    rng = np.random.default_rng(seed)
    return float(rng.uniform(-math.pi, math.pi)), float(rng.uniform(0.0, 1.0))


def footprints(mid_mm: np.ndarray, rot: np.ndarray, length_mm: float, width_mm: float
               ) -> np.ndarray:
    """The links' rectangles on the ground, (n_links, 4, 2) corners in mm: ``length`` along
    each link's ground-projected x axis, ``width`` across, about its midpoint."""
    ax = rot[:, :2, 0]
    ax = ax / np.linalg.norm(ax, axis=1, keepdims=True)
    across = np.stack([-ax[:, 1], ax[:, 0]], axis=1)
    a, b = 0.5 * length_mm * ax, 0.5 * width_mm * across
    c = mid_mm[:, None, :2]
    return np.stack([c[:, 0] - a - b, c[:, 0] + a - b, c[:, 0] + a + b, c[:, 0] - a + b], axis=1)


def swept_region(rectangles: np.ndarray) -> Any:
    """The union of rectangles (m, 4, 2) in mm, a shapely geometry."""
    import shapely

    return shapely.union_all(shapely.polygons(rectangles))


def run_turn(setting: Setting, seed: int, robot: Robot, cfg: ComparisonSettings) -> TurnRun:
    """One run of ``setting`` from ``seed``'s start (module doc)."""
    import shapely

    spec = get_gait(setting.gait)
    params = spec.with_period(spec.make_shape(setting.value, robot), setting.period_s)
    period = setting.period_s
    joints = chain_joints(spec.name, params, robot, RunConfig())
    heading, phase = start_of(seed)
    t0 = phase * period

    def q_at(t: float) -> np.ndarray:
        return joints(t + t0)

    world = MujocoWorld(robot, cfg.world, pose0=(0.0, 0.0, heading), q0_rad=q_at(0.0))
    heading = float(world.pose[2])  # the body frame once settled
    n = cfg.steps_per_cycle
    h = period / n
    every = max(1, math.floor(1.0 / (cfg.sample_hz * h) + 1e-9))
    target = math.radians(cfg.turn_deg)
    rects = [footprints(*world.link_frames(), robot.link_length_mm, robot.body_width_mm)]
    boundary = [world.pose.copy()]
    work = [0.0]
    turned_at: np.ndarray | None = None
    step, cycles = 0, 0
    while cycles < cfg.min_cycles or (turned_at is None and cycles < cfg.max_cycles):
        for _ in range(n):
            step += 1
            world.step(h, q_at(step * h))
            if turned_at is None:
                if step % every == 0 or abs(world.pose[2] - heading) >= target:
                    rects.append(footprints(*world.link_frames(), robot.link_length_mm,
                                            robot.body_width_mm))
                if abs(world.pose[2] - heading) >= target:
                    turned_at = world.pose.copy()
        cycles += 1
        boundary.append(world.pose.copy())
        work.append(world.actuator_work_j)
    b = np.array(boundary)
    measured = cycles - 1  # the cycles after the first
    turn_deg = math.degrees(float(b[-1, 2] - b[1, 2]))
    drift = float(np.hypot(*np.diff(b[1:, :2], axis=0).T).mean())
    energy = (work[-1] - work[1]) / max(abs(turn_deg), 1e-9)
    region = area = radius = turn_drift = None
    if turned_at is not None:
        region = swept_region(np.concatenate(rects))
        area = float(region.area)
        radius = float(shapely.minimum_bounding_radius(region))
        turn_drift = float(math.hypot(*(turned_at[:2] - b[0, :2])))
    return TurnRun(setting, seed, math.degrees(heading), phase, cycles, turn_deg / measured,
                   drift, turn_drift, area, radius, energy, region)


@dataclass(frozen=True, eq=False)
class GaitComparison:
    """One gait's grid, its best setting and the seeded runs there."""

    gait: str
    grid: tuple[TurnRun, ...]
    best: Setting
    runs: tuple[TurnRun, ...]
    front: tuple[TurnRun, ...]


def pareto_front(runs: Sequence[TurnRun]) -> tuple[TurnRun, ...]:
    """The runs no other turns faster with a smaller swept area (runs that reached the turn)."""
    done = [r for r in runs if r.swept_area_mm2 is not None]

    def beaten(r: TurnRun) -> bool:
        assert r.swept_area_mm2 is not None
        return any(o is not r and o.swept_area_mm2 is not None
                   and abs(o.deg_per_s) >= abs(r.deg_per_s)
                   and o.swept_area_mm2 <= r.swept_area_mm2
                   and (abs(o.deg_per_s) > abs(r.deg_per_s)
                        or o.swept_area_mm2 < r.swept_area_mm2) for o in done)
    return tuple(sorted((r for r in done if not beaten(r)), key=lambda r: abs(r.deg_per_s)))


def best_setting(grid: Sequence[TurnRun], robot: Robot) -> Setting:
    """The fastest-turning grid point within the limits (module doc, step 2).

    Raises:
        SimulationError: no grid point keeps the joints within the limits.
    """
    ok = [r for r in grid if r.setting.within(robot)]
    if not ok:
        raise SimulationError(f"{grid[0].setting.gait if grid else '?'}: no grid point "
                              "keeps the joints within the limits")
    return max(ok, key=lambda r: abs(r.deg_per_s)).setting


def describe(r: TurnRun) -> str:
    """One line of a run, for progress."""
    spec = get_gait(r.setting.gait)
    return (f"{spec.name} {spec.parameter} = {r.setting.value:.4g}, T = "
            f"{r.setting.period_s:g} s, seed {r.seed}: {r.deg_per_s:+.2f} deg/s over "
            f"{r.cycles} cycles, drift {r.drift_mm_per_cycle:.0f} mm/cycle")


def compare_turns(robot: Robot, cfg: ComparisonSettings, runner: Runner | None = None,
                  progress: ProgressFn | None = None) -> list[GaitComparison]:
    """Every gait of ``cfg.gaits``, in order: the grids' settings (a map of
    :func:`amplitude_settings` tasks on ``runner``, default this process), every gait's grid
    as one map of :func:`run_turn` tasks, then every gait's seeded runs at its best as
    another. Each run is a task of its own and the results come back in task order, so the
    comparison is the same on every engine. ``progress`` hears every
    run, counted over the whole comparison (grid first, then the seeds)."""
    specs = [get_gait(g) for g in cfg.gaits]
    own = runner is None
    run_on = runner or SerialRunner(ExecutionSettings(Engine.SERIAL))
    try:
        return _compare_on(run_on, specs, robot, cfg, progress)
    finally:
        if own:
            run_on.close()


def _compare_on(runner: Runner, specs: Sequence[GaitSpec], robot: Robot,
                cfg: ComparisonSettings, progress: ProgressFn | None) -> list[GaitComparison]:
    # the grids' timing and fits, a task per amplitude (not counted as runs)
    points = runner.map(amplitude_settings, [(spec.name, k, robot, cfg) for spec in specs
                                             for k in range(1, cfg.amplitudes + 1)])
    grids = [[s for p in points[i * cfg.amplitudes:(i + 1) * cfg.amplitudes] for s in p]
             for i in range(len(specs))]
    calls = [(s, 0, robot, cfg) for grid in grids for s in grid]
    total = len(calls) + len(specs) * cfg.seeds
    before_runs, before_s, last_s = 0, 0.0, 0.0  # the runs and wall time of the first map

    def counted(p: Progress) -> None:
        nonlocal last_s
        last_s = p.elapsed_s
        if progress is not None:
            progress(replace(p, done=p.done + before_runs, total=total,
                             elapsed_s=p.elapsed_s + before_s, index=p.index + before_runs))

    ran = runner.map(run_turn, calls, counted)
    before_runs, before_s = len(calls), last_s
    by_gait: list[list[TurnRun]] = []
    for grid in grids:
        by_gait.append(ran[:len(grid)])
        ran = ran[len(grid):]
    bests = [best_setting(g, robot) for g in by_gait]
    seeded = runner.map(run_turn, [(b, seed, robot, cfg) for b in bests
                                   for seed in range(cfg.seeds)], counted)
    return [GaitComparison(spec.name, tuple(g), b,
                           tuple(seeded[k * cfg.seeds:(k + 1) * cfg.seeds]), pareto_front(g))
            for k, (spec, g, b) in enumerate(zip(specs, by_gait, bests, strict=True))]


def _stat(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    v = [x for x in values if x is not None]
    if len(v) < len(values) or not v:
        return None, None
    return float(np.mean(v)), float(np.std(v))


def row(c: GaitComparison, robot: Robot) -> dict[str, Any]:
    """The JSON row of one gait (means over the seeds, with their standard deviations)."""
    spec = get_gait(c.gait)
    b = c.best
    lim = _limits(robot)
    runs = c.runs
    dpc, dpc_sd = _stat([r.deg_per_cycle for r in runs])
    area, area_sd = _stat([r.swept_area_mm2 for r in runs])
    radius, radius_sd = _stat([r.swept_radius_mm for r in runs])
    d90, _ = _stat([r.drift_mm_per_turn for r in runs])
    drift, drift_sd = _stat([r.drift_mm_per_cycle for r in runs])
    energy, _ = _stat([r.energy_j_per_deg for r in runs])
    assert dpc is not None and dpc_sd is not None and drift is not None and energy is not None
    length_m = robot.body_length_mm * 1e-3
    return {
        "gait": str(c.gait),
        "title": spec.title,
        "params": {spec.parameter: b.value, "period_s": b.period_s},
        "seeds": len(runs),
        "deg_per_cycle": dpc, "deg_per_cycle_sd": dpc_sd,
        "deg_per_s": dpc / b.period_s, "deg_per_s_sd": dpc_sd / b.period_s,
        "drift_mm_per_cycle": drift, "drift_mm_per_cycle_sd": drift_sd,
        "drift_mm_per_90deg": d90,
        "swept_area_m2": None if area is None else area / MM2_PER_M2,
        "swept_area_m2_sd": None if area_sd is None else area_sd / MM2_PER_M2,
        "swept_area_body_lengths2": None if area is None else area / MM2_PER_M2 / length_m ** 2,
        "swept_radius_mm": radius, "swept_radius_mm_sd": radius_sd,
        "peak_position_rad": b.peak_position_rad,
        "peak_velocity_rad_s": b.peaks[0], "peak_acceleration_rad_s2": b.peaks[1],
        "peak_jerk_rad_s3": b.peaks[2],
        "limit_position_rad": float(robot.position_limits_rad.min()),
        "limit_velocity_rad_s": lim[0], "limit_acceleration_rad_s2": lim[1],
        "limit_jerk_rad_s3": lim[2], "limit_fraction": LIMIT_FRACTION,
        "within_limits": b.within(robot),
        "energy_j_per_deg": energy,
        "runs": [{"seed": r.seed, "start_heading_deg": r.start_heading_deg,
                  "start_phase": r.start_phase, "cycles": r.cycles,
                  "deg_per_cycle": r.deg_per_cycle, "drift_mm_per_cycle": r.drift_mm_per_cycle,
                  "swept_area_m2": None if r.swept_area_mm2 is None
                  else r.swept_area_mm2 / MM2_PER_M2,
                  "swept_radius_mm": r.swept_radius_mm} for r in runs],
        "grid": [_point(r) for r in c.grid],
        "front": [_point(r) for r in c.front],
    }


def _point(r: TurnRun) -> dict[str, Any]:
    return {"value": r.setting.value, "period_s": r.setting.period_s, "deg_per_s": r.deg_per_s,
            "swept_area_m2": None if r.swept_area_mm2 is None else r.swept_area_mm2 / MM2_PER_M2,
            "peak_position_rad": r.setting.peak_position_rad}
