"""Pass 3 on hand-built unicycle trajectories with known answers, and the MPC (pass 2)
against known answers (a straight line, a circle)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaits.maps import ControlToActionMap, GaitMaps, linear_maps
from gaits.names import Gait
from planner.mpc import UnicycleMPC, UnicycleTrajectory, arc_step_np
from planner.plan import Waypoint
from planner.refine import RefineConfig, least_drift_rate, refine, tip_poses, tip_rl_tip

MAPS = linear_maps(tip_x=0.0)  # Φ^TiP = (0, 0, 0.0382·Ā), Φ^RL = (36, 0, −1696.7·κ)
K_TIP, K_RL = 0.0382, -1696.7


def unicycle(omegas_deg_s: list[float], v: float = 36.0, dt: float = 5.0) -> UnicycleTrajectory:
    pose = np.array([0.0, 0.0, 0.0])
    poses = [pose]
    for w in omegas_deg_s:
        pose = arc_step_np(pose, v, math.radians(w), dt)
        poses.append(pose)
    p = np.array(poses)
    p[:, 2] = np.degrees(p[:, 2])
    inputs = np.array([[v, w] for w in omegas_deg_s])
    return UnicycleTrajectory(dt * np.arange(len(p)), p, inputs)


def test_sharp_corner_gets_tip_rl_tip_with_six_cycles_each():
    omegas = [0.0] * 5 + [4.0, 4.0] + [0.0] * 5  # 4 deg/s > 0.85 × 2.545 deg/s
    traj = unicycle(omegas)
    out = refine(traj, MAPS, RefineConfig(rl_frequency_hz=-0.4))  # the paper's f^RL
    assert out.sharp_runs == ((5, 7),)
    gaits = [w.gait for w in out.waypoints]
    # start, 5 RL points, 6 TiP, RL line, 6 TiP, 5 RL points
    assert gaits[:6] == ["rectilinear"] * 6
    assert gaits[6:12] == ["tip"] * 6
    n_line = gaits[12:].index("tip")
    g5, g7 = traj.poses[5], traj.poses[7]
    d = math.hypot(*(g7[:2] - g5[:2]))
    # RL cycles set by Φ^RL_x(0) and T^RL = 2.5 s: the fewest that ask no more than 36 mm/s
    assert n_line == math.ceil(d / (36.0 * 2.5))
    assert gaits[12 + n_line: 18 + n_line] == ["tip"] * 6
    assert gaits[18 + n_line:] == ["rectilinear"] * 5
    th_jk = math.degrees(math.atan2(g7[1] - g5[1], g7[0] - g5[0]))
    first, second = out.waypoints[6:12], out.waypoints[12 + n_line: 18 + n_line]
    # ω^MG = Δθ·f^TiP/6 and Ā = (Φ^TiP_ω)⁻¹(ω^MG)
    assert first[0].param == pytest.approx((th_jk - 0.0) * 0.2 / 6 / K_TIP)
    assert second[0].param == pytest.approx((40.0 - th_jk) * 0.2 / 6 / K_TIP)
    assert all(w.x_mm == pytest.approx(g5[0]) and w.y_mm == pytest.approx(g5[1]) for w in first)
    assert first[-1].theta_deg == pytest.approx(th_jk)
    assert second[-1].theta_deg == pytest.approx(40.0)
    assert (second[-1].x_mm, second[-1].y_mm) == pytest.approx((g7[0], g7[1]))
    line = out.waypoints[12:12 + n_line]
    assert all(w.param == 0.0 and w.theta_deg == pytest.approx(th_jk) for w in line)
    # times: TiP cycles are 5 s, RL cycles 2.5 s, unicycle points 5 s
    t = [w.t_s for w in out.waypoints]
    assert t[6] - t[5] == pytest.approx(5.0) and t[13] - t[12] == pytest.approx(2.5)
    assert np.all(np.diff(t) > 0)


def test_gentle_bend_stays_rectilinear_with_the_right_curvature():
    omegas = [0.0] * 3 + [2.0] * 4 + [-1.5] * 2 + [0.0] * 2
    out = refine(unicycle(omegas), MAPS)
    assert out.sharp_runs == ()
    assert all(w.gait == "rectilinear" for w in out.waypoints)
    kappas = [w.param for w in out.waypoints[1:]]
    expect = [w / K_RL for w in omegas]  # κ = (Φ^RL_ω)⁻¹(ω)
    assert kappas == pytest.approx(expect)


def test_threshold_compares_magnitudes():
    """A fast turn to the right is not Rectilinear-traversable either
    (docs/design.md#5-traversability-by-the-magnitude-of-the-turn-rate)."""
    out = refine(unicycle([0.0] * 3 + [-4.0] * 2 + [0.0] * 3), MAPS)
    assert out.sharp_runs == ((3, 5),)
    thr = 0.85 * 1696.7 * 1.5e-3
    just_in = refine(unicycle([0.0, thr - 1e-6, 0.0]), MAPS)
    just_out = refine(unicycle([0.0, thr + 1e-3, 0.0]), MAPS)
    assert just_in.sharp_runs == () and just_out.sharp_runs == ((1, 2),)


def test_big_turn_gets_enough_cycles_instead_of_saturating():
    # one unicycle step turning 170°: the block has to turn about 85° twice
    out = refine(unicycle([0.0, 34.0, 0.0], dt=5.0), MAPS,
                 RefineConfig(min_turn_deg=1.0))
    tip = [w for w in out.waypoints if w.gait == "tip"]
    assert all(abs(w.param) <= 120.0 for w in tip)
    total = sum(1 for _ in tip)
    assert total >= 12
    huge = refine(unicycle([0.0, -4.0, 0.0]), MAPS)  # still six cycles for a small turn
    assert sum(w.gait == "tip" for w in huge.waypoints) <= 12


def test_closing_turn_lands_on_g_k_with_turn_drift():
    drift = linear_maps(tip_x=5.3)  # the paper's Gazebo Φ^TiP_x
    traj = unicycle([0.0] * 3 + [4.0] * 3 + [0.0] * 3)
    out = refine(traj, drift)
    (j, k), = out.sharp_runs
    tip = [w for w in out.waypoints if w.gait == "tip"]
    closing_end = tip[-1]
    assert (closing_end.x_mm, closing_end.y_mm) == pytest.approx(
        (traj.poses[k][0], traj.poses[k][1]), abs=2.0)
    # the opening turn moves the body by about 5.3 mm/s × 30 s
    opening_end = tip[5]
    moved = math.hypot(opening_end.x_mm - traj.poses[j][0], opening_end.y_mm - traj.poses[j][1])
    assert 0.9 * 5.3 * 30 < moved <= 5.3 * 30 + 1e-6


def mpc() -> UnicycleMPC:
    return UnicycleMPC(5.0, 36 * 0.9, 36 * 1.1, -4.58, 4.58)


def test_mpc_straight_line_known_answer():
    ref = np.stack([np.arange(20) * 180.0, np.zeros(20), np.zeros(20)], 1)
    tr = mpc().compute_trajectory((0.0, 0.0, 0.0), ref)
    assert tr.inputs[:, 0] == pytest.approx(36.0, abs=0.05)
    assert np.abs(tr.inputs[:, 1]).max() < 1e-3
    assert np.abs(tr.poses[:, :2] - ref[:, :2]).max() < 1.0


def test_mpc_circle_known_answer():
    r = 1500.0
    w = 36.0 / r  # rad/s: ω = v/R
    ang = w * 5.0 * np.arange(25)
    ref = np.stack([r * np.sin(ang), r * (1 - np.cos(ang)), np.degrees(ang)], 1)
    tr = mpc().compute_trajectory((0.0, 0.0, 0.0), ref)
    assert np.median(tr.inputs[:, 1]) == pytest.approx(math.degrees(w), rel=0.02)
    assert np.abs(tr.poses[:, :2] - ref[:, :2]).max() < 10.0
    # bounds hold
    assert np.all(tr.inputs[:, 0] >= 36 * 0.9 - 1e-6) and np.all(tr.inputs[:, 0] <= 36 * 1.1 + 1e-6)


def test_mpc_respects_turn_rate_bound():
    # a reference turning 90° in one step: ω must saturate at ω^TiP_max, not exceed it
    ref = np.array([[0, 0, 0], [180, 0, 0], [180, 180, 90], [180, 360, 90]], float)
    tr = mpc().compute_trajectory((0.0, 0.0, 0.0), ref)
    assert np.abs(tr.inputs[:, 1]).max() <= 4.58 + 1e-6


def test_mpc_obstacle_term_keeps_the_body_off_a_pillar():
    """A straight reference through a pillar: with the clearance field the trajectory goes
    round it (every body point keeps the field's clearance, less a small slack)."""
    from planner.mpc import ObstaclePoints

    res = 25.0
    h, w = 160, 400  # 4 m × 10 m
    blocked = np.zeros((h, w), bool)
    blocked[76:84, 196:204] = True  # 200 mm pillar at (5000, 2000)
    # 40 mm off the pillar's centre line: exactly on it, the soft term's gradient is zero (a
    # saddle) — one reason the final collision check, not this term, is the guarantee
    ref = np.stack([1000 + np.arange(45) * 180.0, np.full(45, 2040.0), np.zeros(45)], 1)
    field = ObstaclePoints.near_reference(blocked, res, (0.0, 0.0), ref, needed_mm=150.0)
    plain = mpc().compute_trajectory((1000.0, 2040.0, 0.0), ref)
    aware = mpc().compute_trajectory((1000.0, 2040.0, 0.0), ref, clearance=field)
    def min_gap(tr):
        p = tr.poses
        gaps = []
        for s in np.linspace(-400, 400, 33):
            x = p[:, 0] + s * np.cos(np.radians(p[:, 2]))
            y = p[:, 1] + s * np.sin(np.radians(p[:, 2]))
            gaps.append(np.hypot(np.maximum(np.abs(x - 5000) - 100, 0),
                                 np.maximum(np.abs(y - 2000) - 100, 0)))
        return float(np.min(gaps))
    assert min_gap(plain) == 0.0          # the paper's MPC runs straight through
    assert min_gap(aware) > 100.0         # the soft term moves it round the pillar


def test_a_reference_the_unicycle_cannot_match_ends_short_not_past():
    """274 mm at 108.7 mm an interval within ±10 %: 3 intervals would need 91 mm (under the
    least the unicycle covers, 97.8 mm: it would run 20 mm past the path's end), 2 need
    137 mm (over the most: it ends 35 mm short). The reference takes 2; a path that fits keeps
    the nearest count."""
    from planner.mpc import resample_path

    pts = np.array([[0.0, 0.0], [274.0, 0.0]])
    assert len(resample_path(pts, 108.7)) - 1 == 3  # without a floor: the nearest count
    assert len(resample_path(pts, 108.7, 0.9 * 108.7)) - 1 == 2
    fits = np.array([[0.0, 0.0], [1000.0, 0.0]])  # 9.2 intervals: 9 of 111 mm fit
    assert len(resample_path(fits, 108.7, 0.9 * 108.7)) - 1 == 9


def drifting_maps(c0: float = 1.0, c2: float = 1e-4, k: float = 0.03) -> GaitMaps:
    """Turn-in-Place turning k·Ā deg/s and drifting head first c0 + c2·Ā² mm/s: the least
    drift per degree, (c0 + c2·Ā²)/(k·Ā), is at Ā = √(c0/c2)."""
    a = np.linspace(-120.0, 120.0, 25)
    tip = ControlToActionMap.from_points(
        Gait.TIP, a, np.stack([c0 + c2 * a * a, 0 * a, k * a], 1), "drifting (tests)")
    return GaitMaps(tip, linear_maps().rectilinear)


def test_least_drift_rate_known_answer():
    # Ā = √(1/1e-4) = 100 mm: 3 deg/s
    assert least_drift_rate(drifting_maps().tip) == pytest.approx(0.03 * 100.0, rel=0.01)
    # a drift that does not grow with Ā: the least per degree at the fastest turn, the limit
    assert least_drift_rate(linear_maps().tip) == pytest.approx(0.0382 * 120.0)


def test_turns_at_least_drift_take_more_cycles_and_drift_less():
    maps = drifting_maps(c2=4e-4)  # least drift per degree at Ā = 50 mm: 1.5 deg/s
    fast, slow = RefineConfig(), RefineConfig(least_drift=True)
    a_fast, p_fast = tip_poses(0.0, 0.0, 0.0, 150.0, maps, fast)
    a_slow, p_slow = tip_poses(0.0, 0.0, 0.0, 150.0, maps, slow)
    assert p_fast[-1][2] == pytest.approx(150.0) and p_slow[-1][2] == pytest.approx(150.0)
    assert abs(a_slow) <= 50.0 + 1e-6 < abs(a_fast)
    assert len(p_slow) == math.ceil(150.0 / (1.5 * 5.0) - 1e-9)  # 20 cycles of 5 s
    assert math.hypot(*p_slow[-1][:2]) < math.hypot(*p_fast[-1][:2])


def test_a_line_shorter_than_the_turns_drift_is_not_turned_away_from():
    """When the opening turn's drift carries the body past a target close by, the line from
    there points back; the block turns to face the target as seen from where it starts, not
    the other way round."""
    maps = drifting_maps(c0=8.0, c2=0.0)  # 8 mm/s head first: 300 mm over a 90° turn
    start = Waypoint(0.0, 0.0, 0.0, 90.0, Gait.RECTILINEAR, 0.0)
    out = tip_rl_tip(start, 80.0, 0.0, None, maps, RefineConfig())  # 80 mm to the right
    turn = [w for w in out if w.gait == Gait.TIP]
    assert turn[-1].theta_deg == pytest.approx(0.0, abs=1e-6)  # −90°: facing it
