"""Hosts made of Linux network namespaces on one machine (docs/hosts.md, "Hosts on one machine").

Each host is a network namespace with its own loopback and one veth link to a switch (a
bridge in a namespace of its own), all in one subnet: as far as zenoh can tell, hosts on a
LAN. The switch's port of each host counts every byte and packet that host sends to or
receives from the others (:meth:`Fabric.counters`), and a host can be cut off (its link
down) and let back. It needs root and iproute2: :class:`FabricUnavailable` says why not.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import uuid
from dataclasses import dataclass
from pathlib import Path

from common.errors import RunError

PORT = 7447  # every host is a network namespace of its own: the same port on each


class FabricUnavailable(RunError):
    """This machine cannot make network namespaces (not root, no iproute2, no netns or bridge support)."""


@dataclass(frozen=True)
class FabricHost:
    name: str  # the host's name (its router's)
    netns: str
    address: str

    @property
    def exec(self) -> tuple[str, ...]:
        return ("ip", "netns", "exec", self.netns)


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    done = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and done.returncode != 0:
        raise FabricUnavailable(f"ip {' '.join(args)}: {done.stderr.strip() or done.returncode}")
    return done


class Fabric:
    """``with Fabric(["a", "b", "c"]) as fabric``: one namespace per host, joined by a switch; removed at exit."""

    def __init__(self, names: list[str]):
        if shutil.which("ip") is None or os.geteuid() != 0:
            raise FabricUnavailable("network namespaces need root and iproute2")
        tag = uuid.uuid4().hex[:6]
        self.switch = f"mtsS{tag}"
        octet = int(tag[:2], 16) % 200 + 20
        self.hosts = tuple(FabricHost(name, f"mts{k}{tag}", f"10.{octet}.9.{k + 1}") for k, name in enumerate(names))
        self._made: list[str] = []

    def port(self, host: FabricHost) -> str:
        """The switch's end of ``host``'s link."""
        return f"s{host.netns}"[:15]

    def __enter__(self) -> Fabric:
        try:
            _ip("netns", "add", self.switch)
            self._made.append(self.switch)
            _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.switch, "link", "set", "br0", "up")
            for host in self.hosts:
                _ip("netns", "add", host.netns)
                self._made.append(host.netns)
                port, inner = self.port(host), f"h{host.netns}"[:15]
                _ip("link", "add", port, "type", "veth", "peer", "name", inner)
                _ip("link", "set", port, "netns", self.switch)
                _ip("link", "set", inner, "netns", host.netns)
                _ip("-n", self.switch, "link", "set", port, "master", "br0")
                _ip("-n", self.switch, "link", "set", port, "up")
                _ip("-n", host.netns, "link", "set", inner, "name", "eth0")
                _ip("-n", host.netns, "addr", "add", f"{host.address}/24", "dev", "eth0")
                _ip("-n", host.netns, "link", "set", "eth0", "up")
                _ip("-n", host.netns, "link", "set", "lo", "up")
        except BaseException:
            self.__exit__()
            raise
        return self

    def __exit__(self, *exc_info) -> None:
        for netns in reversed(self._made):
            _ip("netns", "del", netns, check=False)
        self._made.clear()

    def counters(self) -> dict[str, dict[str, int]]:
        """Per host: the bytes and packets its link carried so far (``bytes``, ``packets``: both ways summed)."""
        ports = {self.port(h): h.name for h in self.hosts}
        listing = json.loads(_ip("-n", self.switch, "-s", "-j", "link", "show").stdout)
        out = {}
        for link in listing:
            if link.get("ifname") in ports:
                stats = link["stats64"]
                out[ports[link["ifname"]]] = {"bytes": stats["rx"]["bytes"] + stats["tx"]["bytes"],
                                              "packets": stats["rx"]["packets"] + stats["tx"]["packets"]}
        return out

    def hosts_file(self, path: Path, placement: dict[str, list[int]], *, port: int = PORT) -> str:
        """Write the ``mts run --hosts`` file of these hosts to ``path`` (``placement``: host name -> searcher ids;
        the server and the target on the first host); its path."""
        text = ""
        for k, host in enumerate(self.hosts):
            text += (f'[[host]]\nname = "{host.name}"\nexec = {json.dumps(list(host.exec))}\n'
                     f'listen = "tcp/{host.address}:{port}"\nserver = {str(k == 0).lower()}\n'
                     f"searchers = {list(placement.get(host.name, []))}\n")
        path.write_text(text, encoding="utf-8")
        return str(path)

    def cut(self, host: FabricHost, *, off: bool) -> None:
        """Cut ``host`` off from the others (its link down) or let it back (up)."""
        _ip("-n", self.switch, "link", "set", self.port(host), "down" if off else "up")
