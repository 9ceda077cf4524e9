"""The policy protocol: what a searcher's or the target's policy receives and returns (docs/policies.md).

Pure (numpy in, numpy out). A **searcher policy** is a class::

    class Sweep:
        def __init__(self, *, config: dict, searcher_id: int): ...
        def decide(self, view: SearcherView, rng: numpy.random.Generator) -> Position: ...  # one of view.moves
        # optional:
        @classmethod
        def radii(cls, config: dict) -> tuple[int | None, int]: ...  # (decision radius, belief radius)
        def begin_step(self, view: SearcherView, rng) -> None: ...   # once per step, before the first decide
        def state(self) -> dict: ...; def restore(self, state: dict) -> None: ...   # checkpoints

A **target policy** is a class::

    class Dodge:
        reads = ("positions",)   # what its view carries: "prior" (the whole b(t)) and / or "positions"
        def __init__(self, *, config: dict): ...
        def move(self, view: TargetView, rng: numpy.random.Generator) -> Position: ...  # one of view.moves

The view holds only what protocol v2 delivers to that process (docs/contracts.md, "Wire protocol"), so a
policy that runs in ``mts sim`` runs unchanged as a process of ``mts run``. The built-in policies
(:mod:`common.model.policies`) are classes of this protocol too.

A config names a policy by a built-in name, by ``module:Class``, or by the name a package registers under
the entry point group ``mts.searcher_policies`` / ``mts.target_policies``. Importing code is I/O: the model
only asks the *finder* that the config edge installs (:mod:`common.contract.plugins`) for the class of a
name that is not built in, and checks the class against the protocol (:func:`check_policy_class`).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common.errors import ConfigError
from common.model.geometry import Position

SEARCHER_GROUP = "mts.searcher_policies"
TARGET_GROUP = "mts.target_policies"
TARGET_READS = ("prior", "positions")
_CLASS_PATH = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")


@dataclass(frozen=True, slots=True)
class SearcherView:
    """What a searcher's policy sees at step ``t >= 1`` (negotiation round ``round``).

    - ``position``: its cell ``(row, col)`` before the move.
    - ``moves``: its feasible moves, the cells it may go to, in the fixed move order
      (:func:`common.model.geometry.feasible_moves`); ``decide`` returns one of them.
    - ``prior``: its window of the belief ``b(t)`` (float64, read-only by contract), holding at least the
      cells within its belief radius of ``position`` clipped to the grid; ``prior[0, 0]`` is cell ``origin``.
    - ``pi``: the target strategy that predicted ``b(t)`` (``pi[dr + r_mt, dc + r_mt]``).
    - ``neighbours``: ``{id: cell}``, the centres of the coverage squares (radius ``r_s``) of the searchers
      within its decision radius: their final positions of ``t - 1`` (round 0), or their intents of this
      step's previous round. Under faults, a missing one is its last known position.
    - ``round``: 0, or the negotiation round (``negotiation_rounds`` > 0).
    """

    position: Position
    moves: tuple[Position, ...]
    prior: np.ndarray
    origin: Position
    pi: np.ndarray
    neighbours: Mapping[int, Position]
    round: int = 0


@dataclass(frozen=True, slots=True)
class TargetView:
    """What the target's policy sees at step ``t >= 1``: its ``position``, its feasible ``moves`` (fixed
    move order), and what its ``reads`` asks for: ``prior``, the whole ``b(t)`` (else None), and
    ``searchers``, the searchers' last known cells (else empty)."""

    position: Position
    moves: tuple[Position, ...]
    prior: np.ndarray | None
    searchers: tuple[Position, ...]


class SearcherPolicy(Protocol):
    def __init__(self, *, config: dict, searcher_id: int) -> None: ...

    def decide(self, view: SearcherView, rng: np.random.Generator) -> Position: ...


class TargetPolicy(Protocol):
    reads: tuple[str, ...]

    def __init__(self, *, config: dict) -> None: ...

    def move(self, view: TargetView, rng: np.random.Generator) -> Position: ...


Finder = Callable[[str, str], type]  # (kind "searcher" | "target", name) -> class; raises ConfigError
_finder: list[Finder] = []
_found: dict[tuple[str, str], type] = {}


def set_finder(finder: Finder) -> None:
    """Install the config edge's finder of plug-in classes (:mod:`common.contract.plugins`)."""
    _finder[:] = [finder]


def register(kind: str, name: str, cls: type) -> None:
    """Make ``name`` stand for ``cls`` (checked against the protocol) in this process."""
    _found[(kind, name)] = check_policy_class(kind, cls)


def plugin_class(kind: str, name: str) -> type:
    """The class a config's ``searcher_policy`` / ``target_policy`` (not a built-in) names.

    :class:`ConfigError` naming it if no finder is installed and it was not registered, or the finder
    cannot find it, or it does not satisfy the protocol."""
    key = (kind, name)
    if key not in _found:
        try:
            register(kind, name, _find(kind, name))
        except ConfigError as exc:
            raise ConfigError(f"{kind} policy {name!r}: {exc}") from None
    return _found[key]


def _find(kind: str, name: str) -> type:
    if not _finder:
        raise ConfigError("not built in, and no plug-in finder is installed (import common.contract.plugins "
                          "to load module:Class names and entry points)")
    return _finder[0](kind, name)


def check_name(kind: str, name) -> str | None:
    """Why ``name`` (not a built-in) cannot name a ``kind`` policy, or None. Syntax only without a finder."""
    if not isinstance(name, str) or not name:
        return "must be a string"
    if (kind, name) in _found:
        return None
    if not _finder:
        return None if _CLASS_PATH.fullmatch(name) else "not built in, and not a module:Class"
    try:
        register(kind, name, _finder[0](kind, name))
    except ConfigError as exc:
        return str(exc)
    return None


def check_policy_class(kind: str, cls) -> type:
    """``cls`` if it is a class satisfying the ``kind`` protocol, else :class:`ConfigError` saying what is missing."""
    if not isinstance(cls, type):
        raise ConfigError(f"it is a {type(cls).__name__}, not a class")
    method = "decide" if kind == "searcher" else "move"
    if not callable(getattr(cls, method, None)):
        raise ConfigError(f"class {cls.__module__}.{cls.__qualname__} has no method {method}(view, rng): "
                          f"not a {kind} policy (docs/policies.md)")
    if kind == "target":
        reads = getattr(cls, "reads", None)
        if not (isinstance(reads, tuple) and set(reads) <= set(TARGET_READS)):
            raise ConfigError(f"reads = {reads!r}: must be a tuple of {', '.join(TARGET_READS)}")
    radii = getattr(cls, "radii", None)
    if radii is not None and not callable(radii):
        raise ConfigError("radii must be a classmethod radii(config)")
    return cls


def refusal(who: str, move, view: SearcherView | TargetView) -> str:
    """The one-line reason a searcher or the target refuses its policy's move (it stays)."""
    return (f"{who} returned {move!r} from {list(view.position)}, not one of its feasible moves "
            f"{[list(m) for m in view.moves]}: the move is refused")
