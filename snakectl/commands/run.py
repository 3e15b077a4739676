"""``snakectl run --config FILE.toml``: start the onboard controller daemon.

Order of start-up: robot description and configuration (refused whole if a key is wrong),
control-to-action maps, joint tables (a few seconds), the CAN bus and the drives' bring-up
(boot-up of all 12 nodes, or an error naming the missing ones), the Zenoh session, the log.
The daemon then cycles at its rate in state *inactive* until ``snakectl cmd start``
(or ``auto_start``). SIGTERM or SIGINT stop the loop; the drives are shut down in order,
the bus is closed and the MCAP log is finalised. A one-line JSON summary ends the run.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run", help="run the onboard controller daemon (CAN drives, Zenoh, MCAP log)",
        description="Start the onboard controller daemon: bring up the CAN drives, join the "
        "Zenoh bus, log to MCAP, cycle in state 'inactive' until 'snakectl cmd start'. "
        "config/daemon.toml lists every setting; firmware_host/config.py the rules.")
    p.add_argument("--config", required=True, metavar="FILE.toml",
                   help="daemon configuration (tables [daemon], [can], [bus])")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop after S seconds of running (default: the file's duration_s, "
                   "else until SIGTERM)")
    p.add_argument("--record", metavar="FILE.mcap", help="MCAP log (overrides daemon.record)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import signal
    import time

    from drivers.canbus import CanBusConfig, open_bus
    from drivers.cia402_master import Cia402Master, MasterConfig
    from drivers.recorder import Recorder, RecorderThread
    from drivers.zenoh_bus import ZenohConfig, open_session
    from firmware_host.config import daemon_config
    from firmware_host.controller import Controller, ControllerConfig
    from firmware_host.daemon import Daemon
    from firmware_host.hardware import CanHardware
    from firmware_host.loop import WallLoop, apply_realtime
    from gaits.errors import ConfigError
    from gaits.table import table_for
    from snakectl.config import REPO_ROOT, load_robot
    from snakectl.mapfiles import load_gait_maps

    path = Path(args.config)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError("--config", str(path), f"cannot be read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError("--config", str(path), f"not valid TOML ({exc})") from None
    cfg = daemon_config(data, path.parent, REPO_ROOT, source=str(path))
    robot = load_robot(args.robot)
    rate = cfg.rate_hz or robot.control_rate_hz
    maps = load_gait_maps(cfg.maps)

    def say(msg: str) -> None:
        print(f"snakectl run: {msg}", file=sys.stderr, flush=True)

    say(f"robot {robot.name}, {rate:g} Hz; building joint tables")
    tables = {g: table_for(g, robot) for g in ("tip", "rectilinear")}
    can_cfg = CanBusConfig(cfg.can_interface, cfg.can_channel, cfg.can_bitrate)
    say(f"CAN {can_cfg.interface} {can_cfg.channel}: bringing up {robot.joint_count} drives")
    master = Cia402Master(open_bus(can_cfg), robot, cfg.eds,
                          MasterConfig(rate_hz=rate, heartbeat_timeout_s=cfg.heartbeat_timeout_s,
                                       boot_timeout_s=cfg.boot_timeout_s,
                                       drive_consumer_timeout_s=cfg.drive_consumer_timeout_s,
                                       heartbeat_period_s=cfg.heartbeat_period_s))
    session = None
    recorder = None
    daemon = None
    end_state = "unconfigured"
    loop = WallLoop(rate)
    try:
        master.bring_up()
        session = open_session(ZenohConfig.from_table(cfg.bus, robot=robot.name,
                                                    source=str(path)))
        record = Path(args.record) if args.record else cfg.record
        if record is not None:
            record.parent.mkdir(parents=True, exist_ok=True)
            recorder = RecorderThread(Recorder(record, metadata={"robot": robot.name}))
        controller = Controller(robot, CanHardware(master), tables, maps,
                                ControllerConfig(rate_hz=rate, pose_timeout_s=cfg.pose_timeout_s,
                                                 blend_s=cfg.blend_s),
                                on_event=lambda t, msg: say(f"[{t:.2f}] {msg}"))
        daemon = Daemon(controller, session, recorder, time.monotonic, loop.stats.summary).open()
        controller.configure(time.monotonic())
        if cfg.auto_start:
            controller.command("start", time.monotonic())
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: loop.stop.set())
        if cfg.realtime:
            rt = apply_realtime(cpu=cfg.cpu)
            for note in rt.notes:
                say(note)
        say(f"running: zenoh {ZenohConfig.from_table(cfg.bus, robot=robot.name).describe()}"
            + (f", log {record}" if record else ""))
        duration = args.duration if args.duration is not None else cfg.duration_s
        loop.run(daemon.step, duration_s=duration)
    finally:
        if daemon is not None:
            end_state = daemon.controller.state.value
            daemon.controller.shutdown(time.monotonic())
            daemon.close()
        try:
            master.shutdown()
        except Exception as exc:  # the bus may be gone; the log must still be closed
            say(f"orderly shutdown of the drives failed: {exc}")
        master.close()
        if session is not None:
            session.close()
        if recorder is not None:
            recorder.close()
    summary = {"cycles": loop.stats.cycles, **loop.stats.summary(),
               "state": end_state,  # when the loop stopped, before the orderly shutdown
               "faults": daemon.controller.faults if daemon else [],
               "rejected_plans": daemon.controller.rejected_plans if daemon else 0}
    print(json.dumps(summary))
    return 0
