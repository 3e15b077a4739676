"""Example 56 — two robots under one Zenoh router: `snakectl status --all` and a command for
one of them.

A router session (the one `snakectl router` opens, from config/zenoh/router.json5, here on a
free loopback port) and two stand-in daemons, `alpha` and `beta`, each a client of it with
its liveliness token, a status publisher and a `cmd` queryable on its own keys. The command
line lists both through the router, then starts `alpha`: only `alpha` hears it.
"""

import threading

from drivers.loopback import free_endpoint
from drivers.messages import Command, CommandReply, LoopStats, Status, decode, encode
from drivers.zenoh_bus import declare_alive, declare_publisher, serve
from drivers.zenoh_config import ZenohConfig, keys, open_router, open_session, router_config
from snakectl.cli import main
from snakectl.config import REPO_ROOT

endpoint = free_endpoint()
router = open_router(router_config(REPO_ROOT / "config" / "zenoh" / "router.json5",
                                   (endpoint,)))
LOOP = LoopStats(period_ms_mean=10.0, period_ms_max=10.2, compute_ms_p99=0.5, overruns=0,
                 cycles=0)
state = {"alpha": "inactive", "beta": "inactive"}
stop = threading.Event()
daemons = []
for name in state:
    s = open_session(ZenohConfig(robot=name, mode="client", connect=(endpoint,), listen=()))
    daemons.append((s, declare_alive(s, name)))

    def on_cmd(payload: bytes, name: str = name) -> bytes:
        if decode(payload, Command).cmd == "start":
            state[name] = "active"
        return encode(CommandReply(ok=True, state=state[name]))

    serve(s, keys(name).cmd, on_cmd)
    pub = declare_publisher(s, keys(name).status, Status)

    def publish(pub=pub, name: str = name) -> None:  # 10 Hz, as the daemon does
        t = 0.0
        while not stop.wait(0.1):
            t += 0.1
            pub.put(Status(t_s=t, state=state[name], loop=LOOP))

    threading.Thread(target=publish, daemon=True).start()

for argv in (["status", "--all"], ["cmd", "start", "--robot", "alpha"], ["status", "--all"]):
    print("$ snakectl", " ".join(argv), "--connect", endpoint)
    print(f"  exit code {main([*argv, '--connect', endpoint, '--timeout', '3'])}")
assert state == {"alpha": "active", "beta": "inactive"}  # beta never heard it
stop.set()
for s, token in daemons:
    token.undeclare()
    s.close()
router.close()
