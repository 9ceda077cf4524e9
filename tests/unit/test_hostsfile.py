"""``mts run --hosts FILE``: the hosts file parsed once into frozen objects, and every bad file refused in one line."""

from __future__ import annotations

import dataclasses

import pytest

from common.contract.hostsfile import read_hosts
from common.errors import ConfigError

GOOD = '''
[[host]]
name = "a"
listen = "tcp/10.0.0.1:7447"
server = true
searchers = [0]
[[host]]
name = "b"
exec = ["ip", "netns", "exec", "nsb"]
listen = "tcp/10.0.0.2:7447"
searchers = [1, 2]
'''


def _file(tmp_path, text: str) -> str:
    path = tmp_path / "hosts.toml"
    path.write_text(text)
    return str(path)


def test_a_hosts_file_is_read_into_frozen_hosts(tmp_path):
    hosts = read_hosts(_file(tmp_path, GOOD), searcher_ids=[0, 1, 2])
    assert [h.name for h in hosts.hosts] == ["a", "b"]
    assert hosts.server.name == "a" and hosts.target.name == "a"  # the target defaults to the server's host
    assert [h.name for h in hosts.routers] == ["b"]
    assert hosts.of_searcher(2).exec == ("ip", "netns", "exec", "nsb") and hosts.server.exec == ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        hosts.server.listen = "tcp/10.0.0.9:7447"


@pytest.mark.parametrize(("change", "message"), [
    (('searchers = [1, 2]', 'searchers = [1]'), "every searcher of the run must be on one host: searchers [2] are on none"),
    (('searchers = [1, 2]', 'searchers = [0, 1, 2]'), "searcher 0 is on more than one host"),
    (('server = true', 'server = false'), "exactly one host must have server = true (found 0)"),
    (('name = "b"', 'name = "a"'), "two hosts have the same name"),
    (('name = "b"', 'name = "b/c"'), "[[host]] 2: invalid router name 'b/c': 1 to 63 letters, digits, - or _"),
    (('"tcp/10.0.0.2:7447"', '"tcp/0.0.0.0:7447"'), "[[host]] 2: invalid listen 'tcp/0.0.0.0:7447': tcp/HOST:PORT "
                                                    "with the host's own address and a port (the other hosts' routers "
                                                    "connect to it)"),
    (('"tcp/10.0.0.2:7447"', '"tcp/10.0.0.2:0"'), "[[host]] 2: invalid listen 'tcp/10.0.0.2:0'"),
    (('exec = ["ip", "netns", "exec", "nsb"]', 'exec = "ssh b"'), "[[host]] 2: exec must be a list of strings"),
    (('searchers = [1, 2]', 'searchers = [1, 2]\nrouter = 1'), "[[host]] 2: unknown key 'router'"),
])
def test_a_bad_hosts_file_is_refused_in_one_line(tmp_path, change, message):
    old, new = change
    with pytest.raises(ConfigError) as info:
        read_hosts(_file(tmp_path, GOOD.replace(old, new)), searcher_ids=[0, 1, 2])
    assert message in str(info.value) and "\n" not in str(info.value)


def test_mts_run_refuses_a_bad_hosts_file_or_router_fault_with_exit_code_2(tmp_path, cli):
    bad = _file(tmp_path, GOOD.replace("searchers = [1, 2]", "searchers = [1]"))
    code, _, err = cli("run", "--quiet", "--no-record", "--out", str(tmp_path / "run"), "--hosts", bad)
    assert (code, err.splitlines()) == (2, [f"mts run: {bad}: every searcher of the run must be on one host: "
                                            "searchers [2] are on none"])
    path = _file(tmp_path, GOOD)
    faults = tmp_path / "faults.toml"
    faults.write_text('[[process]]\nrole = "router"\nhost = "c"\nkill_at_step = 3\n')
    code, _, err = cli("run", "--quiet", "--no-record", "--out", str(tmp_path / "run"), "--hosts", path,
                       "--searchers", "3", "--faults", str(faults))
    assert (code, err.splitlines()) == (2, ["mts run: invalid faults: no router on host 'c' (the routers of --hosts: "
                                            "['b'])"])
    code, _, err = cli("run", "--quiet", "--no-record", "--out", str(tmp_path / "run"), "--hosts", path,
                       "--searchers", "3", "--listen", "tcp/127.0.0.1:7000")
    assert (code, err.splitlines()) == (2, ["mts run: --listen and --hosts: the server listens on its host's "
                                            "endpoint in the hosts file"])
    assert not (tmp_path / "run").exists()
