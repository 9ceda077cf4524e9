"""The server's membership (server/membership.py) as tables: the events in, the state and the outcome out."""

from __future__ import annotations

import pytest

from common.contract.messages import JoinRequest
from common.errors import RunError
from server.membership import Membership

IDS = [0, 1, 2]


def tok(sid, t=-1):
    return ("token", sid, True, t)


def gone(sid, t=3):
    return ("token", sid, False, t)


def join(sid, t=3, asker=None):
    return ("join", JoinRequest(role="searcher", id=sid, asker=asker), t)


STEP, FINISH = ("step",), ("finish",)


def play(events, **kwargs) -> tuple[Membership, list]:
    members = Membership(IDS, **kwargs)
    outcomes = []
    for event in events:
        match event:
            case ("token", sid, alive, t):
                outcomes.append(members.searcher_token(sid, alive=alive, t=t))
            case ("target", alive, t, truth_in):
                outcomes.append(members.target_token(alive=alive, t=t, now=1.0, truth_in=truth_in))
            case ("join", request, t):
                outcomes.append(members.join(request, t=t))
            case ("step",):
                members.next_step()
            case ("finish",):
                members.finishing = True
    return members, outcomes


def state(members: Membership) -> dict:
    return {name: sorted(getattr(members, name)) for name in ("alive", "lost", "back", "rejoining")
            if getattr(members, name)}


@pytest.mark.parametrize(("events", "expected", "said"), [
    pytest.param([tok(0), tok(1)], {"alive": [0, 1]}, None, id="a token makes a member"),
    pytest.param([tok(0), gone(0)], {"lost": [0]}, "searcher 0 lost (liveliness token gone) at step 3",
                 id="a token gone: lost"),
    pytest.param([tok(0), gone(0), tok(0)], {"lost": [0], "back": [0]}, "counted from step 0 on",
                 id="its token back: back, not yet a member"),
    pytest.param([tok(0), gone(0), tok(0), STEP], {"alive": [0]}, "counted from step 0 on",
                 id="back: a member from the next step"),
    pytest.param([tok(0), gone(0), tok(0), gone(0)], {"lost": [0]}, None, id="gone again before it: lost"),
    pytest.param([tok(0), gone(0), join(0), tok(0, t=3)], {"lost": [0], "back": [0]},
                 "searcher 0 joined again; it is counted from step 4 on", id="a restarted one joins again"),
    pytest.param([tok(0), gone(0), join(0)], {"lost": [0], "rejoining": [0]}, "searcher 0 lost",
                 id="joined again, its token not yet seen: rejoining"),
    pytest.param([tok(0), gone(0), FINISH, tok(0)], {"alive": [0], "lost": [0]}, None,
                 id="finishing: a token back is not counted back (only waited for to go)"),
    pytest.param([tok(0), FINISH, gone(0)], {"lost": [0]}, None, id="finishing: a token gone is said nothing of"),
])
def test_searcher_tokens(events, expected, said):
    members, outcomes = play(events)
    assert state(members) == expected
    last = [o for o in outcomes if not isinstance(o, tuple)][-1]  # of the last token
    assert last.log is None if said is None else said in last.log


def test_a_token_of_an_unknown_searcher_is_rejected():
    members, [outcome] = play([tok(7)])
    assert outcome.reject == "liveliness token of unknown searcher 7" and state(members) == {}


@pytest.mark.parametrize(("events", "alive", "expected"), [
    pytest.param([], True, (None, False), id="first token: nothing to say"),
    pytest.param([("target", False, 4, False)], True, ("the target is back at step 4; broadcasting b(4) again", True),
                 id="back without its truth: sent b(t) again"),
    pytest.param([("target", False, 4, True)], False, ("the target's liveliness token is gone at step 4", False),
                 id="gone"),
])
def test_target_tokens(events, alive, expected):
    members, _ = play([("target", True, -1, False), *events])
    truth_in = not expected[1]
    outcome = members.target_token(alive=alive, t=4, now=2.0, truth_in=truth_in)
    assert (outcome.log, outcome.rebroadcast) == expected
    assert members.target_alive == alive


@pytest.mark.parametrize(("before", "asked", "t", "expected"), [
    pytest.param([], JoinRequest(role="searcher", id=None, asker="a"), -1, (0, None), id="the first free id"),
    pytest.param([join(None, -1, "a")], JoinRequest(role="searcher", id=None, asker="a"), -1, (0, None),
                 id="asked again by the same process: the same id"),
    pytest.param([join(None, -1, "a")], JoinRequest(role="searcher", id=None, asker="b"), -1, (1, None),
                 id="another process: the next id"),
    pytest.param([join(1, -1, "a")], JoinRequest(role="searcher", id=1, asker="b"), -1,
                 (None, "searcher 1 cannot join now (taken, lost, or the run has started)"), id="taken"),
    pytest.param([], JoinRequest(role="searcher", id=7), -1,
                 (None, "searcher id 7 is not in the run's config (ids [0, 1, 2])"), id="not in the run"),
    pytest.param([], JoinRequest(role="searcher", id=2), 0,
                 (None, "searcher 2 cannot join now (taken, lost, or the run has started)"), id="the run has started"),
    pytest.param([tok(2), gone(2)], JoinRequest(role="searcher", id=2), 3, (2, None), id="a lost one joins again"),
    pytest.param([join(0, -1), join(1, -1), join(2, -1)], JoinRequest(role="searcher", id=None), -1,
                 (None, "no free searcher id in this run"), id="no free id"),
    pytest.param([("target", True, -1, False)], JoinRequest(role="target", id=None), -1,
                 (None, "a target is already in this run"), id="a second target"),
    pytest.param([], JoinRequest(role="target", id=None), -1, (0, None), id="the target"),
])
def test_joins(before, asked, t, expected):
    members, _ = play(before)
    assert members.join(asked, t=t) == expected


def test_a_resumed_servers_members_join_again_and_the_others_stay_lost():
    members = Membership(IDS, awaited=(0, 1), lost=(2,))
    assert members.join(JoinRequest(role="searcher", id=0), t=5) == (0, None)  # a member of the step it redoes
    assert members.join(JoinRequest(role="searcher", id=2), t=5) == (2, None)  # lost: it joins again
    assert members.rejoining == {2}


@pytest.mark.parametrize(("alive", "target", "expected", "started"), [
    pytest.param({0, 1, 2}, True, {0, 1, 2}, [], id="all in"),
    pytest.param({0, 2}, True, {0, 1, 2}, [1], id="one late: lost"),
    pytest.param(set(), True, {0, 1, 2}, "no searcher joined", id="none"),
    pytest.param({0}, False, {0}, "no target joined", id="no target"),
    pytest.param(set(), True, set(), [], id="a resumed server whose searchers were all lost"),
])
def test_the_start(alive, target, expected, started):
    members = Membership(IDS)
    members.alive, members.target_alive = set(alive), target
    if isinstance(started, str):
        with pytest.raises(RunError, match=started):
            members.start(expected)
    else:
        assert members.start(expected) == started and members.lost == set(started)
