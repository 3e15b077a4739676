"""Example 60 — the onboard daemon in one process: 12 simulated drives on a virtual CAN bus,
the daemon on Zenoh (loopback), a direct gait command, 3 s of motion at 100 Hz.

The same Controller and Daemon run on the robot with ``CanHardware`` over ``socketcan``
``can0``; only the bus setting changes. Coarse joint tables keep the example quick.
"""

import socket
import time

import numpy as np

from drivers import messages as m
from drivers.canbus import CanBusConfig, open_bus
from drivers.cia402_master import Cia402Master
from drivers.zenoh_bus import ZenohConfig, keys, open_session, request
from firmware_host.controller import Controller
from firmware_host.daemon import Daemon
from firmware_host.hardware import CanHardware
from firmware_host.loop import WallLoop
from gaits.registry import get_gait
from gaits.table import build_table
from sim.drives import SimDriveSet
from snakectl.config import REPO_ROOT, load_robot
from snakectl.mapfiles import load_gait_maps

robot = load_robot()
eds = REPO_ROOT / "config" / "snake_servo.eds"
tables = {g: build_table(get_gait(g), robot, param_step=get_gait(g).limit / 2, phases=40)
          for g in ("tip", "rectilinear")}
with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    endpoint = f"tcp/127.0.0.1:{s.getsockname()[1]}"

can_cfg = CanBusConfig("virtual", "example60")
with SimDriveSet(open_bus(can_cfg), robot, eds).start().run() as drives, \
        Cia402Master(open_bus(can_cfg), robot, eds) as master:
    master.bring_up()
    controller = Controller(robot, CanHardware(master), tables, load_gait_maps())
    session = open_session(ZenohConfig(robot=robot.name, listen=(endpoint,)))
    client = open_session(ZenohConfig(robot=robot.name, connect=(endpoint,), listen=()))
    loop = WallLoop(100.0)
    daemon = Daemon(controller, session, None, time.monotonic, loop.stats.summary).open()
    controller.configure(time.monotonic())

    def ask(**cmd):  # what `snakectl cmd ...` sends
        reply = request(client, keys(robot.name).cmd, m.encode(m.Command(**cmd)), 3.0)
        return m.decode(reply, m.CommandReply)

    print("start:", ask(cmd="start"))
    print("gait: ", ask(cmd="gait", gait="rectilinear", param=5e-4))
    stats = loop.run(daemon.step, duration_s=3.0)
    print("state:", controller.state.value, " joints reached (rad):",
          np.round(drives.positions_rad(), 2))
    s = stats.summary()
    print(f"loop: {s['cycles']} cycles, overruns {s['overruns']}, compute median "
          f"{s['compute_ms_median']:.2f} ms, jitter p99 {s['jitter_ms_p99']:.2f} ms")
    daemon.close()
    master.shutdown()
    client.close()
    session.close()
