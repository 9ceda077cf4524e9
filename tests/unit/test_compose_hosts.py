"""``mts compose --hosts`` (docs/hosts.md, "Compose across hosts"): the hosts file of ``mts run --hosts``, and the
compose file of each host: the server's host runs the server, its port published, and its roles; every other
host a router linked to the server and to the routers before it, and its roles, the router's clients."""

from __future__ import annotations

import shlex

import yaml

from common.contract.hostsfile import read_hosts
from common.runtime import compose as cf

HOSTS = ('[[host]]\nname = "a"\nlisten = "tcp/192.0.2.10:7447"\nserver = true\nsearchers = [0]\n'
         '[[host]]\nname = "b"\nlisten = "tcp/192.0.2.11:7500"\ntarget = true\nsearchers = [1, 2]\n'
         '[[host]]\nname = "c"\nexec = ["ssh", "c"]\nlisten = "tcp/[2001:db8::3]:7447"\nsearchers = [3]\n')


def test_each_host_gets_a_router_beside_its_roles(tmp_path):
    path = tmp_path / "hosts.toml"
    path.write_text(HOSTS)
    swarm = cf.Swarm(project="mtsh", image="mts:local", out=tmp_path / "out", tables=tmp_path / "tables",
                     run_id="compose-1", searcher_ids=[0, 1, 2, 3], server_args=["--seed", "4"], wait_server_s=30,
                     hosts=read_hosts(str(path), searcher_ids=[0, 1, 2, 3]))
    docs = {name: yaml.safe_load(text) for name, text in cf.hosts_texts(swarm).items()}
    assert {name: sorted(doc["services"]) for name, doc in docs.items()} == {
        "a": ["searcher-0", "server"], "b": ["router", "searcher-1", "searcher-2", "target"],
        "c": ["router", "searcher-3"]}
    a, b, c = (docs[name]["services"] for name in "abc")
    assert a["server"]["ports"] == ["7447:7447"] and b["router"]["ports"] == ["7500:7447"]
    assert f"{tmp_path / 'tables'}:/cache/targets" in b["target"]["volumes"]  # Phase 1's table where it is used
    assert not any("/cache/targets" in v for v in b["searcher-1"]["volumes"])
    router_c = shlex.split(c["router"]["command"][2])
    assert router_c[:5] == ["exec", "mts", "router", "--name", "c"]
    assert [router_c[i + 1] for i, arg in enumerate(router_c) if arg == "--connect"] == [
        "tcp/192.0.2.10:7447", "tcp/192.0.2.11:7500"]  # the server's host and the hosts before it: a full mesh
    for services, router in ((a, "server"), (b, "router"), (c, "router")):
        for name, service in services.items():
            if name.startswith("searcher") or name == "target":
                assert f"--connect tcp/{router}:7447" in service["command"][2] and "--link client" in \
                    service["command"][2] and service["depends_on"] == [router], name
