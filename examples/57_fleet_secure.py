"""Example 57 — the fleet's secure profile: `snakectl security init DIR --fleet --robots
alpha,beta`, the router on its `router.json5`, and each identity its part.

The router session (the one `snakectl router --config DIR/router.json5` opens) holds the
rules; two stand-in daemons, `alpha` and `beta`, join it on their own certificates'
files, each serving `cmd` on its own keys with its liveliness token. The monitor lists both
(`snakectl status --all`) and its command goes unanswered; the operator commands both.
"""

import tempfile
from pathlib import Path

from drivers.loopback import free_endpoint
from drivers.messages import Command, CommandReply, decode, encode
from drivers.zenoh_bus import declare_alive, serve
from drivers.zenoh_config import ZenohConfig, keys, open_router, open_session, router_config
from snakectl.cli import main

folder = Path(tempfile.mkdtemp()) / "fleet"
assert main(["security", "init", str(folder), "--fleet", "--robots", "alpha,beta",
             "--endpoint", free_endpoint("tls")]) == 0
router = open_router(router_config(folder / "router.json5"))
heard = {"alpha": [], "beta": []}
daemons = []
for name in heard:
    s = open_session(ZenohConfig.from_file(folder / f"daemon-{name}.json5", robot=name))

    def on_cmd(payload: bytes, name: str = name) -> bytes:
        heard[name].append(decode(payload, Command).cmd)
        return encode(CommandReply(ok=True, state=name))

    daemons.append((s, declare_alive(s, name), serve(s, keys(name).cmd, on_cmd)))

for role, argv in (("monitor", ["status", "--all"]),
                   ("monitor", ["cmd", "estop", "--robot", "alpha"]),
                   ("operator", ["cmd", "pause", "--robot", "alpha"]),
                   ("operator", ["cmd", "pause", "--robot", "beta"])):
    config = folder / f"{role}.json5"
    print(f"$ snakectl {' '.join(argv)} --zenoh-config {config}")
    print(f"  exit code {main([*argv, '--zenoh-config', str(config), '--timeout', '2'])}")
assert heard == {"alpha": ["pause"], "beta": ["pause"]}  # the monitor's estop reached nobody
for s, token, srv in daemons:
    srv.close()
    token.undeclare()
    s.close()
router.close()
