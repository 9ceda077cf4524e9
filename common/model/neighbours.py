"""Who needs whom: the reach of a searcher's decision, and the neighbour sets of protocol v2.

Pure (numpy in, numpy out). docs/contracts.md, "Neighbours and windows", says how the
processes use these sets; :mod:`common.model.sim` uses the very same ones.

**The decision radius.** The lookahead of searcher ``i`` at ``v`` (``eq_lookahead_cost``,
:func:`common.model.policies.lookahead_values`) reads the prior and the coverage
counts ``lambda`` on the region of radius ``r_s + 2 r_ms + r_mt`` around ``v``: the
window ``U(v)`` of radius ``r_s + 2 r_ms`` holding every next coverage ``C(p')``,
widened by ``r_mt`` for the cells whose outcomes the prediction ``T(., pi)`` carries
into ``U(v)``. The Monte Carlo draw counts the covered cells of that same region.
Another searcher at ``q`` enters only through its coverage ``C(q)``, the square of
radius ``r_s`` around ``q``, which meets that region iff
``||q - v||_inf <= r_s + (r_s + 2 r_ms + r_mt) = 2 r_s + 2 r_ms + r_mt``.
Beyond that distance it cannot change a single value, so it cannot change the
decision (``tests/property/test_locality.py`` checks it). The ``greedy`` and ``expected_peak`` baselines
read no other searcher (radius -1: nobody); ``max_coverage`` reads the whole
team's coverage history (``covered_so_far``), so it has no bound (None: everyone).
With negotiation (``negotiation_rounds >= 1``) a searcher also reads the others'
*intents* of this step, up to ``r_ms`` from their positions of the last step: the
radius on those positions grows by ``r_ms``.

**The belief radius.** The lookahead reads the prior within ``r_s + 2 r_ms + r_mt``
of ``v``; ``greedy`` and ``expected_peak`` within ``r_s + r_ms``; ``max_coverage`` not at all (0).

**Neighbour sets from known positions.** The server knows each searcher's position
``q_j`` as of step ``t_j`` (its last report). At step ``h`` the searcher is within
``r_ms (h - t_j)`` of ``q_j``. Two searchers whose decision radius is ``R`` may read
each other's positions of step ``h`` only if
``||q_i - q_j||_inf <= R + r_ms (h - t_i) + r_ms (h - t_j)``, a symmetric relation
that both ends compute alike from the same known positions.
"""

from __future__ import annotations

import numpy as np

from common.errors import ConfigError
from common.model.geometry import Position
from common.model.protocol import plugin_class


def decision_radius(*, policy: str, sensing_radius: int, searcher_mobility: int, target_mobility: int,
                    negotiation_rounds: int) -> int | None:
    """Chebyshev distance (on the positions of the last step) beyond which another searcher cannot
    change this one's decision: ``2 r_s + 2 r_ms + r_mt`` for the lookahead (``+ r_ms`` with
    negotiation); -1 for ``greedy``, ``expected_peak`` and ``random`` (nobody); None for ``max_coverage``."""
    if policy in ("greedy", "expected_peak", "random"):
        return -1
    if policy == "max_coverage":
        return None
    radius = 2 * sensing_radius + 2 * searcher_mobility + target_mobility
    return radius + (searcher_mobility if negotiation_rounds > 0 else 0)


def belief_radius(*, policy: str, sensing_radius: int, searcher_mobility: int, target_mobility: int) -> int:
    """Chebyshev radius around a searcher's position of the prior its decision reads."""
    if policy == "lookahead":
        return sensing_radius + 2 * searcher_mobility + target_mobility
    if policy in ("greedy", "expected_peak"):
        return sensing_radius + searcher_mobility
    return 0


BUILT_IN = ("lookahead", "greedy", "max_coverage", "random", "expected_peak")


def radii_of(config: dict) -> tuple[int | None, int]:
    """``(decision_radius, belief_radius)`` of a resolved run config.

    A plug-in policy (docs/policies.md) gives its own by ``radii(config)``, else it has the lookahead's."""
    geometry = {"sensing_radius": config["sensing_radius"], "searcher_mobility": config["searcher_mobility"],
                "target_mobility": config["target_mobility"]}
    policy = config["searcher_policy"]
    if policy not in BUILT_IN:
        radii = getattr(plugin_class("searcher", policy), "radii", None)
        if radii is not None:
            return _checked_radii(policy, radii(config))
        policy = "lookahead"
    return (decision_radius(policy=policy, negotiation_rounds=config["negotiation_rounds"], **geometry),
            belief_radius(policy=policy, **geometry))


def _checked_radii(policy: str, radii) -> tuple[int | None, int]:
    ok = (isinstance(radii, tuple) and len(radii) == 2 and (radii[0] is None or isinstance(radii[0], int))
          and isinstance(radii[1], int) and radii[1] >= 0)
    if not ok:
        raise ConfigError(f"searcher policy {policy!r}: radii(config) returned {radii!r}: must be "
                          "(decision radius: an int, -1 for nobody, or None for everyone; belief radius: an int >= 0)")
    return radii


def neighbour_sets(known: dict[int, tuple[int, Position]], *, horizon: int, radius: int | None,
                   mobility: int) -> dict[int, tuple[int, ...]]:
    """For each id of ``known`` (``id -> (t_j, q_j)``: position ``q_j`` known as of step ``t_j``),
    the other ids (sorted) that may be within ``radius`` of it at step ``horizon``:
    ``||q_i - q_j||_inf <= radius + mobility (horizon - t_i) + mobility (horizon - t_j)``.

    ``radius`` None: everyone; negative: nobody."""
    return neighbour_sets_at(known, horizons=(horizon,), radius=radius, mobility=mobility)[0]


def neighbour_sets_at(known: dict[int, tuple[int, Position]], *, horizons: tuple[int, ...], radius: int | None,
                      mobility: int) -> tuple[dict[int, tuple[int, ...]], ...]:
    """:func:`neighbour_sets` at each of ``horizons``, from one table of the pairwise distances."""
    ids = sorted(known)
    if radius is None:
        return tuple({i: tuple(j for j in ids if j != i) for i in ids} for _ in horizons)
    if radius < 0 or len(ids) < 2:
        return tuple({i: () for i in ids} for _ in horizons)
    pos = np.array([known[i][1] for i in ids], dtype=np.int64).reshape(len(ids), 2)
    known_at = np.array([known[i][0] for i in ids], dtype=np.int64)
    distance = np.abs(pos[:, None, :] - pos[None, :, :]).max(axis=2)
    out = []
    for horizon in horizons:
        slack = mobility * np.maximum(horizon - known_at, 0)
        near = distance <= radius + slack[:, None] + slack[None, :]
        np.fill_diagonal(near, False)
        out.append({i: tuple(ids[k] for k in np.flatnonzero(near[n])) for n, i in enumerate(ids)})
    return tuple(out)
