"""The tracking law on known answers: pose error, feedback with feed-forward through the maps,
the forward-error hold, saturation."""

from __future__ import annotations

import pytest

from gaits.maps import linear_maps
from planner.plan import Plan, Waypoint
from planner.tracker import TrackerGains, pose_error, track

MAPS = linear_maps(tip_x=0.0)
G = TrackerGains(k_theta_rl=0.2, k_y_rl=0.016, k_theta_tip=0.2, forward_error_mm=20.0)


def plan(*wps: Waypoint) -> Plan:
    return Plan("snake1", "2026-01-01T00:00:00+00:00", "m", tuple(wps))


def test_pose_error_is_waypoint_in_robot_frame():
    # robot at (100, 0) facing +y; waypoint at (100, 50) facing +x: 50 ahead, heading −90°
    assert pose_error((100, 0, 90), 100, 50, 0) == pytest.approx((50, 0, -90))
    # waypoint to the robot's left
    assert pose_error((0, 0, 0), 10, 30, 10) == pytest.approx((10, 30, 10))
    # heading error wraps
    assert pose_error((0, 0, 170), 0, 0, -170)[2] == pytest.approx(20)


def test_rl_feedback_with_feed_forward():
    p = plan(Waypoint(0, 0, 0, 0, "rectilinear", 0.0),
             Waypoint(5, 180, 0, 2.0, "rectilinear", 5e-4))
    cmd = track(p, 1, (0.0, -10.0, 0.0), 0.0, MAPS, G)
    assert cmd.index == 1 and cmd.gait == "rectilinear"
    w_fb = 0.2 * 2.0 + 0.016 * 10.0
    assert cmd.omega_fb_deg_s == pytest.approx(w_fb)
    # κ = (Φ^RL_ω)⁻¹(Φ^RL_ω(κ_i) + ω_fb)
    assert cmd.param == pytest.approx((-1696.7 * 5e-4 + w_fb) / -1696.7)


def test_tip_feedback_and_saturation():
    p = plan(Waypoint(0, 0, 0, 0, "rectilinear", 0.0), Waypoint(5, 0, 0, 20, "tip", 30.0))
    cmd = track(p, 1, (0.0, 0.0, 10.0), 0.0, MAPS, G)
    assert cmd.gait == "tip"
    assert cmd.param == pytest.approx((0.0382 * 30 + 0.2 * 10) / 0.0382)
    cmd = track(p, 1, (0.0, 0.0, -100.0), 0.0, MAPS, G)  # big error: saturates at the limit
    assert cmd.param == 120.0


def test_forward_error_holds_the_waypoint():
    p = plan(Waypoint(0, 0, 0, 0, "rectilinear", 0.0), Waypoint(2.5, 90, 0, 0, "rectilinear", 0.0),
             Waypoint(5, 180, 0, 0, "rectilinear", 0.0), Waypoint(10, 180, 0, 30, "tip", 20.0))
    # on time but 60 mm behind waypoint 1 (> d̄_err = 20 mm): held
    assert track(p, 1, (30.0, 0.0, 0.0), 2.6, MAPS, G).index == 1
    # 10 mm behind: moves on
    assert track(p, 1, (80.0, 0.0, 0.0), 2.6, MAPS, G).index == 2
    # before its time and not yet passed: stays
    assert track(p, 1, (50.0, 0.0, 0.0), 1.0, MAPS, G).index == 1
    # a passed crawl waypoint is left at once, even early
    assert track(p, 1, (95.0, 0.0, 0.0), 1.0, MAPS, G).index == 2
    # a Turn-in-Place waypoint is left on time whatever the position error (TiP cannot close it)
    assert track(p, 3, (150.0, 40.0, 30.0), 10.0, MAPS, G).index == 3


def test_done_at_the_last_waypoint():
    p = plan(Waypoint(0, 0, 0, 0, "rectilinear", 0.0), Waypoint(5, 180, 0, 0, "rectilinear", 0.0))
    assert not track(p, 1, (100.0, 0.0, 0.0), 5.0, MAPS, G).done
    assert track(p, 1, (170.0, 5.0, 0.0), 5.0, MAPS, G).done
    assert track(p, 1, (200.0, 0.0, 0.0), 5.0, MAPS, G).done  # overshot: stop


def test_gains_from_configuration():
    from gaits.errors import ConfigError

    g = TrackerGains.from_mapping({"k_theta_tip": 0.3, "forward_error_mm": 30})
    assert g.k_theta_tip == 0.3 and g.forward_error_mm == 30.0
    assert g.k_y_rl == TrackerGains().k_y_rl  # missing keys keep the defaults
    with pytest.raises(ConfigError, match="k_theta_rl"):
        TrackerGains.from_mapping({"k_theta_rl": -1})
    with pytest.raises(ConfigError, match="unknown tracker setting"):
        TrackerGains.from_mapping({"kp": 1.0})


def test_a_hold_is_tracked_by_no_gait_until_its_time():
    p = plan(Waypoint(0, 0, 0, 0, "rectilinear", 0.0), Waypoint(10, 0, 0, 0, "hold", 0.0),
             Waypoint(15, 180, 0, 0, "rectilinear", 0.0))
    during = track(p, 1, (0.0, 0.0, 3.0), 5.0, MAPS, G)
    assert (during.index, during.gait, during.param, during.omega_fb_deg_s) == (1, "hold", 0, 0)
    assert not during.done
    after = track(p, 1, (0.0, 0.0, 0.0), 10.0, MAPS, G)
    assert after.index == 2 and after.gait == "rectilinear"
    last = plan(Waypoint(0, 0, 0, 0, "rectilinear", 0.0), Waypoint(10, 0, 0, 0, "hold", 0.0))
    assert not track(last, 1, (0.0, 0.0, 0.0), 9.0, MAPS, G).done
    assert track(last, 1, (0.0, 0.0, 0.0), 10.0, MAPS, G).done
