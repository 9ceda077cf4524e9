"""Random streams (docs/contracts.md, "Determinism": a contract).

One integer seed; ``SeedSequence(seed).spawn`` in a fixed order: target start,
target policy, then for every searcher id in sorted order its policy stream and
its sensor stream. No global random state is used anywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Streams:
    target_start: np.random.Generator
    target_policy: np.random.Generator
    searcher_policy: dict[int, np.random.Generator]
    searcher_sensor: dict[int, np.random.Generator]


def streams(seed: int, searcher_ids) -> Streams:
    ids = sorted(searcher_ids)
    children = np.random.SeedSequence(seed).spawn(2 + 2 * len(ids))
    gens = [np.random.default_rng(child) for child in children]
    return Streams(
        target_start=gens[0],
        target_policy=gens[1],
        searcher_policy={sid: gens[2 + 2 * k] for k, sid in enumerate(ids)},
        searcher_sensor={sid: gens[3 + 2 * k] for k, sid in enumerate(ids)},
    )


def get_state(rng: np.random.Generator) -> dict:
    """A JSON-able snapshot of a generator (for checkpoints)."""
    return rng.bit_generator.state


def set_state(rng: np.random.Generator, state: dict) -> None:
    rng.bit_generator.state = state
