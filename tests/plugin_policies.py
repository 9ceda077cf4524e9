"""Plug-in policies for the tests of the policy protocol (docs/policies.md), named ``plugin_policies:Class``."""

from __future__ import annotations

import numpy as np

VIEWS: list = []  # what Recorder saw, in order


class Stay:
    """Never moves: returns its own cell (always one of its moves)."""

    def __init__(self, *, config: dict, searcher_id: int):
        pass

    def decide(self, view, rng: np.random.Generator):
        return view.position


class Recorder(Stay):
    """Stays, and keeps every view it got (with the searcher id), to check what the protocol delivers."""

    def __init__(self, *, config: dict, searcher_id: int):
        self.id = searcher_id

    def decide(self, view, rng: np.random.Generator):
        VIEWS.append((self.id, view))
        return view.position


class Loner(Stay):
    """Reads nobody and one cell of the prior."""

    @classmethod
    def radii(cls, config: dict):
        return -1, 0


class OffGrid(Stay):
    """Returns a cell two steps away: never a feasible move with mobility 1."""

    def decide(self, view, rng: np.random.Generator):
        return (view.position[0] + 2, view.position[1])


class AsList(Stay):
    """Returns its move as numpy integers: accepted as the same cell."""

    def decide(self, view, rng: np.random.Generator):
        move = view.moves[int(rng.integers(len(view.moves)))]
        return (np.int64(move[0]), np.int64(move[1]))


class NoDecide:
    def __init__(self, *, config: dict, searcher_id: int):
        pass


class Dodge:
    """A target that steps away from the nearest searcher (reads the positions only)."""

    reads = ("positions",)
    seen: list = []

    def __init__(self, *, config: dict):
        pass

    def move(self, view, rng: np.random.Generator):
        Dodge.seen.append(view)
        def nearest(cell):
            return min((max(abs(cell[0] - r), abs(cell[1] - c)) for r, c in view.searchers), default=0)
        return max(view.moves, key=nearest)


class BadReads(Dodge):
    reads = ("truth",)


class Uphill(Stay):
    """Deterministic, and reads its whole view: the move onto the highest prior of its window, ties to the
    neighbour-free side (fewest neighbours within 2), then move order."""

    def decide(self, view, rng: np.random.Generator):
        r0, c0 = view.origin

        def key(move):
            crowd = sum(max(abs(move[0] - q[0]), abs(move[1] - q[1])) <= 2 for q in view.neighbours.values())
            return (-view.prior[move[0] - r0, move[1] - c0], crowd)

        return min(view.moves, key=key)
