"""``mts compose``'s input without Docker: the ``[[container]]`` entries, the compose file it writes, the start
command that resumes from a checkpoint, and the refusals (one line, exit code 2). The faults themselves are
applied to real containers in tests/docker/test_container_faults.py."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from common.contract.faultsfile import ContainerFault, MessageFault, read_compose_faults, read_faults
from common.errors import ConfigError
from common.runtime import compose as cf

IDS = [0, 1, 2]


def _faults(tmp_path: Path, text: str) -> str:
    path = tmp_path / "faults.toml"
    path.write_text(text)
    return str(path)


def test_container_entries_are_read(tmp_path):
    path = _faults(tmp_path, '[messages.report]\ndrop = 0.1\n'
                             '[[container]]\nservice = "server"\nkill_at_step = 10\nrestart_after_s = 0.5\n'
                             '[[container]]\nservice = "searcher-2"\npause_at_step = 3\npause_steps = 4\n'
                             '[[container]]\nservice = "target"\ndisconnect_at_step = 7\ndisconnect_steps = 0\n')
    faults = read_compose_faults(path, searcher_ids=IDS)
    assert dict(faults.messages) == {"report": MessageFault(drop=0.1)}
    assert faults.containers == (
        ContainerFault(service="server", kind="kill", at_step=10, steps=None, restart_after_s=0.5),
        ContainerFault(service="searcher-2", kind="pause", at_step=3, steps=4),
        ContainerFault(service="target", kind="disconnect", at_step=7, steps=0),
    )
    # the message layer of the roles (and mts run) reads the same file and ignores the container entries
    roles = read_faults(path)
    assert roles.messages == faults.messages and roles.processes == () and roles.containers == ()


@pytest.mark.parametrize(("text", "message"), [
    ('[[container]]\nservice = "server"\nkil_at_step = 1\n',
     "container[0].kil_at_step: unknown key; allowed: service, kill_at_step, restart_after_s, pause_at_step, "
     "pause_steps, disconnect_at_step, disconnect_steps"),
    ('[[container]]\nservice = "searcher-3"\nkill_at_step = 1\n',
     "invalid faults: container[0].service = 'searcher-3': must be one of server, target, searcher-0, searcher-1, "
     "searcher-2"),
    ('[[container]]\nkill_at_step = 1\n',
     "invalid faults: container[0].service = None: must be one of server, target, searcher-0, searcher-1, "
     "searcher-2"),
    ('[[container]]\nservice = "target"\nkill_at_step = -1\n',
     "invalid faults: container[0].kill_at_step = -1: must be an integer >= 0"),
    ('[[container]]\nservice = "target"\nkill_at_step = true\n',
     "invalid faults: container[0].kill_at_step = True: must be an integer >= 0"),
    ('[[container]]\nservice = "target"\n',
     "invalid faults: container[0]: needs exactly one of kill_at_step, pause_at_step, disconnect_at_step "
     "(one fault per entry)"),
    ('[[container]]\nservice = "target"\nkill_at_step = 1\npause_at_step = 2\npause_steps = 0\n',
     "invalid faults: container[0]: needs exactly one of kill_at_step, pause_at_step, disconnect_at_step "
     "(one fault per entry); it has ['kill_at_step', 'pause_at_step']"),
    ('[[container]]\nservice = "searcher-0"\npause_at_step = 2\n',
     "invalid faults: container[0]: pause_at_step and pause_steps go together"),
    ('[[container]]\nservice = "searcher-0"\ndisconnect_at_step = 2\n',
     "invalid faults: container[0]: disconnect_at_step and disconnect_steps go together"),
    ('[[container]]\nservice = "server"\npause_at_step = 2\npause_steps = 3\n',
     "invalid faults: container[0].pause_steps = 3: must be 0 for the server (the server does no step while the "
     "server is paused)"),
    ('[[container]]\nservice = "target"\ndisconnect_at_step = 2\ndisconnect_steps = 1\n',
     "invalid faults: container[0].disconnect_steps = 1: must be 0 for the target (the server does no step while "
     "the target is cut off)"),
    ('[[container]]\nservice = "target"\nkill_at_step = 1\nrestart_after_s = -0.5\n',
     "invalid faults: container[0].restart_after_s = -0.5: must be seconds in [0, 3600]"),
    ('[[container]]\nservice = "target"\nkill_at_step = 1\nrestart_after_s = "soon"\n',
     "invalid faults: container[0].restart_after_s = 'soon': must be seconds in [0, 3600]"),
    ('[[container]]\nservice = "target"\npause_at_step = 1\npause_steps = 0\nrestart_after_s = 1\n',
     "invalid faults: container[0].restart_after_s: starts a killed container again; it needs kill_at_step"),
    ('[container]\nservice = "target"\n', "container must be a list of [[container]] tables"),
    ('[[process]]\nrole = "target"\nkill_at_step = 1\n',
     "[[process]] faults are mts run's (signals to its own processes); under mts compose write [[container]] entries"),
    ('[[contianer]]\nservice = "target"\n', "unknown table 'contianer'; allowed: messages, process, container"),
])
def test_a_bad_container_entry_is_refused_in_one_line(text, message, tmp_path):
    path = _faults(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        read_compose_faults(path, searcher_ids=IDS)
    assert str(info.value) in (message, f"{path}: {message}")


def test_mts_run_refuses_container_faults(tmp_path, cli):
    path = _faults(tmp_path, '[[container]]\nservice = "server"\nkill_at_step = 10\n')
    code, out, err = cli("run", "--quiet", "--no-record", "--out", str(tmp_path / "run"), "--faults", path)
    assert code == 2
    assert err.splitlines() == [f"mts run: {path}: [[container]] faults act on docker containers: they need mts "
                                "compose (mts run takes [[process]] entries)"]
    assert not (tmp_path / "run").exists()


def _swarm(tmp_path: Path) -> cf.Swarm:
    return cf.Swarm(project="mtsfaultsabc", image="mts:local", out=tmp_path / "out", tables=tmp_path / "tables",
                    run_id="compose-1", searcher_ids=IDS, subnet="10.203.7.0/24",
                    server_args=["--set", 'searcher_policy="greedy"', "--seed", "4"], wait_server_s=50.5,
                    wait_target_s=50.5)


def test_the_compose_file_has_a_service_per_searcher_with_its_own_checkpoint(tmp_path):
    doc = yaml.safe_load(cf.swarm_text(_swarm(tmp_path)))
    services = doc["services"]
    assert list(services) == ["server", "target", "searcher-0", "searcher-1", "searcher-2"]
    addresses = [s["networks"]["mts"]["ipv4_address"] for s in services.values()]
    assert addresses == [f"10.203.7.{10 + k}" for k in range(5)]
    assert doc["networks"]["mts"] == {"name": "mtsfaultsabc-net", "ipam": {"config": [{"subnet": "10.203.7.0/24"}]}}
    assert list(doc["volumes"]) == ["state"]
    for name, service in services.items():
        assert service["container_name"] == f"mtsfaultsabc-{name}"
        assert service["restart"] == "no"  # docker kill is final for every policy: mts compose starts it again
        assert f"{tmp_path / 'out'}:/out" in service["volumes"] and "state:/state" in service["volumes"]
        sh, flag, command = service["command"]
        assert (sh, flag) == ("sh", "-c")
        assert f"--checkpoint /state/{name}.json" in command and f"[ -f /state/{name}.json ]" in command
        assert 'exec "$$@" --resume' in command  # $ escaped from compose's interpolation
    assert "--id 1 " in services["searcher-1"]["command"][2]
    server = services["server"]["command"][2]
    assert "--status" in server and "--wait-target-s 50.5" in server and "'searcher_policy=\"greedy\"'" in server
    assert all("--wait-server-s 50.5" in services[m]["command"][2] for m in ("target", "searcher-0"))
    assert not any("--record" in service["command"][2] for service in services.values())


def test_a_recording_swarm_has_every_role_record_into_the_run_directory(tmp_path):
    """With ``record``, each role writes its part of the recording under /out (the run directory): the same run id
    gives them the same recording id, and a container started again writes a part of its own."""
    from dataclasses import replace

    argvs = cf.role_argvs(replace(_swarm(tmp_path), record=True))
    assert list(argvs) == ["server", "target", "searcher-0", "searcher-1", "searcher-2"]
    for argv in argvs.values():
        k = argv.index("--record")
        assert argv[k + 1] == "/out" and argv[argv.index("--run-id") + 1] == "compose-1"


@pytest.mark.integration
def test_the_start_command_resumes_once_the_checkpoint_is_there(tmp_path):
    checkpoint = tmp_path / "state" / "searcher-1.json"
    command = cf.role_command(["echo", "mts-searcher", "--id", "1", "--set", 'a="b c"'], str(checkpoint))

    def start() -> str:
        return subprocess.run(["sh", "-c", command], capture_output=True, text=True, check=True).stdout

    assert start() == 'mts-searcher --id 1 --set a="b c"\n'
    checkpoint.parent.mkdir()
    checkpoint.write_text("{}")
    assert start() == 'mts-searcher --id 1 --set a="b c" --resume\n'


@pytest.mark.integration
def test_mts_compose_without_docker_is_one_line_and_exit_code_2(tmp_path):
    env = {**os.environ, "PATH": str(tmp_path / "empty")}
    run = subprocess.run([sys.executable, "-m", "common.cli", "compose", "--out", str(tmp_path / "run")],
                         capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 2
    assert run.stderr.splitlines() == [
        "mts compose: no docker command on this machine: mts compose needs a Docker engine and docker-compose"]


def test_mts_compose_refuses_a_folder_that_holds_something(tmp_path, cli):
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "trace.jsonl").write_text("")
    code, _, err = cli("compose", "--out", str(tmp_path / "run"))
    assert code == 2
    assert err.splitlines() == [f"mts compose: invalid --out {tmp_path / 'run'}: the folder is not empty (give a new "
                                "or empty one)"]


def test_the_containers_install_the_plugins_before_their_role(tmp_path):
    """--plugin PATH: each container installs the mounted wheels offline before its role starts."""
    wheels = (tmp_path / "mts_sweep-0.1.0-py3-none-any.whl", tmp_path / "dodge-0.1-py3-none-any.whl")
    swarm = cf.Swarm(**{**_swarm(tmp_path).__dict__, "plugins": wheels})
    services = yaml.safe_load(cf.swarm_text(swarm))["services"]
    for service in services.values():
        assert f"{wheels[0]}:/plugins/{wheels[0].name}:ro" in service["volumes"]
        command = service["command"][2]
        install = ("pip install --quiet --no-deps --no-index /plugins/mts_sweep-0.1.0-py3-none-any.whl "
                   "/plugins/dodge-0.1-py3-none-any.whl && ")
        assert command.startswith(install) and "exec" in command[len(install):]
    plain = yaml.safe_load(cf.swarm_text(_swarm(tmp_path)))["services"]
    assert not any("/plugins" in service["command"][2] for service in plain.values())


def test_every_role_gets_the_log_level_of_mts_run_and_mts_compose(tmp_path):
    """--log-level reaches every role: in mts compose's containers and in mts run's processes."""
    from common.runtime.launcher import Launcher

    argvs = cf.role_argvs(cf.Swarm(**{**_swarm(tmp_path).__dict__, "log_level": "debug"}))
    assert all(argv[argv.index("--log-level") + 1] == "debug" for argv in argvs.values())
    launcher = Launcher(out=tmp_path / "run", run_id="run-1", config_argv=[], searcher_ids=[0], listen="tcp/x:1",
                        faults=None, join_timeout_s=1.0, log_level="warning")
    role = launcher._role("searcher", 0, "searcher", ["--id", "0"])
    assert role.argv[role.argv.index("--log-level") + 1] == "warning"
