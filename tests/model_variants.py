"""In-process variants of the model that real runs with faults are checked against, byte for byte.

Shared by the process tests (tests/integration) and the container tests (tests/docker).
"""

from __future__ import annotations

import json

from common.contract.trace import dumps
from common.model.agents import SearcherModel
from common.model.rng import streams
from common.model.sim import Simulation
from common.runtime.tables import target_value


def sim_with_a_dead_searcher(config: dict, dead_id: int, gone: int, *, peer_at_gone: bool, back: int | None = None,
                              checkpoint_at: int | None = None, moved_at_gone: bool = False,
                              sensed_at_gone: bool = True) -> list[str]:
    """The step lines of the in-process run (K = 0) in which searcher ``dead_id`` dies after step ``gone - 1``.

    From ``gone`` on it does not move and reports nothing; the others count it as a peer, at its last
    reported position, at step ``gone`` too if ``peer_at_gone`` (the broadcast b(gone) went out before the
    server saw it go). With ``moved_at_gone`` it died during step ``gone`` instead, after its move, its
    sensing and its checkpoint but before its report left the process (a publication is written to the
    socket by zenoh's own thread): it moved at ``gone`` and is away from ``gone + 1``, where
    ``peer_at_gone`` then applies; without ``sensed_at_gone`` it did not sense at ``gone`` either (a process
    frozen past the lease before its presence answer came: the target refused the query of a step that was over
    when it woke). With ``back`` it is a member again from that step on, restarted from its
    state at the end of step ``checkpoint_at`` (a fresh model from the seed with None): at ``back`` everyone,
    itself included, takes the others' positions from the broadcast (their last reports), as the processes do.
    """
    return sim_with_dead_searchers(config, {dead_id: dict(
        gone=gone, peer_at_gone=peer_at_gone, back=back, checkpoint_at=checkpoint_at, moved_at_gone=moved_at_gone,
        sensed_at_gone=sensed_at_gone)})


def sim_with_dead_searchers(config: dict, dead: dict[int, dict]) -> list[str]:
    """:func:`sim_with_a_dead_searcher` with several searchers away (a host's searchers, lost with its router):
    ``dead`` maps each one's id to its keywords there (``gone`` and ``peer_at_gone`` required)."""
    sim = Simulation(config, target_value(config, quiet=True))
    team = dict(sim.searchers)
    known = {sid: s.position for sid, s in team.items()}  # the server's last known (reported) positions
    plan = {d: {"back": None, "checkpoint_at": None, "moved_at_gone": False, "sensed_at_gone": True, **kw}
            for d, kw in dead.items()}
    for kw in plan.values():
        kw["first_away"] = kw["gone"] + 1 if kw["moved_at_gone"] else kw["gone"]
    saved: dict[int, dict] = {}
    lines = []
    for t in range(config["max_steps"]):
        away = {d for d, kw in plan.items() if t >= kw["first_away"] and (kw["back"] is None or t < kw["back"])}
        for d, kw in plan.items():
            if t == kw["back"]:
                rngs = streams(config["seed"], sorted(team))
                team[d] = SearcherModel(config=config, searcher_id=d, sensor_rng=rngs.searcher_sensor[d],
                                        policy_rng=rngs.searcher_policy[d])
                if kw["checkpoint_at"] is not None:
                    team[d].restore(saved[d])
        movers = {sid: s for sid, s in team.items() if sid not in away}
        members = sorted(set(movers) | {d for d, kw in plan.items() if t == kw["first_away"] and kw["peer_at_gone"]})
        if t > 0:
            prior, pi = sim.server.prior, sim.server.pi
            for sid, s in movers.items():
                s.begin_step(prior=prior, pi=pi, others_prev={j: known[j] for j in members if j != sid})
            moves = {sid: s.propose({j: known[j] for j in members if j != sid}) for sid, s in movers.items()}
            sim.target.move(prior=prior, searchers_prev=[known[j] for j in members])
            for sid, s in movers.items():
                s.commit(moves[sid])
        reports = {}
        for sid, s in team.items():
            if sid in movers:
                kw = plan.get(sid)
                if kw is not None and t == kw["gone"] and kw["moved_at_gone"]:  # its report never left the process
                    if kw["sensed_at_gone"]:
                        s.sense(sim.target.presence(s.coverage()))
                    reports[sid] = (known[sid], None)
                    continue
                bits = s.sense(sim.target.presence(s.coverage()))
                reports[sid] = (s.position, bits)
                known[sid] = s.position
            else:
                reports[sid] = (known[sid], None)
        for d, kw in plan.items():
            if t == kw["checkpoint_at"]:
                saved[d] = json.loads(json.dumps(team[d].state()))
        record = sim.server.step(t=t, reports=reports, target=sim.target.position)
        lines.append(dumps(record) + "\n")
        if record["detected"]:
            break
    return lines


def back_from_its_own_state(gone: int, back: int) -> list[dict]:
    """The :func:`sim_with_a_dead_searcher` keywords of a searcher that was frozen or cut off past the liveliness
    lease at step ``gone`` and came back at ``back`` with the state it had (no restart, no checkpoint): away
    from ``gone`` with its state of the end of ``gone - 1`` (its report of ``gone - 1`` had left); or it moved at
    ``gone`` and that step's report never came, whether it sensed or not (the target refuses the query of a step
    that is over); b(gone) (b(gone + 1) for a move at ``gone``) counted it as a peer or not."""
    variants = [dict(peer_at_gone=p, back=back, checkpoint_at=gone - 1) for p in (True, False)]
    variants += [dict(peer_at_gone=p, back=back, checkpoint_at=gone, moved_at_gone=True, sensed_at_gone=s)
                 for p in (True, False) for s in (True, False)]
    return variants
