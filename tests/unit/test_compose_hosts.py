"""``mts compose --hosts`` (docs/hosts.md, "Compose across hosts"): the hosts file read once, a bad one refused in
one line, and the compose file of each host: the server's host runs the server, its port published, the target
and its searchers; every other host a router linked to the hosts before it, and its searchers, its clients."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
import yaml

from common.contract.hostsfile import read_hosts
from common.errors import ConfigError
from common.runtime import compose as cf

HOSTS = ('[[host]]\nname = "a"\naddress = "192.0.2.10:7447"\nsearchers = [0]\n'
         '[[host]]\nname = "b"\naddress = "192.0.2.11:7500"\nsearchers = [1, 2]\n'
         '[[host]]\nname = "c"\naddress = "[2001:db8::3]:7447"\nsearchers = [3]\n')


def _hosts(tmp_path: Path, text: str = HOSTS, ids=(0, 1, 2, 3)):
    path = tmp_path / "hosts.toml"
    path.write_text(text)
    return read_hosts(str(path), searcher_ids=list(ids))


def test_the_hosts_file_is_read(tmp_path):
    a, b, c = _hosts(tmp_path)
    assert (a.name, a.endpoint, a.searchers) == ("a", "tcp/192.0.2.10:7447", (0,))
    assert (b.port, b.searchers, c.endpoint) == (7500, (1, 2), "tcp/[2001:db8::3]:7447")


@pytest.mark.parametrize("text, message", [
    ("", "expected [[host]] entries only"),
    ('[[host]]\nname = "a"\naddress = "x:1"\n', "host 0 must have exactly the keys name, address, searchers"),
    ('[[host]]\nname = "a/b"\naddress = "x:1"\nsearchers = [0, 1, 2, 3]\n', "host 0 name = 'a/b': 1 to 63"),
    ('[[host]]\nname = "a"\naddress = "x"\nsearchers = [0, 1, 2, 3]\n', "host 0 address = 'x': HOST:PORT"),
    ('[[host]]\nname = "a"\naddress = "x:70000"\nsearchers = [0, 1, 2, 3]\n', "the port 1 to 65535"),
    ('[[host]]\nname = "a"\naddress = "x:1"\nsearchers = [0, 1, 2, 3, 9]\n', "searcher 9 is not in the run"),
    (HOSTS.replace("[3]", "[2, 3]"), "host 2 searchers = [2, 3]: searcher 2 is on host 1 too"),
    (HOSTS.replace("[3]", "[]"), "searchers [3] are on no host"),
    (HOSTS.replace('"c"', '"b"'), "host 2 name = 'b': another host has that name"),
    ("[[host]\n", "not TOML"),
])
def test_a_bad_hosts_file_is_refused_in_one_line(text, message, tmp_path):
    with pytest.raises(ConfigError) as caught:
        _hosts(tmp_path, text)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_each_host_gets_a_router_beside_its_roles(tmp_path):
    swarm = cf.Swarm(project="mtsh", image="mts:local", out=tmp_path / "out", tables=tmp_path / "tables",
                     run_id="compose-1", searcher_ids=[0, 1, 2, 3], server_args=["--seed", "4"], wait_server_s=30,
                     hosts=_hosts(tmp_path))
    docs = {name: yaml.safe_load(text) for name, text in cf.hosts_texts(swarm).items()}
    assert {name: sorted(doc["services"]) for name, doc in docs.items()} == {
        "a": ["searcher-0", "server", "target"], "b": ["router", "searcher-1", "searcher-2"],
        "c": ["router", "searcher-3"]}
    a, b, c = (docs[name]["services"] for name in "abc")
    assert a["server"]["ports"] == ["7447:7447"] and b["router"]["ports"] == ["7500:7447"]
    assert f"{tmp_path / 'tables'}:/cache/targets" in a["target"]["volumes"]
    assert not any("/cache/targets" in v for v in b["searcher-1"]["volumes"])
    router_c = shlex.split(c["router"]["command"][2])
    assert router_c[:4] == ["exec", "mts", "router", "--name"] and router_c[4] == "c"
    assert [router_c[i + 1] for i, arg in enumerate(router_c) if arg == "--connect"] == [
        "tcp/192.0.2.10:7447", "tcp/192.0.2.11:7500"]  # the server's host and the hosts before it: a full mesh
    for services, router in ((a, "server"), (b, "router"), (c, "router")):
        for name, service in services.items():
            if name.startswith("searcher") or name == "target":
                assert f"--connect tcp/{router}:7447" in service["command"][2] and "--link client" in \
                    service["command"][2] and service["depends_on"] == [router], name
