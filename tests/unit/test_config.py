"""Config (docs/contracts.md, "Config": a contract): every refusal via resolve and via the CLI, and the accepted forms."""

from __future__ import annotations

import pytest

from common.campaign.experiment import default_experiments_dir
from common.contract.configfile import load
from common.errors import ConfigError
from common.model.config import DEFAULTS, belief_model, resolve

# (overrides, key the one-line message must name)
REFUSED = [
    (["searchers.pd=0.5", "searchers.pf=0.5"], "searchers.pf"),
    (["searchers.pd=0.3", "searchers.pf=0.6"], "searchers.pf"),
    (["searchers.pd=1.5"], "searchers.pd"),
    (["searchers.pf=-0.1"], "searchers.pf"),
    (["searchers.count=0"], "searchers.count"),
    (["alpha=0"], "alpha"),
    (["alpha=1"], "alpha"),
    (["alpha=nan"], "alpha"),
    (["beta=1.5"], "beta"),
    (["epsilon=-0.01"], "epsilon"),
    (["xi=1.0"], "xi"),
    (["initial_belief=1.5"], "initial_belief"),
    (["initial_belief=-0.5"], "initial_belief"),
    (["grid=[2,2]", "initial_belief=[[0.5,0.5],[0.5,2.0]]"], "initial_belief[1][1]"),
    (["grid=[2,2]", "initial_belief=[[0.5,0.5]]"], "initial_belief"),
    (["grid=[0,5]"], "grid"),
    (["grid=[]"], "grid"),
    (["grid=[5]"], "grid"),
    (["grid=[5,5,5]"], "grid"),
    (["grid=[5,2.5]"], "grid"),
    (["grid=[true,5]"], "grid"),
    (["grid=5"], "grid"),
    (["sensing_radius=-1"], "sensing_radius"),
    (["searcher_mobility=-1"], "searcher_mobility"),
    (["target_mobility=-2"], "target_mobility"),
    (["max_steps=0"], "max_steps"),
    (["max_steps=true"], "max_steps"),
    (["seed=-1"], "seed"),
    (["negotiation_rounds=-1"], "negotiation_rounds"),
    (["colour=1"], "colour"),
    (["lookahead.depth=2"], "lookahead.depth"),
    (["training.speed=2"], "training.speed"),
    (["network.port=7447"], "network.port"),
    (["searchers.size=3"], "searchers.size"),
    (["lookahead.max_outcomes=0"], "lookahead.max_outcomes"),
    (["training.tolerance=0"], "training.tolerance"),
    (["training.belief_points=1"], "training.belief_points"),
    (["network.deadline_ms=0"], "network.deadline_ms"),
    (['searcher_policy="smart"'], "searcher_policy"),
    (['target_policy="teleport"'], "target_policy"),
    (["searcher_policy=greedyy"], "searcher_policy"),  # a bare word is a string
    (["lookahead=3"], "lookahead"),
    (["searchers=3"], "searchers"),
    (["searchers.each=[{id=0,pd=0.9,pf=0.1},{id=0,pd=0.8,pf=0.2}]"], "searchers.each[1].id"),
    (["searchers.each=[{id=0,pd=0.9}]"], "searchers.each[0]"),
    (["searchers.each=[{id=0,pd=0.9,pf=0.1,range=2}]"], "searchers.each[0].range"),
    (["searchers.each=[{id=0,pd=0.2,pf=0.3}]"], "searchers.each[0].pf"),
    (["searchers.each=[]"], "searchers.each"),
    (["searchers.each=[{id=0,pd=0.9,pf=0.1}]", "searchers.count=2"], "searchers.count"),
    (["searchers.each=[{id=0,pd=0.9,pf=0.1}]", "searchers.pd=0.9"], "searchers.pd"),
    (["belief_model=normalised"], "belief_model"),
    (["belief_model=1"], "belief_model"),
    (["belief_model=categorical", "initial_belief=0"], "initial_belief"),
    (["belief_model=categorical", "grid=[1,2]", "initial_belief=[[0.0,0.0]]"], "initial_belief"),
]

BAD_SET = ["grid", "=5", "a..b=1", "training.=3"]


@pytest.mark.parametrize(("overrides", "key"), REFUSED)
def test_resolve_refuses(overrides, key):
    with pytest.raises(ConfigError) as info:
        resolve(overrides=overrides)
    message = str(info.value)
    assert "\n" not in message
    assert key in message


@pytest.mark.parametrize(("overrides", "key"), REFUSED)
def test_cli_refuses_with_one_line_and_exit_code_2(cli, tmp_path, overrides, key):
    argv = ["sim", "--out", str(tmp_path / "run")]
    for assignment in overrides:
        argv += ["--set", assignment]
    code, out, err = cli(*argv)
    assert code == 2
    assert err.count("\n") == 1 and key in err, err
    assert not (tmp_path / "run" / "trace.jsonl").exists()


@pytest.mark.parametrize("assignment", BAD_SET)
def test_bad_set_syntax(cli, assignment):
    with pytest.raises(ConfigError) as info:
        resolve(overrides=[assignment])
    assert "--set" in str(info.value)
    code, _, err = cli("sim", "--set", assignment)
    assert code == 2 and err.count("\n") == 1 and "--set" in err


def test_set_into_a_non_table(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("grid = [5, 5]\n")
    with pytest.raises(ConfigError, match="grid"):
        load(path, overrides=["grid.rows=3"])


def test_missing_and_invalid_config_file(cli, tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="not found"):
        load(missing)
    code, _, err = cli("sim", "--config", str(missing))
    assert code == 2 and err.count("\n") == 1 and str(missing) in err
    broken = tmp_path / "broken.toml"
    broken.write_text("grid = [5, 5\n")
    code, _, err = cli("sim", "--config", str(broken))
    assert code == 2 and err.count("\n") == 1 and "broken.toml" in err


def test_cli_refuses_a_negative_seed(cli):
    code, _, err = cli("sim", "--seed", "-1")
    assert code == 2 and err.count("\n") == 1 and "seed" in err


# ---------------------------------------------------------------- accepted forms

def test_defaults():
    cfg = resolve()
    assert cfg["grid"] == [10, 10] and cfg["alpha"] == 0.4 and cfg["initial_belief"] == 0.5
    assert cfg["searchers"] == [{"id": k, "pd": 0.8, "pf": 0.1} for k in range(3)]
    assert cfg["searcher_policy"] == "lookahead" and cfg["target_policy"] == "learned"


def test_the_default_belief_model_is_left_out_of_the_resolved_config():
    # a default run's header and a stored campaign's configs are those of the code before the key existed
    assert "belief_model" not in resolve() and belief_model(resolve()) == "bernoulli"
    assert "belief_model" not in resolve(overrides=["belief_model=bernoulli"])
    cat = resolve(overrides=["belief_model=categorical"])
    assert cat["belief_model"] == "categorical" and belief_model(cat) == "categorical"
    assert resolve(cat) == cat  # a header's config fed back in


def test_resolved_config_does_not_alias_the_defaults():
    cfg = resolve()
    cfg["grid"][0] = 3
    cfg["training"]["episodes"] = 1
    assert resolve()["grid"] == [10, 10] and DEFAULTS["grid"] == [10, 10]
    assert resolve()["training"]["episodes"] == DEFAULTS["training"]["episodes"]


def test_set_overrides_and_seed():
    cfg = resolve(overrides=["grid=[5,5]", "searchers.count=4", "searcher_policy=greedy", "alpha=0.3"], seed=7)
    assert cfg["grid"] == [5, 5] and cfg["seed"] == 7 and cfg["alpha"] == 0.3
    assert cfg["searcher_policy"] == "greedy"
    assert [s["id"] for s in cfg["searchers"]] == [0, 1, 2, 3]


def test_toml_file_with_heterogeneous_searchers(tmp_path):
    path = tmp_path / "team.toml"
    path.write_text(
        'grid = [6, 4]\nsearcher_policy = "max_coverage"\n\n[training]\nepisodes = 2\n\n'
        "[[searchers.each]]\nid = 7\npd = 0.9\npf = 0.05\n\n"
        "[[searchers.each]]\nid = 2\npd = 0.7\npf = 0.2\n"
    )
    cfg = load(path, overrides=["max_steps=9"])
    assert cfg["grid"] == [6, 4] and cfg["max_steps"] == 9 and cfg["training"]["episodes"] == 2
    assert cfg["training"]["steps"] == DEFAULTS["training"]["steps"]
    assert cfg["searchers"] == [{"id": 2, "pd": 0.7, "pf": 0.2}, {"id": 7, "pd": 0.9, "pf": 0.05}]


def test_resolved_list_form_round_trips():
    cfg = resolve(overrides=["searchers.each=[{id=3,pd=0.9,pf=0.0},{id=1,pd=1.0,pf=0.2}]", "grid=[2,3]",
                             "initial_belief=[[0.0,1.0,0.5],[0.25,0.5,1]]"])
    assert cfg["initial_belief"] == [[0.0, 1.0, 0.5], [0.25, 0.5, 1.0]]
    again = resolve(cfg)  # the trace header's config fed back in
    assert again == cfg


def test_cli_accepts_a_heterogeneous_team(cli, tmp_path):
    path = tmp_path / "team.toml"
    path.write_text(
        'grid = [4, 4]\nmax_steps = 5\nsearcher_policy = "greedy"\n'
        "[training]\nepisodes = 1\nsteps = 2\nbelief_points = 5\n"
        "[[searchers.each]]\nid = 0\npd = 0.9\npf = 0.05\n"
        "[[searchers.each]]\nid = 1\npd = 0.7\npf = 0.2\n"
    )
    code, _, err = cli("sim", "--config", str(path), "--out", str(tmp_path / "run"), "--quiet", "--seed", "3")
    assert code == 0, err
    assert (tmp_path / "run" / "trace.jsonl").exists()


def test_cli_set_grid_and_count(cli, tmp_path):
    from common.contract.trace import read_trace

    out = tmp_path / "run"
    code, _, err = cli("sim", "--set", "grid=[5,5]", "--set", "searchers.count=4", "--set", "max_steps=3",
                       "--set", "searcher_policy=greedy", "--set", "training.episodes=1", "--set", "training.steps=2",
                       "--set", "training.belief_points=5", "--out", str(out), "--quiet")
    assert code == 0, err
    header, steps, _ = read_trace(out / "trace.jsonl")
    assert header["config"]["grid"] == [5, 5] and len(header["config"]["searchers"]) == 4
    assert len(steps[0]["searchers"]) == 4


def test_toml_file_with_duplicate_searcher_ids(cli, tmp_path):
    path = tmp_path / "dup.toml"
    path.write_text("[[searchers.each]]\nid = 1\npd = 0.9\npf = 0.1\n\n[[searchers.each]]\nid = 1\npd = 0.8\npf = 0.2\n")
    with pytest.raises(ConfigError, match=r"searchers\.each\[1\]\.id"):
        load(path)
    code, _, err = cli("sim", "--config", str(path))
    assert code == 2 and err.count("\n") == 1 and "searchers.each[1].id" in err


def test_a_campaign_file_of_one_scenario_is_that_scenarios_config(cli, tmp_path):
    e1 = default_experiments_dir() / "E1.toml"
    config = load(e1)
    assert (config["grid"], config["searchers"][0]["pf"], config["target_policy"]) == ([10, 10], 0.1, "learned")
    assert load(e1, overrides=["max_steps=7"])["max_steps"] == 7


def test_a_campaign_file_of_several_scenarios_is_refused_in_one_line(cli, tmp_path):
    with pytest.raises(ConfigError, match=r"E2.toml is a campaign file with 9 scenarios .*run `mts campaign E2`"):
        load(default_experiments_dir() / "E2.toml")
    code, _, err = cli("sim", "--config", str(default_experiments_dir() / "E2.toml"), "--out", str(tmp_path / "x"))
    assert code == 2 and err.count("\n") == 1 and "mts campaign E2" in err
