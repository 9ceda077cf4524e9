"""The faults file's parsing at the edges and the one fault schedule both executors run (common.runtime.schedule):
tables of steps -> what the executor is asked to do, without processes or containers."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from common.contract.faultsfile import ContainerFault, ProcessFault, read_compose_faults, read_run_faults
from common.errors import ConfigError
from common.runtime.args import add_endpoint_args, endpoints_of
from common.runtime.schedule import container_schedule, process_schedule


class Recorder:
    """An executor that writes down what it is asked to do; ``down`` names the targets that cannot take a fault,
    ``counting`` maps a fault's place to the step its steps count from (missing: not known yet)."""

    def __init__(self, *, counting=None):
        self.calls: list[tuple] = []
        self.down: set[str] = set()
        self.counting = counting

    def can_take(self, fault):
        return fault.of not in self.down

    def begin(self, fault, t):
        self.calls.append((t, "begin", fault.kind, fault.of))

    def again(self, fault, t):
        self.calls.append((t, "again", fault.kind, fault.of))

    def counts_from(self, fault, t):
        return fault.at_step if self.counting is None else self.counting.get(fault.n)

    def end(self, fault, t):
        self.calls.append((t, "end", fault.kind, fault.of))


def _run(schedule, executor, steps):
    for t in steps:
        schedule.step(t, executor)
    return executor.calls


def test_a_process_entry_is_its_kill_stall_pause_and_partition_in_that_order():
    entries = [ProcessFault(role="searcher", id=1, kill_at_step=4, restart_after_s=0.5),
               ProcessFault(role="target", stall_ms=40, stall_from_step=1),
               ProcessFault(role="server", pause_at_step=2, pause_steps=0, partition_at_step=2, partition_ms=250)]
    schedule = process_schedule(entries)
    assert [(f.of, f.kind, f.at_step, f.steps, f.seconds) for f in schedule.faults] == [
        ("searcher 1", "kill", 4, None, 0.5), ("target", "stall", 1, None, 0.04),
        ("server", "pause", 2, 0, None), ("server", "partition", 2, None, 0.25)]
    assert _run(schedule, Recorder(), range(0, 6)) == [
        (1, "begin", "stall", "target"),
        (2, "again", "stall", "target"),
        (2, "begin", "pause", "server"), (2, "end", "pause", "server"),  # 0 steps: resumed at once
        (2, "begin", "partition", "server"),
        (3, "again", "stall", "target"),
        (4, "begin", "kill", "searcher 1"), (4, "again", "stall", "target"),
        (5, "again", "stall", "target"),
    ]


def test_a_pause_ends_its_steps_after_the_step_it_counts_from_and_a_late_step_catches_up():
    schedule = process_schedule([ProcessFault(role="target", pause_at_step=3, pause_steps=2)])
    # the server's status lines can skip steps (a launcher busy elsewhere): what is due is done at the next one
    assert _run(schedule, Recorder(), [0, 4, 5, 9, 10]) == [(4, "begin", "pause", "target"),
                                                          (5, "end", "pause", "target")]


def test_the_faults_of_a_process_that_cannot_take_them_wait_for_it():
    schedule = process_schedule([ProcessFault(role="searcher", id=2, pause_at_step=1, pause_steps=1)])
    executor = Recorder()
    executor.down.add("searcher 2")  # killed, its restart not done yet
    assert _run(schedule, executor, [1, 2]) == []
    executor.down.clear()
    assert _run(schedule, executor, [3]) == [(3, "begin", "pause", "searcher 2"), (3, "end", "pause", "searcher 2")]


def test_a_container_faults_steps_count_from_the_step_its_executor_names():
    schedule = container_schedule([ContainerFault(service="searcher-0", kind="disconnect", at_step=2, steps=3),
                                   ContainerFault(service="server", kind="kill", at_step=5, restart_after_s=1.0)])
    counting: dict[int, int] = {}
    executor = Recorder(counting=counting)
    assert _run(schedule, executor, [1, 2, 3, 4, 5]) == [(2, "begin", "disconnect", "searcher-0"),
                                                         (5, "begin", "kill", "server")]
    assert [f.of for f in schedule.under_way()] == ["searcher-0"]
    counting[0] = 6  # it settled at step 6: its 3 steps end at step 9
    assert _run(schedule, executor, [6, 8, 9, 10])[2:] == [(9, "end", "disconnect", "searcher-0")]
    assert schedule.under_way() == []


def _file(tmp_path, text: str) -> str:
    path = tmp_path / "faults.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize(("text", "message"), [
    ("messages = 3\n", "messages must be a table of [messages.<channel>] tables"),
    ("process = [1]\n", "process[0]: must be a table"),
    ('[[process]]\nrole = "searcher"\nid = 7\nkill_at_step = 1\n',
     "invalid faults: process id 7 is not a searcher of the run (ids [0, 1])"),
    ('[[container]]\nservice = "server"\nkill_at_step = 1\n',
     "[[container]] faults act on docker containers: they need mts compose (mts run takes [[process]] entries)"),
    ('[[process]]\nrole = "robot"\n', "invalid faults: process[0].role = 'robot': must be one of server, searcher, "
                                       "target, router"),
    ('[[process]]\nrole = "router"\nkill_at_step = 1\n',
     "invalid faults: process[0].host = None: a router entry needs the name of its host (mts run --hosts)"),
    ('[[process]]\nrole = "router"\nhost = "b"\npartition_at_step = 1\npartition_ms = 5\n',
     "invalid faults: process[0].partition_at_step: a router is killed or paused, no more"),
])
def test_mts_runs_faults_are_refused_in_one_line(tmp_path, text, message):
    path = _file(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        read_run_faults(path, searcher_ids=[0, 1])
    assert str(info.value) in (message, f"{path}: {message}")


def test_parsed_faults_are_frozen(tmp_path):
    faults = read_compose_faults(_file(tmp_path, '[messages.sense]\ndrop = 0.2\n[[container]]\nservice = "target"\n'
                                                 'kill_at_step = 3\n'), searcher_ids=[0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        faults.containers[0].at_step = 4
    with pytest.raises(TypeError):
        faults.messages["belief"] = faults.messages["sense"]


def test_a_mts_run_faults_file_with_a_bad_value_is_exit_code_2(tmp_path, cli):
    path = _file(tmp_path, '[[process]]\nrole = "target"\nkill_at_step = -1\n')
    code, _, err = cli("run", "--quiet", "--no-record", "--out", str(tmp_path / "run"), "--faults", path)
    assert (code, err.splitlines()) == (2, ["mts run: invalid faults: process[0].kill_at_step = -1: must be an "
                                            "integer >= 0"])
    assert not (tmp_path / "run").exists()


def _args(*argv: str, server: bool) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_endpoint_args(parser, server=server)
    return parser.parse_args(list(argv))


def test_the_endpoints_are_built_once_and_the_namespace_is_left_alone():
    member = _args(server=False)
    endpoints = endpoints_of(member, server=False)
    assert (endpoints.connect, endpoints.listen, endpoints.link, endpoints.mode) == (
        ("tcp/127.0.0.1:7447",), (), "auto", "peer")
    assert member.connect == []  # not rewritten in place
    assert endpoints_of(_args("--link", "client", server=False), server=False).mode == "client"
    server = _args("--secure", "/creds", "--listen", "tcp/0.0.0.0:7447", server=True)
    endpoints = endpoints_of(server, server=True)
    assert (endpoints.listen, endpoints.connect, endpoints.secure) == (("tls/0.0.0.0:7447",), (), "/creds")
    assert server.listen == ["tcp/0.0.0.0:7447"]
    assert endpoints_of(_args(server=True), server=True).listen == ("tcp/127.0.0.1:7447",)
    with pytest.raises(dataclasses.FrozenInstanceError):
        endpoints.listen = ()
