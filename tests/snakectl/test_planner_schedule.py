"""The planning service's schedule with stand-in robots on the bus.

A service with the fleet's schedule (config/fleet.toml) and a clock the test sets, two
workers, and stand-in daemons (token, description, a status with an estimate at the pose
the test gives, a plan queryable keeping what it got) on loopback. Two robots asked for
crossing routes at once: the second is uploaded a plan with a wait at its start, and the
two uploaded plans never bring the bodies within the margin (shapely link rectangles,
:mod:`tests.support.plan_checks`). A robot without a plan on a route refuses the request
that would run into it, by name. A robot that does not move is reported behind on its
request's progress key, and the plan behind it is held (its daemon is sent the rest of
its plan with a wait first).
"""

from __future__ import annotations

import json

import msgspec
import numpy as np
import pytest

from drivers import fleet_messages as fm
from drivers import messages as m
from drivers.loopback import free_endpoint
from drivers.zenoh_bus import request, subscribe
from drivers.zenoh_config import ZenohConfig, open_session
from gaits.names import Gait
from planner.plan import decode_plan
from planner.schedule import FleetSchedule
from planner.world import OccupancyGrid
from snakectl.config import load_fleet_settings
from snakectl.planner_service import PlannerService, ServiceSettings
from tests.snakectl.test_planner_service import StandIn
from tests.support import wait_until
from tests.support.plan_checks import closest_mm


def hall() -> OccupancyGrid:
    """An empty 8 m × 8 m hall (50 mm cells, walls one cell thick) centred on the origin."""
    blocked = np.zeros((160, 160), dtype=bool)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    return OccupancyGrid(blocked, 50.0, (-4000.0, -4000.0), "hall")


class Clock:
    def __init__(self, t: float) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def stand_in(ep: str, name: str, robot, maps, pose: tuple[float, float, float]) -> StandIn:
    s = StandIn((ep,), name, robot, maps)
    assert s.status.estimate is not None
    s.status = msgspec.structs.replace(s.status, estimate=msgspec.structs.replace(
        s.status.estimate, x_mm=pose[0], y_mm=pose[1], theta_deg=pose[2]))
    return s


@pytest.fixture(scope="module")
def service(robot):
    ep = free_endpoint()
    session = open_session(ZenohConfig(robot="planner", connect=(), listen=(ep,)))
    client = open_session(ZenohConfig(robot="planner", connect=(ep,), listen=()))
    clock = Clock(1000.0)
    schedule = FleetSchedule(robot, load_fleet_settings())
    svc = PlannerService(session, {"hall": hall()}, clock=clock, schedule=schedule,
                         settings=ServiceSettings(workers=2, max_active=8,
                                                  watch_period_s=3600.0)).open()
    try:
        yield svc, client, clock, ep
    finally:
        svc.close()
        client.close()
        session.close()


def ask(client, body: dict) -> fm.PlanAnswer:
    return m.decode(request(client, fm.PLANNER_REQUEST, json.dumps(body).encode(), 120.0),
                    fm.PlanAnswer)


def test_crossing_requests_wait_and_a_late_robot_holds_the_one_behind(service, robot, maps):
    svc, client, clock, ep = service
    alpha = stand_in(ep, "alpha", robot, maps, (-3000.0, 0.0, 0.0))
    beta = stand_in(ep, "beta", robot, maps, (0.0, -3000.0, 90.0))
    try:
        wait_until(lambda: {"alpha", "beta"} <= set(svc.alive_robots), 10.0, "the tokens")
        a = ask(client, {"request_id": "alpha-1", "robot": "alpha",
                         "goal": {"x_mm": 3000.0, "y_mm": 0.0}})
        assert a.accepted, a.reasons
        b = ask(client, {"request_id": "beta-1", "robot": "beta",
                         "goal": {"x_mm": 0.0, "y_mm": 3000.0}})
        assert b.accepted, b.reasons
        assert not a.wait_s and b.wait_s and b.wait_s > 0
        pa, pb = decode_plan(alpha.uploads[-1]), decode_plan(beta.uploads[-1])
        assert Gait.HOLD not in [w.gait for w in pa.waypoints]
        assert pb.waypoints[1].gait == Gait.HOLD
        assert pb.waypoints[1].t_s - pb.waypoints[0].t_s == pytest.approx(b.wait_s)
        need = svc.schedule.settings.margin_mm + 2 * svc.schedule.settings.tracking_error_mm
        # both issued at the service's 1000 s
        assert closest_mm(robot, (pa, 1000.0), (pb, 1000.0)) >= need
        # alpha does not move: at 1060 s it is 60 s behind, reported; beta is held for it
        seen: list[fm.BehindReport] = []
        sub = subscribe(client, fm.behind_key("alpha-1"), fm.BehindReport, seen.append)
        try:
            clock.t = 1060.0
            reports = svc.check_progress()
            wait_until(lambda: seen, 10.0, "the report on alpha-1's progress key")
        finally:
            sub.close()
        assert [r.robot for r in reports] == ["alpha"]
        r = seen[0]
        assert r.request_id == "alpha-1" and r.lag_s == pytest.approx(60.0, abs=0.5)
        assert r.distance_mm > r.allowance_mm and r.pose == (-3000.0, 0.0, 0.0)
        assert r.held == ("beta",) and len(beta.uploads) == 2
        held = decode_plan(beta.uploads[-1])
        assert held.waypoints[1].gait == Gait.HOLD
    finally:
        alpha.close()
        beta.close()
        svc.schedule.remove("alpha")
        svc.schedule.remove("beta")


def test_a_robot_without_a_plan_on_the_route_refuses_it_by_name(service, robot, maps):
    svc, client, _clock, ep = service
    delta = stand_in(ep, "delta", robot, maps, (-3000.0, 3000.0, 0.0))
    gamma = stand_in(ep, "gamma", robot, maps, (0.0, 3000.0, 90.0))  # idle, on the way
    try:
        wait_until(lambda: {"delta", "gamma"} <= set(svc.alive_robots), 10.0, "the tokens")
        a = ask(client, {"robot": "delta", "goal": {"x_mm": 3000.0, "y_mm": 3000.0}})
        assert not a.accepted and delta.uploads == []
        assert [(p.field, p.value) for p in a.reasons] == [("plan", "gamma")]
        assert "route round" in a.reasons[0].problem
    finally:
        delta.close()
        gamma.close()
        svc.schedule.remove("delta")
        svc.schedule.remove("gamma")
