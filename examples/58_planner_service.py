"""Example 56 — the planning service plans for a robot it finds on the bus.

A stand-in daemon in this process declares robot ``demo`` as a daemon does: its ``alive``
token, its description and maps on ``snake/demo/description``, a status with its pose
estimate, and a plan queryable that accepts. The planning service (one worker process)
plans a 1.2 m crawl in a 4 × 2 m room for it; ``snakectl planner request`` prints the
progress and the answer; a request for a goal outside the room is refused, naming it.
"""

import threading

import numpy as np

from drivers import fleet_messages as fm
from drivers import messages as m
from drivers.loopback import free_endpoint
from drivers.zenoh_bus import declare_publisher, serve
from drivers.zenoh_config import ZenohConfig, keys, open_session
from gaits.robot import robot_to_mapping
from planner.world import OccupancyGrid
from snakectl.cli import main as snakectl
from snakectl.config import REPO_ROOT, load_robot
from snakectl.mapfiles import load_gait_maps
from snakectl.planner_service import PlannerService, ServiceSettings


def stand_in_daemon(session, name: str) -> tuple[threading.Event, object]:
    """The keys a daemon serves for the planning service; returns the status pump's stop
    and the liveliness token (undeclared when it is dropped: keep it)."""
    robot = load_robot()
    maps = load_gait_maps(REPO_ROOT / "maps" / "articulated.json")
    token = session.liveliness().declare_token(keys(name).alive)
    blob = m.encode(fm.RobotDescription(
        robot=name, description=robot_to_mapping(robot) | {"name": name},
        maps=maps.to_mapping(), plan_max_bytes=2_000_000, plan_max_waypoints=20_000))
    serve(session, keys(name).description, lambda _payload: blob)
    serve(session, keys(name).plan, lambda plan: m.encode(
        m.PlanReply(accepted=True, plan_id="1", waypoints=plan.count(b'"t_s"'))))
    estimate = m.Estimate(t_s=0.0, x_mm=0.0, y_mm=0.0, theta_deg=0.0, gyro_bias_deg_s=0.0,
                          cov=(4.0, 0, 0, 0, 4.0, 0, 0, 0, 1e-4), ellipse_semi_major_mm=4,
                          ellipse_semi_minor_mm=4, ellipse_angle_deg=0, position_2sigma_mm=4,
                          heading_2sigma_deg=1)
    status = m.Status(t_s=0.0, state="inactive", estimate=estimate, loop=m.LoopStats(
        period_ms_mean=10, period_ms_max=10, compute_ms_p99=1, overruns=0, cycles=1))
    pub = declare_publisher(session, keys(name).status, m.Status)
    stop = threading.Event()

    def pump() -> None:  # 10 Hz, as the daemon publishes
        while not stop.wait(0.1):
            pub.put(status)

    threading.Thread(target=pump, daemon=True).start()
    return stop, token


def main() -> None:
    endpoint = free_endpoint()
    daemon = open_session(ZenohConfig(robot="demo", listen=(endpoint,)))
    stop, _token = stand_in_daemon(daemon, "demo")
    blocked = np.zeros((40, 80), dtype=bool)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    room = OccupancyGrid(blocked, 50.0, (-1500.0, -1000.0), "room")
    service = open_session(ZenohConfig(robot="planner", connect=(endpoint,), listen=()))
    with PlannerService(service, {"room": room}, settings=ServiceSettings(workers=1)):
        opts = ["--robot", "demo", "--connect", endpoint, "--timeout", "60"]
        for goal in (["1200", "0"], ["5000", "0"]):
            code = snakectl(["planner", "request", *opts, "--goal", *goal])
            print(f"exit code {code}")
    stop.set()
    service.close()
    daemon.close()


if __name__ == "__main__":  # the workers are spawned: they import this file without running it
    main()
