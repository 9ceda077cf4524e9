"""Policies as plug-ins (docs/policies.md): the protocol, the registry, the errors, locality."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import numpy as np
import plugin_policies
import pytest

from common.contract import plugins
from common.errors import ConfigError, ModelError
from common.model import protocol
from common.model.agents import SearcherModel, target_reads
from common.model.config import SEARCHER_POLICIES, TARGET_POLICIES, resolve
from common.model.neighbours import radii_of
from common.model.policies import SEARCHER_CLASSES, TARGET_CLASSES
from common.model.rng import streams
from common.model.sim import Simulation

ROOT = Path(__file__).resolve().parents[2]


def _run(config, value):
    return list(Simulation(config, value).records())


def test_every_built_in_is_a_class_of_the_protocol():
    assert tuple(SEARCHER_CLASSES) == SEARCHER_POLICIES and tuple(TARGET_CLASSES) == TARGET_POLICIES
    for name, cls in SEARCHER_CLASSES.items():
        assert protocol.check_policy_class("searcher", cls) is cls, name
    for name, cls in TARGET_CLASSES.items():
        assert protocol.check_policy_class("target", cls) is cls, name


def test_a_plugin_by_module_and_class_decides(tiny_config, value_for):
    config = tiny_config('searcher_policy="plugin_policies:Stay"', "max_steps=8", "alpha=1e-6")
    steps = [r for r in _run(config, value_for(config)) if r["type"] == "step"]
    assert len(steps) == 8
    starts = [e["pos"] for e in steps[0]["searchers"]]
    assert all([e["pos"] for e in s["searchers"]] == starts for s in steps)


def test_the_view_holds_what_protocol_v2_delivers(tiny_config, value_for):
    """The window of the belief radius and the neighbours within the decision radius, nothing more."""
    config = tiny_config('searcher_policy="plugin_policies:Recorder"', "grid=[9,9]", "searchers.count=3",
                         "max_steps=4", "alpha=1e-6")
    decision, belief = radii_of(config)
    assert (decision, belief) == (5, 4)  # the lookahead's, by default
    plugin_policies.VIEWS.clear()
    _run(config, value_for(config))
    assert len(plugin_policies.VIEWS) == 3 * 3
    for _, view in plugin_policies.VIEWS:
        (r, c), (r0, c0) = view.position, view.origin
        rows, cols = view.prior.shape
        assert (r0, c0) == (max(r - belief, 0), max(c - belief, 0))
        assert (r0 + rows, c0 + cols) == (min(r + belief + 1, 9), min(c + belief + 1, 9))
        assert not view.prior.flags.writeable
        assert all(max(abs(q[0] - r), abs(q[1] - c)) <= decision for q in view.neighbours.values())
        assert view.position in view.moves and view.round == 0


def test_a_plugin_gives_its_own_radii(tiny_config):
    config = tiny_config('searcher_policy="plugin_policies:Loner"')
    assert radii_of(config) == (-1, 0)


def test_an_entry_point_names_a_plugin(tiny_config, monkeypatch):
    point = metadata.EntryPoint(name="stay-here", value="plugin_policies:Stay", group="mts.searcher_policies")
    monkeypatch.setattr(plugins.metadata, "entry_points", lambda group: [point] if group == point.group else [])
    config = tiny_config('searcher_policy="stay-here"')
    model = SearcherModel(config=config, searcher_id=0, policy_rng=np.random.default_rng(0),
                          sensor_rng=np.random.default_rng(1))
    assert isinstance(model.impl, plugin_policies.Stay)


@pytest.mark.parametrize(("name", "why"), [
    ("no_such_module:Sweep", "cannot import no_such_module"),
    ("plugin_policies:Nothing", "module plugin_policies has no Nothing"),
    ("plugin_policies:NoDecide", "has no method decide(view, rng)"),
    ("plugin_policies:VIEWS", "it is a list, not a class"),
    ("sweeep", "no installed package registers it under the entry point group mts.searcher_policies"),
])
def test_a_bad_searcher_policy_is_one_line_naming_it(tiny_config, name, why):
    with pytest.raises(ConfigError) as info:
        tiny_config(f'searcher_policy="{name}"')
    message = str(info.value)
    assert "\n" not in message and f"searcher_policy = {name!r}" in message and why in message


def test_a_bad_target_policy_is_refused(tiny_config):
    with pytest.raises(ConfigError, match="reads = \\('truth',\\): must be a tuple of prior, positions"):
        tiny_config('target_policy="plugin_policies:BadReads"')


def test_the_cli_exits_2_on_a_bad_policy(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "common.cli", "sim", "--set", 'searcher_policy="nope.sweep:Sweep"',
                           "--out", str(tmp_path / "run")], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          check=False)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()] and "nope.sweep:Sweep" in proc.stderr


def test_an_infeasible_move_is_refused_and_counted(tiny_config):
    config = tiny_config('searcher_policy="plugin_policies:OffGrid"')
    rngs = streams(0, [0, 1, 2])
    model = SearcherModel(config=config, searcher_id=0, policy_rng=rngs.searcher_policy[0],
                          sensor_rng=rngs.searcher_sensor[0])
    start = model.position
    model.begin_step(prior=np.full((5, 5), 0.5), pi=np.full((3, 3), 1 / 9), others_prev={})
    assert model.propose({}) == start
    assert model.refused_moves == 1 and "OffGrid" in model.refusal and "is refused" in model.refusal


def test_an_infeasible_move_stops_the_sim(tiny_config, value_for):
    config = tiny_config('searcher_policy="plugin_policies:OffGrid"')
    with pytest.raises(ModelError, match="not one of its feasible moves"):
        _run(config, value_for(config))


def test_numpy_integers_are_the_same_move(tiny_config, value_for):
    config = tiny_config('searcher_policy="plugin_policies:AsList"', "max_steps=6", "alpha=1e-6")
    records = _run(config, value_for(config))
    json.dumps(records)  # plain ints all the way to the trace
    assert len({tuple(tuple(e["pos"]) for e in r["searchers"]) for r in records if r["type"] == "step"}) > 1


def test_a_target_plugin_reads_only_what_it_asks_for(tiny_config, value_for):
    config = tiny_config('target_policy="plugin_policies:Dodge"', "max_steps=5", "alpha=1e-6")
    assert target_reads(config) == ("positions",)
    plugin_policies.Dodge.seen.clear()
    _run(config, value_for(config))
    assert len(plugin_policies.Dodge.seen) == 4
    assert all(view.prior is None and len(view.searchers) == 3 for view in plugin_policies.Dodge.seen)


def test_the_random_searcher_walks(tiny_config, value_for):
    config = tiny_config('searcher_policy="random"', "max_steps=10", "alpha=1e-6")
    assert radii_of(config) == (-1, 0)
    steps = [r for r in _run(config, value_for(config)) if r["type"] == "step"]
    assert len({tuple(tuple(e["pos"]) for e in s["searchers"]) for s in steps}) > 3


def test_without_a_finder_only_the_syntax_is_checked(monkeypatch):
    monkeypatch.setattr(protocol, "_finder", [])
    monkeypatch.setattr(protocol, "_found", {})
    assert resolve(overrides=['searcher_policy="pkg.mod:Cls"'])["searcher_policy"] == "pkg.mod:Cls"
    with pytest.raises(ConfigError, match="not built in, and not a module:Class"):
        resolve(overrides=['searcher_policy="smart"'])
    with pytest.raises(ConfigError, match="no plug-in finder is installed"):
        protocol.plugin_class("searcher", "pkg.mod:Cls")
