"""The secure profile of a fleet (``snakectl security init DIR --fleet --robots a,b``): one
certificate authority, a certificate per identity, the router's configuration holding every
access rule, and each identity's client configuration.

In the one-robot star (:mod:`snakectl.security`) every client meets only the daemon, and the
daemon enforces the rules. In a fleet everything connects to one router
(``snakectl router``), so the rules live there, keyed by the common name of each client's
certificate:

- ``daemon-<robot>`` (CN ``snakectl-daemon-<robot>``): serves ``plan``, ``cmd`` and
  ``description`` and publishes ``status``, ``joints`` and its ``alive`` token under its
  own ``snake/<robot>/...`` only; it hears queries and poses on those keys only.
- ``pose-<robot>`` (CN ``snakectl-pose-<robot>``): publishes ``snake/<robot>/pose`` only.
  One per robot, not one per site: a pose source is per robot here (``snakectl sim robot``
  carries one robot's drives; a motion-capture bridge runs one stream per body), and a
  leaked pose key then misleads one robot, not the fleet.
- ``planner`` (CN ``snakectl-planner``): queries every robot's ``plan`` and
  ``description``, reads every ``status`` and ``alive`` token, and serves
  ``snake/planner/**`` (requests, cancels, progress).
- ``operator`` (CN ``snakectl-operator``): queries every robot's ``cmd``, ``plan`` and
  ``description``, reads all, and asks the planning service.
- ``monitor`` (CN ``snakectl-monitor``): reads every ``status``, ``joints``, ``pose``,
  ``alive`` token and the service's progress; sends no query and publishes nothing.
- ``router`` (CN ``snakectl-router``): the only certificate good for a TLS server.

Everything else is denied (``default_permission: deny``), both what a client sends the
router (ingress) and what the router passes on to it (egress). Each client's own file
carries the same rules seen from its side (its egress is the router's ingress), with the
router's certificate as the only subject: a client only sends what its identity may, and a
process that listens where a client connects without the router's certificate is not heard.

The robots are fixed when the set-up is made (a new robot: make the set-up again, or issue
its certificates with :func:`snakectl.security.issue_certificate` and add its rules); the
fleet-wide roles' rules name ``snake/*/...``, so they need no change for a new robot. A
robot may not be called ``planner``: ``snake/planner/**`` is the service's.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from gaits.errors import ConfigError
from snakectl.security import (
    CN_PREFIX,
    DEFAULT_TLS_ENDPOINT,
    issue_certificate,
    server_hosts,
    write_ca,
    write_file,
)

__all__ = [
    "FLEET_ROLES",
    "FleetSetup",
    "Identity",
    "Rule",
    "client_config",
    "fleet_identities",
    "init_fleet_security",
    "router_config",
    "rules_of",
]

#: the fleet-wide roles (one certificate each) and the per-robot ones (one per robot)
FLEET_ROLES: dict[str, str] = {
    "daemon": "a robot's daemon: serves and publishes its own snake/<robot>/** only",
    "pose": "a robot's pose source: publishes snake/<robot>/pose",
    "planner": "the planning service: every robot's plan and description, snake/planner/**",
    "operator": "commands every robot, asks the planning service, reads all",
    "monitor": "reads every status, joints, pose, alive token and progress; commands nothing",
}
PER_ROBOT = ("daemon", "pose")
ROUTER = "router"
#: keys of the planning service (drivers.fleet_messages: request, cancel, progress/<id>)
SERVICE = "snake/planner"
_READ = ("status", "joints", "pose")


@dataclass(frozen=True)
class Identity:
    """One certificate of the fleet: ``name`` is its directory and file stem
    (``daemon-alpha``), ``role`` one of :data:`FLEET_ROLES`, ``robot`` its robot for the
    per-robot roles."""

    name: str
    role: str
    robot: str | None = None

    @property
    def common_name(self) -> str:
        return CN_PREFIX + self.name


@dataclass(frozen=True)
class Rule:
    """What an identity may do, seen from the router: ``ingress`` it may send, ``egress``
    the router passes on to it; ``messages`` are zenoh's message names."""

    flow: str
    messages: tuple[str, ...]
    key_exprs: tuple[str, ...]


def fleet_identities(robots: Sequence[str]) -> tuple[Identity, ...]:
    """Every identity of a fleet of ``robots``: a daemon and a pose source per robot, then
    the planner, the operator and the monitor.

    Raises:
        ConfigError: no robot, a name twice, one that is no key chunk, or ``planner``.
    """
    from drivers.zenoh_config import check_robot_name

    if not robots:
        raise ConfigError("--robots", list(robots), "name at least one robot")
    for r in robots:
        check_robot_name(r)
        if r == "planner":
            raise ConfigError("--robots", r, "is the planning service's (snake/planner/**)")
    if len(set(robots)) != len(robots):
        raise ConfigError("--robots", list(robots), "names a robot twice")
    out = [Identity(f"{role}-{r}", role, r) for r in robots for role in PER_ROBOT]
    return (*out, *(Identity(role, role) for role in FLEET_ROLES if role not in PER_ROBOT))


def rules_of(who: Identity) -> tuple[Rule, ...]:
    """The router's rules for ``who``: what it may send (ingress) and be sent (egress)."""
    def ks(robot: str, *names: str) -> tuple[str, ...]:
        return tuple(f"snake/{robot}/{n}" for n in names)

    liveliness_reader = (Rule("ingress", ("liveliness_query", "declare_liveliness_subscriber"),
                              ks("*", "alive")),
                         Rule("egress", ("liveliness_token",), ks("*", "alive")))
    if who.role == "daemon":
        r = str(who.robot)
        served = ks(r, "plan", "cmd", "description")
        return (Rule("ingress", ("declare_queryable", "reply"), served),
                Rule("ingress", ("put",), ks(r, "status", "joints")),
                Rule("ingress", ("liveliness_token",), ks(r, "alive")),
                Rule("ingress", ("declare_subscriber",), ks(r, "pose")),
                Rule("egress", ("query",), served),
                Rule("egress", ("put",), ks(r, "pose")),
                # that someone reads its status (snake/*/status included): without the
                # subscriber's declaration a client's publisher sends nothing to the router
                Rule("egress", ("declare_subscriber",),
                     (*ks(r, "status", "joints"), *ks("*", "status", "joints"))))
    if who.role == "pose":
        r = str(who.robot)
        return (Rule("ingress", ("put",), ks(r, "pose")),
                Rule("egress", ("declare_subscriber",), (*ks(r, "pose"), *ks("*", "pose"))))
    if who.role == "planner":
        asked = ks("*", "plan", "description")
        return (Rule("ingress", ("query",), asked),
                Rule("egress", ("declare_queryable", "reply"), asked),
                Rule("ingress", ("declare_subscriber",), ks("*", "status")),
                Rule("egress", ("put",), ks("*", "status")),
                *liveliness_reader,
                Rule("ingress", ("declare_queryable", "reply"),
                     (f"{SERVICE}/request", f"{SERVICE}/cancel")),
                Rule("ingress", ("put",), (f"{SERVICE}/progress/**",)),
                Rule("egress", ("query",), (f"{SERVICE}/request", f"{SERVICE}/cancel")),
                Rule("egress", ("declare_subscriber",), (f"{SERVICE}/progress/**",)))
    if who.role == "operator":
        asked = (*ks("*", "cmd", "plan", "description"), f"{SERVICE}/request",
                 f"{SERVICE}/cancel")
        read = (*ks("*", *_READ), f"{SERVICE}/progress/**")
        return (Rule("ingress", ("query",), asked),
                Rule("egress", ("declare_queryable", "reply"), asked),
                Rule("ingress", ("declare_subscriber",), read),
                Rule("egress", ("put",), read),
                *liveliness_reader)
    if who.role == "monitor":
        read = (*ks("*", *_READ), f"{SERVICE}/progress/**")
        return (Rule("ingress", ("declare_subscriber",), read),
                Rule("egress", ("put",), read),
                *liveliness_reader)
    raise ConfigError("role", who.role, "unknown (known: " + ", ".join(FLEET_ROLES) + ")")


def _acl(pairs: Iterable[tuple[str, Sequence[str], Sequence[Rule]]]) -> dict[str, object]:
    """zenoh's ``access_control`` from (subject id, common names, rules) triples."""
    rules, subjects, policies = [], [], []
    for sid, cns, these in pairs:
        ids = []
        for i, rule in enumerate(these):
            rid = f"{sid}-{i}-{rule.flow}"
            rules.append({"id": rid, "permission": "allow", "flows": [rule.flow],
                          "messages": list(rule.messages), "key_exprs": list(rule.key_exprs)})
            ids.append(rid)
        subjects.append({"id": sid, "cert_common_names": list(cns)})
        policies.append({"id": sid, "subjects": [sid], "rules": ids})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _tls(directory: Path, name: str, side: str) -> dict[str, object]:
    d = directory.resolve()
    return {"root_ca_certificate": f"{d}/ca/ca.pem",
            f"{side}_certificate": f"{d}/{name}/cert.pem",
            f"{side}_private_key": f"{d}/{name}/key.pem",
            "enable_mtls": True, "verify_name_on_connect": True,
            "close_link_on_expiration": True}


def _render(header: str, doc: dict[str, object]) -> str:
    lines = "".join(f"// {ln}\n" if ln else "//\n" for ln in header.splitlines())
    return lines + json.dumps(doc, indent=2) + "\n"


def router_config(directory: Path, identities: Sequence[Identity], endpoint: str) -> str:
    """The router's zenoh configuration (JSON5): listening on ``endpoint`` with mutual TLS
    and holding the rules of every identity, keyed by its certificate's common name."""
    doc: dict[str, object] = {
        "mode": "router",
        "listen": {"endpoints": [endpoint]},
        "connect": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"protocols": ["tls"], "tls": _tls(directory, ROUTER, "listen")}},
        "adminspace": {"enabled": False},
        "access_control": _acl((i.name, [i.common_name], rules_of(i)) for i in identities),
    }
    return _render(
        "The fleet's Zenoh router (snakectl router --config THIS_FILE), written by\n"
        "`snakectl security init DIR --fleet`. Mutual TLS only: a client without a\n"
        "certificate of DIR/ca/ca.pem does not get past the handshake. The rules are keyed by\n"
        "the common name of each client's certificate (snakectl.fleet_security says what\n"
        "each may do); what no rule allows is denied, sent (ingress) or passed on (egress).",
        doc)


def client_config(directory: Path, who: Identity, connect: str) -> str:
    """``who``'s zenoh configuration (JSON5): a client of the router at ``connect`` on mutual
    TLS, whose own rules are the router's for it seen from its side (the router's ingress is
    its egress), with the router's certificate the only subject."""
    flip = {"ingress": "egress", "egress": "ingress"}
    mine = [Rule(flip[r.flow], r.messages, r.key_exprs) for r in rules_of(who)]
    doc: dict[str, object] = {
        "mode": "client",
        "connect": {"endpoints": [connect]},
        "listen": {"endpoints": []},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {"link": {"protocols": ["tls"],
                               "tls": _tls(directory, who.name, "connect")}},
        "adminspace": {"enabled": False},
        "access_control": _acl([(ROUTER, [CN_PREFIX + ROUTER], mine)]),
    }
    return _render(
        f"Zenoh configuration of {who.name} in the fleet's secure profile: "
        f"{FLEET_ROLES[who.role]}.\n"
        "Written by `snakectl security init DIR --fleet`. A client of the fleet's router: it\n"
        "checks that the router's certificate is signed by DIR/ca/ca.pem and names the host\n"
        f"connected to, and shows its own (common name {who.common_name}), by which the\n"
        "router's rules know it. Its own rules below are the router's for it.", doc)


@dataclass(frozen=True)
class FleetSetup:
    """What :func:`init_fleet_security` wrote: the CA and, by identity name (``router``,
    ``daemon-alpha``, ``operator``, ...), the certificate, the key and the configuration."""

    directory: Path
    robots: tuple[str, ...]
    ca_cert: Path
    ca_key: Path
    identities: tuple[Identity, ...]
    certs: dict[str, Path]
    keys: dict[str, Path]
    configs: dict[str, Path]

    def to_mapping(self) -> dict[str, object]:
        def row(name: str, role: str, robot: str | None) -> dict[str, object]:
            return {"role": role, "robot": robot, "common_name": CN_PREFIX + name,
                    "certificate": str(self.certs[name]), "key": str(self.keys[name]),
                    "zenoh_config": str(self.configs[name])}

        return {"directory": str(self.directory), "robots": list(self.robots),
                "ca_certificate": str(self.ca_cert), "ca_key": str(self.ca_key),
                "router": row(ROUTER, ROUTER, None),
                "identities": {i.name: row(i.name, i.role, i.robot) for i in self.identities}}


def init_fleet_security(directory: Path, *, robots: Sequence[str],
                        endpoint: str = DEFAULT_TLS_ENDPOINT, connect: str | None = None,
                        hosts: Iterable[str] = (), days: int = 825,
                        force: bool = False) -> FleetSetup:
    """Write the CA, the router's and every identity's certificate and key, the router's
    configuration (``router.json5``, listening at ``endpoint``) and each identity's
    (``<name>.json5``, connecting to ``connect``, default ``endpoint``) into ``directory``
    (made 0700; keys 0600). The router's certificate names ``localhost``, ``127.0.0.1``,
    ``hosts`` and the hosts of both endpoints.

    Raises:
        ConfigError: bad robots, endpoint, host or day count, or ``directory`` already
            holds a set-up and ``force`` is not given; nothing is written then.
    """
    from drivers.zenoh_config import check_endpoint

    if not 1 <= days <= 36500:
        raise ConfigError("--days", days, "must lie in [1, 36500]")
    identities = fleet_identities(robots)
    connect = connect or endpoint
    for what, ep in (("--endpoint", endpoint), ("--connect", connect)):
        check_endpoint(what, ep)
        if not ep.startswith("tls/"):
            raise ConfigError(what, ep, "must be a tls/ endpoint (mutual TLS)")
        if '"' in ep or "\\" in ep:
            raise ConfigError(what, ep, "must not contain quotes or backslashes")
    hosts = server_hosts(hosts, endpoint, connect)
    texts = {ROUTER: router_config(directory, identities, endpoint)}
    texts.update({i.name: client_config(directory, i, connect) for i in identities})
    ca = write_ca(directory, days, force)
    ca_dir = directory / "ca"
    certs, keys_, paths = {}, {}, {}
    for name in texts:
        issued = issue_certificate(ca, CN_PREFIX + name, days=days,
                                   server_names=hosts if name == ROUTER else ())
        d = directory / name
        d.mkdir(mode=0o700, exist_ok=True)
        write_file(d / "key.pem", issued.key_pem, 0o600)
        write_file(d / "cert.pem", issued.cert_pem, 0o644)
        write_file(directory / f"{name}.json5", texts[name].encode("utf-8"), 0o644)
        certs[name], keys_[name], paths[name] = (d / "cert.pem", d / "key.pem",
                                                 directory / f"{name}.json5")
    return FleetSetup(directory, tuple(robots), ca_dir / "ca.pem", ca_dir / "ca.key",
                      identities, certs, keys_, paths)
