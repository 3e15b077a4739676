"""CAN servo bus, step 1: bring up 12 simulated CiA 402 drives and move the joints.

Everything runs in this process on python-can's ``virtual`` bus; swap the CanBusConfig for
``CanBusConfig("socketcan", "can0")`` and the same master drives the robot.
"""

import time

import numpy as np

from drivers.canbus import CanBusConfig, open_bus
from drivers.cia402_master import Cia402Master
from sim.drives import SimDriveSet
from snakectl.config import REPO_ROOT, load_robot

robot = load_robot()
eds = REPO_ROOT / "config" / "snake_servo.eds"
bus = CanBusConfig("virtual", "example01")

with SimDriveSet(open_bus(bus), robot, eds).start().run() as drives, \
        Cia402Master(open_bus(bus), robot, eds) as master:
    master.bring_up()  # NMT reset, boot-ups, SDO configuration, NMT start
    state = master.enable_and_wait()
    print("after enable:", state.master_state.value,
          " ".join(f"{sw:04X}" for sw in state.statuswords))

    # the control loop: read(t), compute, write(t, targets) — time is an argument
    period = master.config.period_s
    t0 = time.monotonic()
    target = np.where(robot.is_yaw, 0.3, -0.2)  # rad
    for k in range(100):  # 1 s at 100 Hz
        t = time.monotonic()
        state = master.read(t)
        master.write(t, target * min(1.0, k / 50))  # ramp in over 0.5 s
        time.sleep(max(0.0, t0 + (k + 1) * period - time.monotonic()))

    print("targets (rad):  ", np.round(target, 3))
    print("master reads:   ", np.round(state.positions_rad, 3))
    print("drives reached: ", np.round(drives.positions_rad(), 3))
    master.shutdown()
    print("after shutdown:", master.state.value)
