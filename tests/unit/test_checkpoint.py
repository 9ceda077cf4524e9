"""Checkpoints (common/runtime/checkpoint.py): a model restored from its file goes on exactly as if never stopped."""

from __future__ import annotations

import json

import pytest

from common.contract.trace import dumps
from common.errors import ConfigError
from common.model.agents import SearcherModel
from common.model.rng import streams
from common.model.sim import Simulation
from common.runtime.checkpoint import (
    SearcherCheckpoint,
    SentReport,
    ServerCheckpoint,
    TargetCheckpoint,
    load_checkpoint,
    read_checkpoint,
    restoring,
    write_checkpoint,
)


def _restarted_searcher(sim: Simulation, sid: int, path) -> SearcherModel:
    """A new process's searcher ``sid``: fresh streams from the seed, then the checkpoint of the old one."""
    write_checkpoint(path, {"role": "searcher", "id": sid, "run_id": "r", "state": sim.searchers[sid].state()})
    config = sim.config
    rngs = streams(config["seed"], [s["id"] for s in config["searchers"]])
    fresh = SearcherModel(config=config, searcher_id=sid, policy_rng=rngs.searcher_policy[sid],
                          sensor_rng=rngs.searcher_sensor[sid])
    fresh.restore(read_checkpoint(path, role="searcher", node_id=sid, run_id="r")["state"])
    return fresh


@pytest.mark.parametrize("policy", ["lookahead", "greedy", "max_coverage"])
def test_a_searcher_restored_from_its_checkpoint_changes_nothing(policy, tiny_config, value_for, tmp_path):
    config = tiny_config(f'searcher_policy="{policy}"', "searchers.count=3", "max_steps=25", "alpha=0.01", seed=3)
    value = value_for(config)
    plain = [dumps(r) for r in Simulation(config, value).records()]
    sim = Simulation(config, value)
    lines = []
    for t, record in enumerate(sim.records()):
        lines.append(dumps(record))
        if t in (4, 11):  # "killed" after step t and restarted from the checkpoint of its end
            sim.searchers[1] = _restarted_searcher(sim, 1, tmp_path / "searcher-1.json")
    assert len(plain) > 12
    assert lines == plain
    # the control: a searcher restarted with fresh streams and no checkpoint changes the run
    sim = Simulation(config, value)
    rngs = streams(config["seed"], [0, 1, 2])
    lines = []
    for t, record in enumerate(sim.records()):
        lines.append(dumps(record))
        if t == 4:
            position = sim.searchers[1].position
            sim.searchers[1] = SearcherModel(config=config, searcher_id=1, policy_rng=rngs.searcher_policy[1],
                                             sensor_rng=rngs.searcher_sensor[1])
            sim.searchers[1].position = position
    assert lines != plain


def test_the_server_and_target_restored_from_their_checkpoints_change_nothing(tiny_config, value_for, tmp_path):
    """ServerModel and TargetModel state through a checkpoint file, into fresh models, mid-run."""
    config = tiny_config('target_policy="learned"', "searchers.count=2", "max_steps=25", "alpha=0.01", seed=5)
    value = value_for(config)
    plain = [dumps(r) for r in Simulation(config, value).records()]

    def restarted(*, restore: bool) -> list[str]:
        sim = Simulation(config, value)
        lines = []
        for t, record in enumerate(sim.records()):
            lines.append(dumps(record))
            if t == 6:
                write_checkpoint(tmp_path / "s.json", {"role": "server", "id": None, "run_id": "r",
                                                        "server": sim.server.state(), "target": sim.target.state()})
                state = read_checkpoint(tmp_path / "s.json", role="server", run_id="r")
                fresh = Simulation(config, value)  # new models: start state, fresh streams
                fresh.server.restore(state["server"])
                if restore:
                    fresh.target.restore(state["target"])
                sim.server, sim.target = fresh.server, fresh.target
        return lines

    assert len(plain) > 7 and restarted(restore=True) == plain
    assert restarted(restore=False) != plain  # the control: a target started afresh changes the run


def test_a_checkpoint_is_replaced_whole(tmp_path):
    path = tmp_path / "c.json"
    write_checkpoint(path, {"role": "searcher", "id": 2, "run_id": "r", "t": 1})
    write_checkpoint(path, {"role": "searcher", "id": 2, "run_id": "r", "t": 2})
    assert read_checkpoint(path, role="searcher", node_id=2, run_id="r")["t"] == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.json"]  # no temporary file left


@pytest.mark.parametrize("content, match", [
    (None, "no checkpoint at"),
    ("{not json", "cannot read the checkpoint"),
    (json.dumps({"version": 99, "role": "searcher", "id": 2, "run_id": "r"}), "not an mts checkpoint of version 1"),
    (json.dumps([1, 2]), "not an mts checkpoint"),
    (json.dumps({"version": 1, "role": "searcher", "id": 3, "run_id": "r"}), "checkpoint of searcher 3 in run r"),
    (json.dumps({"version": 1, "role": "searcher", "id": 2, "run_id": "other"}), "in run other, not of searcher 2"),
])
def test_a_bad_checkpoint_is_one_clear_error(content, match, tmp_path):
    path = tmp_path / "c.json"
    if content is not None:
        path.write_text(content)
    with pytest.raises(ConfigError, match=match):
        read_checkpoint(path, role="searcher", node_id=2, run_id="r")


@pytest.mark.parametrize("fields, match", [
    ({"run_id": "r"}, "field 't' is missing or not a int"),
    ({"run_id": "r", "t": "3"}, "field 't' is missing or not a int"),
    ({"run_id": "r", "t": True}, "field 't' is missing or not a int"),
    ({"run_id": "r", "t": 3, "model": [1]}, "field 'model' is missing or not a dict"),
])
def test_a_checkpoint_missing_its_fields_is_one_clear_error(fields, match, tmp_path):
    path = tmp_path / "c.json"
    write_checkpoint(path, {"role": "target", "id": None, **fields})
    with pytest.raises(ConfigError, match=match):
        read_checkpoint(path, role="target", run_id="r", fields={"t": int, "model": dict})


def test_a_state_that_does_not_fit_is_one_clear_error(tiny_config, value_for, tmp_path):
    config = tiny_config(seed=1)
    sim = Simulation(config, value_for(config))
    state = sim.searchers[0].state()
    with pytest.raises(ConfigError, match=r"c.json holds a state that does not fit this run: KeyError"), \
            restoring(tmp_path / "c.json"):
            sim.searchers[0].restore({k: v for k, v in state.items() if k != "sensor_rng"})
    with pytest.raises(ConfigError, match=r"does not fit this run: (ValueError|TypeError)"), \
            restoring(tmp_path / "c.json"):
            sim.searchers[0].restore({**state, "policy_rng": {"bit_generator": "PCG64", "state": "x"}})


CHECKPOINTS = [
    ServerCheckpoint(run_id="r", t=3, model={"prior": [[0.5]]}, last={0: (3, (1, 2)), 1: (2, (0, 0))},
                     truth_last=(3, (4, 4)), members=(0,), lost=(1,), trace_bytes=120, wall_s=0.5, config_hash="ab"),
    SearcherCheckpoint(run_id="r", id=1, t=3, model={"x": 1}, last_final={0: (3, (1, 2))},
                       reports=(SentReport(t=3, pos=(1, 1), bits=(0, 1), send_to=(0, 2)),)),
    TargetCheckpoint(run_id="r", t=3, model={"x": 1}, positions={2: (1, 1), 3: (1, 2)}),
]


@pytest.mark.parametrize("checkpoint", CHECKPOINTS, ids=lambda c: c.ROLE)
def test_a_checkpoint_is_parsed_back_as_it_was_written(checkpoint, tmp_path):
    path = tmp_path / "c.json"
    write_checkpoint(path, checkpoint)
    assert load_checkpoint(path, type(checkpoint), run_id="r", node_id=checkpoint.id) == checkpoint


@pytest.mark.parametrize(("checkpoint", "change"), [
    (CHECKPOINTS[0], {"last": {"0": [3, 1.5, 2]}}),  # not a cell
    (CHECKPOINTS[0], {"members": ["0"]}),
    (CHECKPOINTS[1], {"reports": {"3": {"pos": [1, 1], "bits": [0, 1]}}}),  # no send_to
    (CHECKPOINTS[2], {"positions": {"2": [1, 1]}}),  # no position of its own step
], ids=["a position", "a member", "a report", "its own step"])
def test_a_checkpoint_that_does_not_parse_is_one_clear_error(checkpoint, change, tmp_path):
    path = tmp_path / "c.json"
    write_checkpoint(path, {**checkpoint.record(), **change})
    with pytest.raises(ConfigError, match=r"c.json holds a state that does not fit this run"):
        load_checkpoint(path, type(checkpoint), run_id="r", node_id=checkpoint.id)
