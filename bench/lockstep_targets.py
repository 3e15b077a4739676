"""The joint targets of a lockstep run, saved or compared with a saved run (JSON).

A check for changes to the control cycle's hot path that must not change what it commands:
run it once on the code before (``--save FILE``), once after (``--compare FILE``); it prints
the largest difference of the targets sent to the drives (rad) and of the targets the gait
engine asked for. The run: the daemon and the simulated robot in lockstep (the articulated
body, 200 Hz, the CAN ``lockstep`` bus), ``start``, a direct Turn-in-Place gait from rest,
a Rectilinear gait (the engine blends to it at a cycle boundary), ``stop``; the operator is
renewed every 0.2 s of simulated time. The same run is the same twice, bit for bit, as long
as each command's reply reaches the rig within 2 ms of wall time (``LockstepRig.ask`` steps
one more cycle otherwise, and the run shifts by a cycle: under a profiler it does).

Run: ``.venv/bin/python bench/lockstep_targets.py --save /tmp/before.npz`` and, after the
change, ``.venv/bin/python bench/lockstep_targets.py --compare /tmp/before.npz``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]

import numpy as np  # noqa: E402

from firmware_host.lifecycle import LifecycleState  # noqa: E402
from gaits.table_store import tables_for  # noqa: E402
from sim.assembly import SimRobotConfig, WorldSettings  # noqa: E402
from sim.world import World  # noqa: E402
from snakectl.config import REPO_ROOT, load_robot  # noqa: E402
from snakectl.lockstep import LockstepRig, RigSettings, rig_daemon_config  # noqa: E402
from snakectl.mapfiles import load_gait_maps  # noqa: E402

EDS = REPO_ROOT / "config" / "snake_servo.eds"


def run(seconds_each: float) -> tuple[np.ndarray, np.ndarray, float]:
    """The targets (cycles × 12) sent and asked for by the gait engine over the run, and
    the CPU time of the process in the cycles (s: the rig is one thread, the daemon's and
    the simulated robot's work together; the commands' round trips are left out)."""
    robot = load_robot()
    tables = tables_for(robot)
    maps = load_gait_maps()
    config = rig_daemon_config().replace(rate_hz=200.0)
    settings = RigSettings(robot=SimRobotConfig(world=WorldSettings(World.ARTICULATED)),
                           daemon=config)
    sent, asked = [], []
    cpu = 0.0
    with LockstepRig(robot, tables, maps, EDS, settings) as rig:
        rig.publish_first_pose()
        reply = rig.command("start")
        if not reply.ok:
            raise SystemExit(f"start refused: {reply}")
        for gait, param in (("tip", 0.5), ("rectilinear", 5e-4)):
            for _ in range(round(seconds_each / 0.2)):
                if not rig.command("gait", gait=gait, param=param).ok:
                    raise SystemExit(f"gait {gait} refused")
                c0 = time.process_time()
                recs = rig.run(0.2)
                cpu += time.process_time() - c0
                for rec in recs:
                    sent.append(rec.targets_rad)
                    asked.append(rec.gait_targets_rad)
        rig.command("stop")
        for rec in rig.run(1.0):
            sent.append(rec.targets_rad)
            asked.append(rec.gait_targets_rad)
        if rig.controller.state is not LifecycleState.ACTIVE:
            raise SystemExit(f"the run ended in {rig.controller.state.value}")
    return np.asarray(sent), np.asarray(asked), cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    what = ap.add_mutually_exclusive_group(required=True)
    what.add_argument("--save", help="write this run's targets to this .npz file")
    what.add_argument("--compare", help="compare this run's targets with this .npz file")
    ap.add_argument("--seconds", type=float, default=6.0, help="simulated seconds per gait")
    args = ap.parse_args()
    sent, asked, cpu = run(args.seconds)
    gait_cycles = round(2 * args.seconds * 200.0)
    out: dict[str, object] = {"cycles": int(sent.shape[0]),
                              "cpu_ms_per_gait_cycle": round(cpu / gait_cycles * 1e3, 4)}
    if args.save:
        np.savez(args.save, sent=sent, asked=asked)
        out["saved"] = args.save
    else:
        ref = np.load(args.compare)
        if ref["sent"].shape != sent.shape:
            raise SystemExit(f"{ref['sent'].shape[0]} cycles saved, {sent.shape[0]} now")
        out["sent_max_diff_rad"] = float(np.abs(ref["sent"] - sent).max())
        out["asked_max_diff_rad"] = float(np.abs(ref["asked"] - asked).max())
        out["sent_motion_rad"] = float(np.abs(np.diff(sent, axis=0)).sum())
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
