"""The ``--hosts FILE.toml`` format of ``mts compose`` (docs/hosts.md, "Compose across hosts"), parsed once.

One ``[[host]]`` entry per host, the server's host first::

    [[host]]
    name = "a"                    # the host's name: its router's (--name) and its compose file's
    address = "192.0.2.10:7447"   # where the other hosts' routers reach this host (the port published there)
    searchers = [0, 1]            # the searchers that run on it
    [[host]]
    name = "b"
    address = "192.0.2.11:7447"
    searchers = [2, 3]

The server and the target run on the first host. A bad file is one :class:`~common.errors.ConfigError`
that names the entry, the key and what it must be.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass

from common.errors import ConfigError

KEYS = ("name", "address", "searchers")
NAME = re.compile(r"[A-Za-z0-9_-]{1,63}")
ADDRESS = re.compile(r"(?P<host>[A-Za-z0-9_.-]+|\[[0-9A-Fa-f:.]+\]):(?P<port>[0-9]{1,5})")


@dataclass(frozen=True)
class Host:
    """One ``[[host]]`` entry."""

    name: str
    host: str  # the address's host part (a name, an IPv4 address or a bracketed IPv6 one)
    port: int  # the port its router (or the server) is published on
    searchers: tuple[int, ...]

    @property
    def endpoint(self) -> str:
        """The zenoh endpoint the other hosts' routers connect to."""
        return f"tcp/{self.host}:{self.port}"


def _bad(path: str, n: int, key: str, value, must: str) -> ConfigError:
    return ConfigError(f"invalid {path}: host {n} {key} = {value!r:.60}: {must}")


def read_hosts(path: str, *, searcher_ids: Sequence[int]) -> tuple[Host, ...]:
    """The hosts of ``path``; every searcher of ``searcher_ids`` on exactly one of them."""
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except OSError as exc:
        raise ConfigError(f"cannot read --hosts {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid {path}: not TOML ({exc})") from None
    extra = sorted(set(raw) - {"host"})
    entries = raw.get("host")
    if extra or not isinstance(entries, list) or not entries:
        raise ConfigError(f"invalid {path}: expected [[host]] entries only (one per host, the server's first)"
                          + (f", not {', '.join(extra)}" if extra else ""))
    hosts, placed = [], {}
    for n, entry in enumerate(entries):
        if not isinstance(entry, dict) or set(entry) != set(KEYS):
            raise ConfigError(f"invalid {path}: host {n} must have exactly the keys {', '.join(KEYS)}")
        name, address, ids = entry["name"], entry["address"], entry["searchers"]
        if not isinstance(name, str) or not NAME.fullmatch(name):
            raise _bad(path, n, "name", name, "1 to 63 letters, digits, - or _")
        if any(h.name == name for h in hosts):
            raise _bad(path, n, "name", name, "another host has that name")
        match = ADDRESS.fullmatch(address) if isinstance(address, str) else None
        if match is None or not 1 <= int(match["port"]) <= 65535:
            raise _bad(path, n, "address", address, "HOST:PORT, the port 1 to 65535")
        if not isinstance(ids, list) or not all(isinstance(i, int) and not isinstance(i, bool) for i in ids):
            raise _bad(path, n, "searchers", ids, "a list of searcher ids")
        for i in ids:
            if i not in searcher_ids:
                raise _bad(path, n, "searchers", ids, f"searcher {i} is not in the run ({list(searcher_ids)})")
            if i in placed:
                raise _bad(path, n, "searchers", ids, f"searcher {i} is on host {placed[i]} too")
            placed[i] = n
        hosts.append(Host(name=name, host=match["host"], port=int(match["port"]), searchers=tuple(ids)))
    missing = [i for i in searcher_ids if i not in placed]
    if missing:
        raise ConfigError(f"invalid {path}: searchers {missing} are on no host")
    return tuple(hosts)
