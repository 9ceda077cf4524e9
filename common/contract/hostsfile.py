"""The ``mts run --hosts FILE.toml`` format (docs/hosts.md, "The hosts file"), parsed once into frozen objects.

One ``[[host]]`` entry per host::

    [[host]]
    name = "a"                               # the host's name (its router's: mts router --name)
    exec = ["ip", "netns", "exec", "mtsA"]   # the command prefix that runs a process there ([] or none: here)
    listen = "tcp/10.0.0.1:7447"             # its router's endpoint (the server's, on the server's host)
    server = true                            # exactly one host holds the server (its session is that host's router)
    target = true                            # one host holds the target (default: the server's)
    searchers = [0, 1, 2, 3]                 # the searcher ids it holds (every searcher of the run on one host)

A bad file is one :class:`~common.errors.ConfigError` naming the entry and the key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

from common.contract import configfile
from common.errors import ConfigError

HOST_KEYS = ("name", "exec", "listen", "server", "target", "searchers")
NAME_MAX = 63


def check_host_name(name: object) -> str:
    """``name`` if it can name a host and its router (1 to 63 letters, digits, ``-`` and ``_``), else ConfigError."""
    if (not isinstance(name, str) or not name or len(name) > NAME_MAX
            or not all(c.isascii() and (c.isalnum() or c in "-_") for c in name)):
        raise ConfigError(f"invalid router name {name!r}: 1 to {NAME_MAX} letters, digits, - or _")
    return name


@dataclass(frozen=True)
class Host:
    """One ``[[host]]``: where its processes run, its router's endpoint and the roles it holds."""

    name: str
    exec: tuple[str, ...]
    listen: str
    server: bool
    target: bool
    searchers: tuple[int, ...]


@dataclass(frozen=True)
class Hosts:
    """The hosts of a run, in the file's order."""

    hosts: tuple[Host, ...]

    @property
    def server(self) -> Host:
        return next(h for h in self.hosts if h.server)

    @property
    def target(self) -> Host:
        return next(h for h in self.hosts if h.target)

    @property
    def routers(self) -> tuple[Host, ...]:
        """The hosts that run an ``mts router`` (all but the server's)."""
        return tuple(h for h in self.hosts if not h.server)

    def of_searcher(self, sid: int) -> Host:
        return next(h for h in self.hosts if sid in h.searchers)


def _endpoint(where: str, value: object) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where}: listen must be an endpoint, tcp/HOST:PORT")
    proto, _, address = value.partition("/")
    host, _, port = address.rpartition(":")
    if proto not in ("tcp", "tls") or not host or host in ("0.0.0.0", "[::]") or not port.isdigit() \
            or not 0 < int(port) < 65536:
        raise ConfigError(f"{where}: invalid listen {value!r}: tcp/HOST:PORT with the host's own address and a "
                          "port (the other hosts' routers connect to it)")
    return value


def _host(path: str, n: int, entry: object) -> Host:
    where = f"{path}: [[host]] {n + 1}"
    if not isinstance(entry, dict):
        raise ConfigError(f"{where}: must be a table")
    unknown = sorted(set(entry) - set(HOST_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(HOST_KEYS)}")
    if "name" not in entry or "listen" not in entry:
        raise ConfigError(f"{where}: needs a name and a listen endpoint")
    try:
        name = check_host_name(entry["name"])
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    prefix = entry.get("exec", [])
    if not isinstance(prefix, list) or not all(isinstance(a, str) and a for a in prefix):
        raise ConfigError(f"{where}: exec must be a list of strings (the command prefix), [] for this machine")
    flags = {}
    for key in ("server", "target"):
        flags[key] = entry.get(key, False)
        if not isinstance(flags[key], bool):
            raise ConfigError(f"{where}: {key} must be true or false")
    searchers = entry.get("searchers", [])
    if not isinstance(searchers, list) or not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0
                                                  for i in searchers):
        raise ConfigError(f"{where}: searchers must be a list of searcher ids (integers >= 0)")
    return Host(name=name, exec=tuple(prefix), listen=_endpoint(where, entry["listen"]), server=flags["server"],
                target=flags["target"], searchers=tuple(searchers))


def read_hosts(path: str, *, searcher_ids: Sequence[int]) -> Hosts:
    """The hosts of ``path`` for a run of ``searcher_ids``: one server host, one target host (default the server's),
    every searcher on exactly one host, distinct names and endpoints."""
    raw = configfile.load_file(path)
    unknown = sorted(set(raw) - {"host"})
    if unknown:
        raise ConfigError(f"{path}: unknown table {unknown[0]!r}; allowed: [[host]]")
    entries = raw.get("host")
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: needs [[host]] entries, one per host")
    hosts = [_host(path, n, e) for n, e in enumerate(entries)]
    for key in ("name", "listen"):
        values = [getattr(h, key) for h in hosts]
        if len(set(values)) != len(values):
            raise ConfigError(f"{path}: two hosts have the same {key}")
    servers = [h.name for h in hosts if h.server]
    if len(servers) != 1:
        raise ConfigError(f"{path}: exactly one host must have server = true (found {len(servers)})")
    targets = [h.name for h in hosts if h.target]
    if len(targets) > 1:
        raise ConfigError(f"{path}: the target is on one host (target = true on {', '.join(targets)})")
    if not targets:
        hosts = [dataclasses.replace(h, target=h.server) for h in hosts]
    placed = [i for h in hosts for i in h.searchers]
    ids = list(searcher_ids)
    for sid in sorted(set(placed)):
        if placed.count(sid) > 1:
            raise ConfigError(f"{path}: searcher {sid} is on more than one host")
    if sorted(placed) != sorted(ids):
        missing, extra = sorted(set(ids) - set(placed)), sorted(set(placed) - set(ids))
        raise ConfigError(f"{path}: every searcher of the run must be on one host: "
                          + (f"searchers {missing} are on none" if missing else f"searchers {extra} are not in the run "
                                                                                  f"(ids {ids})"))
    return Hosts(hosts=tuple(hosts))
