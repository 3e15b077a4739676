"""Joining the robot's Zenoh bus: session configuration, key expressions, opening a session,
and the bus's errors. Messaging on an open session is :mod:`drivers.zenoh_bus`.

One namespace per robot, ``snake/<robot>/...`` (:func:`keys`). Localhost by default: peer
mode, multicast scouting off, explicit ``tcp/127.0.0.1`` endpoints (:class:`ZenohConfig`).
A session opens only when asked (:func:`open_session`).

Errors (all :class:`~gaits.errors.SnakectlError`): :class:`ZenohError` for a session that
cannot open or is closed, :class:`ZenohTimeoutError` when no reply came in time,
:class:`ZenohRemoteError` when the remote handler failed; a bad :class:`ZenohConfig` raises
:class:`~gaits.errors.ConfigError`.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import zenoh

from gaits.errors import ConfigError, SnakectlError

__all__ = [
    "DEFAULT_ENDPOINT",
    "Keys",
    "RouterConfig",
    "ZenohConfig",
    "ZenohError",
    "ZenohRemoteError",
    "ZenohTimeoutError",
    "check_endpoint",
    "check_robot_name",
    "keys",
    "open_router",
    "open_session",
    "router_config",
]

#: where the daemon listens by default, and where the command-line clients connect
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
_ROBOT_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")


class ZenohError(SnakectlError):
    """The bus cannot do what was asked: a session that cannot open, a closed session."""


class ZenohTimeoutError(ZenohError, TimeoutError):
    """No reply to a request within its timeout; the message names the key and endpoints."""

    def __init__(self, key: str, timeout_s: float, where: str) -> None:
        self.key = key
        self.timeout_s = timeout_s
        super().__init__(f"no reply on {key} within {timeout_s:g} s ({where})")


class ZenohRemoteError(ZenohError):
    """The queryable answered with an error (its handler raised); the text is the remote's."""

    def __init__(self, key: str, text: str) -> None:
        self.key = key
        self.text = text
        super().__init__(f"{key}: the remote handler failed: {text}")


# ---------------------------------------------------------------------------------------------
# configuration and keys


@dataclass(frozen=True)
class ZenohConfig:
    """How to join the bus. Frozen; built once at the configuration edge.

    ``mode`` is zenoh's: ``peer`` (the default; the daemon and the pose source), ``client``
    (short-lived tools: they fail at once when nothing listens at ``connect``) or
    ``router``. ``listen`` and ``connect`` are zenoh endpoints (``tcp/127.0.0.1:7447``).
    Multicast scouting is off unless asked for, so nothing leaves the machine by itself.

    ``zenoh_config``: a zenoh configuration file (JSON5) that everything else starts from —
    TLS and mutual TLS, user/password authentication, access control, any zenoh setting
    (the secure profile's files are made by ``snakectl security init``). Built with
    :meth:`from_file`, the mode, endpoints and scouting here are the file's (``connect``
    may be given instead of the file's).

    Raises:
        ConfigError: a robot name that is not a plain key-expression chunk, an unknown
            mode, or an endpoint that is not ``proto/address``.
    """

    robot: str
    mode: Literal["peer", "client", "router"] = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    scouting_multicast: bool = False
    zenoh_config: Path | None = None

    def __post_init__(self) -> None:
        check_robot_name(self.robot)
        if self.mode not in ("peer", "client", "router"):
            raise ConfigError("bus.mode", self.mode, "must be peer, client or router")
        for name in ("connect", "listen"):
            value = getattr(self, name)
            if isinstance(value, str):
                raise ConfigError(f"bus.{name}", value, "must be a list of endpoints")
            object.__setattr__(self, name, tuple(value))
            for ep in value:
                check_endpoint(f"bus.{name}", ep)
        if self.zenoh_config is not None:
            object.__setattr__(self, "zenoh_config", Path(self.zenoh_config))
        if self.mode == "client" and not self.connect:
            raise ConfigError("bus.connect", list(self.connect),
                              "a client needs at least one endpoint to connect to")

    @classmethod
    def from_table(cls, table: Mapping[str, Any], *, robot: str,
                   source: str | None = None) -> ZenohConfig:
        """From a configuration table such as the ``[bus]`` table of a TOML file (already
        read by the configuration edge): keys ``mode``, ``connect``, ``listen``,
        ``scouting_multicast``; missing keys take the defaults.

        Raises:
            ConfigError: an unknown key, a value of the wrong type, or a rule of the class.
        """
        known = {"mode": str, "connect": list, "listen": list, "scouting_multicast": bool,
                 "zenoh_config": str}
        for key, value in table.items():
            if key not in known:
                raise ConfigError(f"bus.{key}", value, "unknown key (known: "
                                  + ", ".join(known) + ")", source)
            if not isinstance(value, known[key]):
                raise ConfigError(f"bus.{key}", value, f"must be a {known[key].__name__}",
                                  source)
        if "zenoh_config" in table:
            others = sorted(set(table) - {"zenoh_config"})
            if others:
                raise ConfigError(f"bus.{others[0]}", table[others[0]],
                                  "must not be given beside bus.zenoh_config: the mode, "
                                  "endpoints and scouting are the zenoh file's", source)
            try:
                return cls.from_file(Path(table["zenoh_config"]), robot=robot)
            except ConfigError as exc:
                if source is None:
                    raise
                raise ConfigError(exc.key, exc.value, exc.rule, source) from None
        # the types were checked above; the values are checked by the class
        fields: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                  for k, v in table.items()}
        try:
            return cls(robot=robot, **fields)
        except ConfigError as exc:
            if source is None:
                raise
            raise ConfigError(exc.key, exc.value, exc.rule, source) from None

    @classmethod
    def from_file(cls, path: Path, *, robot: str,
                  connect: str | None = None) -> ZenohConfig:
        """From a zenoh configuration file (JSON5, zenoh's own schema): mode, endpoints and
        multicast scouting are read from it; ``connect`` replaces the file's connect
        endpoints. A file that gives no mode is a peer's.

        Raises:
            ConfigError: the file cannot be read, zenoh refuses it (its text says where), or
                it asks for a mode, endpoint or robot name the rules of the class refuse.
        """
        raw = _load_file(path)
        mode: Any = json.loads(raw.get_json("mode")) or "peer"  # the class checks it
        endpoints = {}
        for name in ("connect", "listen"):
            value = json.loads(raw.get_json(f"{name}/endpoints"))
            if isinstance(value, dict):  # zenoh's per-mode defaults: the file gave none
                value = value.get(mode, [])
            endpoints[name] = tuple(value)
        if connect is not None:
            endpoints["connect"] = (connect,)
        multicast = bool(json.loads(raw.get_json("scouting/multicast/enabled")))
        return cls(robot=robot, mode=mode, connect=endpoints["connect"],
                   listen=endpoints["listen"], scouting_multicast=multicast,
                   zenoh_config=Path(path))

    @classmethod
    def client(cls, robot: str, connect: str = DEFAULT_ENDPOINT) -> ZenohConfig:
        """A short-lived client (the command-line tools) connecting to one endpoint."""
        return cls(robot=robot, mode="client", connect=(connect,), listen=())

    def to_zenoh(self) -> zenoh.Config:
        """The zenoh configuration: the file's (:attr:`zenoh_config`) or zenoh's defaults,
        with this object's mode, endpoints and scouting inserted (JSON5)."""
        cfg = _load_file(self.zenoh_config) if self.zenoh_config else zenoh.Config()
        cfg.insert_json5("mode", json.dumps(self.mode))
        cfg.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        cfg.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        cfg.insert_json5("scouting/multicast/enabled", json.dumps(self.scouting_multicast))
        return cfg

    def describe(self) -> str:
        """Where this session talks, for error messages."""
        parts = []
        if self.connect:
            parts.append("connect " + ", ".join(self.connect))
        if self.listen:
            parts.append("listen " + ", ".join(self.listen))
        text = f"{self.mode} mode, " + ("; ".join(parts) or "no endpoints")
        return text + (f", zenoh config {self.zenoh_config}" if self.zenoh_config else "")


@dataclass(frozen=True)
class RouterConfig:
    """A router's session (``snakectl router``): the zenoh configuration file it starts
    from (``path``; mode ``router``) and the endpoints it listens on (the file's, or
    those given instead)."""

    path: Path
    listen: tuple[str, ...]
    zenoh: zenoh.Config

    def describe(self) -> str:
        return f"router mode, listen {', '.join(self.listen) or '(none)'}, zenoh config {self.path}"


def router_config(path: Path, listen: tuple[str, ...] = ()) -> RouterConfig:
    """The router's configuration: the file at ``path`` (zenoh's JSON5), with ``listen`` in
    place of its listen endpoints when given. Multicast scouting stays as the file says
    (the project's file: off).

    Raises:
        ConfigError: the file cannot be read or zenoh refuses it, its mode is not
            ``router``, an endpoint is not ``proto/address``, or it listens nowhere.
    """
    cfg = _load_file(path)
    mode = json.loads(cfg.get_json("mode"))
    if mode != "router":
        raise ConfigError("mode", mode, f"must be 'router' in a router's file ({path})")
    for ep in listen:
        check_endpoint("--listen", ep)
    if listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    got = json.loads(cfg.get_json("listen/endpoints"))
    if isinstance(got, dict):  # zenoh's per-mode defaults: the file gave none
        got = got.get("router", [])
    if not got:
        raise ConfigError("listen/endpoints", got, f"a router must listen somewhere ({path})")
    return RouterConfig(Path(path), tuple(got), cfg)


def _load_file(path: Path) -> zenoh.Config:
    """A zenoh configuration file, parsed and checked by zenoh itself.

    Raises:
        ConfigError: naming the file and what zenoh said.
    """
    if not Path(path).is_file():
        raise ConfigError("zenoh_config", str(path), "no such file (the secure profile's "
                          "files are made by: snakectl security init DIR)")
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        raise ConfigError("zenoh_config", str(path),
                          f"refused by zenoh: {short_error(str(exc))}") from None


def check_endpoint(what: str, endpoint: object) -> str:
    """``endpoint`` if it reads ``proto/address`` (``tcp/127.0.0.1:7447``).

    Raises:
        ConfigError: naming ``what`` and the value.
    """
    if not isinstance(endpoint, str) or not _ENDPOINT.match(endpoint):
        raise ConfigError(what, endpoint, "must be an endpoint such as tcp/127.0.0.1:7447")
    return endpoint


def check_robot_name(name: str) -> str:
    """``name`` if it can be one chunk of a key expression (letters, digits, ``_.-``).

    Raises:
        ConfigError: naming the value and the rule.
    """
    if not isinstance(name, str) or not _ROBOT_NAME.match(name):
        raise ConfigError("robot name", name,
                          "must be 1-64 letters, digits, '_', '.' or '-' (one key chunk)")
    return name


@dataclass(frozen=True)
class Keys:
    """The key expressions of one robot."""

    pose: str
    plan: str
    cmd: str
    status: str
    joints: str
    alive: str
    description: str  # queryable: the robot's description and maps (planning service)


def keys(robot: str) -> Keys:
    """The keys of ``snake/<robot>/...``.

    Raises:
        ConfigError: ``robot`` is not a valid key chunk.
    """
    base = f"snake/{check_robot_name(robot)}"
    return Keys(pose=f"{base}/pose", plan=f"{base}/plan", cmd=f"{base}/cmd",
                status=f"{base}/status", joints=f"{base}/joints", alive=f"{base}/alive",
                description=f"{base}/description")


# where each open session talks, by zenoh id, for the timeout message of request()
_WHERE: dict[str, str] = {}


def open_session(cfg: ZenohConfig) -> zenoh.Session:
    """Open a zenoh session. The caller owns it: close it with ``session.close()`` after
    closing what was declared on it (or let the close undeclare them).

    Raises:
        ZenohError: zenoh refused (a listen port in use, an endpoint it cannot parse, a client
            with nothing listening at its endpoint); the message says which.
    """
    try:
        session = zenoh.open(cfg.to_zenoh())
    except zenoh.ZError as exc:
        raise ZenohError(f"cannot open a zenoh session ({cfg.describe()}): "
                         f"{short_error(str(exc))}") from None
    _WHERE[str(session.zid())] = cfg.describe()
    return session


def open_router(cfg: RouterConfig) -> zenoh.Session:
    """Open the router's session (:func:`router_config`); the caller owns it.

    Raises:
        ZenohError: zenoh refused (a listen port in use, an endpoint it cannot bind).
    """
    try:
        session = zenoh.open(cfg.zenoh)
    except zenoh.ZError as exc:
        raise ZenohError(f"cannot open the router's session ({cfg.describe()}): "
                         f"{short_error(str(exc))}") from None
    _WHERE[str(session.zid())] = cfg.describe()
    return session


def short_error(text: str) -> str:
    """Zenoh's error text without its source locations."""
    return re.sub(r"\s*at /\S+\.rs:\d+\.?", "", text).strip()


def describe_session(session: zenoh.Session) -> str:
    """Where ``session`` talks and how many peers or routers it reaches (for messages)."""
    where = _WHERE.get(str(session.zid()), "session endpoints unknown")
    try:
        info = session.info
        links = len(info.peers_zid()) + len(info.routers_zid())
    except zenoh.ZError:  # pragma: no cover - a closed session
        return where
    return f"{where}; connected to {links} peer(s)/router(s)"
