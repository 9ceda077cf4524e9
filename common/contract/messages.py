"""Wire messages (docs/contracts.md, "Wire protocol": a contract): frozen dataclasses <-> msgpack maps.

Every payload is a msgpack map with ``v`` (the protocol version) and ``kind``;
arrays travel as ``{"shape": [...], "data": <raw little-endian float64 bytes>}``
so the receiver gets the sender's floats bit for bit. ``from_msgpack`` returns a
valid object or raises :class:`DecodeError` naming what is wrong (schema, types,
shapes, value ranges that need no context). The ``check_*`` functions add the
checks that need the run's context (grid bounds, feasible moves, coverage
squares, the id in the key); they raise :class:`DecodeError` too, so a receiver
handles one error type: drop the message, log the reason, count it.

Pure module: msgpack and numpy only, no I/O.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import msgpack
import numpy as np

from common.errors import ConfigError, DecodeError
from common.model.config import resolve
from common.model.geometry import Position, chebyshev, coverage_cells, in_grid, window

PROTOCOL_VERSION = 2
MAX_PAYLOAD_BYTES = 64 * 1024 * 1024
_MAX_ID = 10**9
_MAX_T = 10**9
MAX_COPIES = 3  # the most copies of a message a receiver may ask for (Ask.copies, SenseQuery.copies)


# ---------------------------------------------------------------- field decoders

def _int(m: dict, key: str, lo: int = 0, hi: int = _MAX_T) -> int:
    value = m.get(key)
    if type(value) is not int:  # msgpack gives plain ints: this refuses booleans too
        raise DecodeError(f"field {key!r}: expected an integer, got {type(value).__name__}")
    if not lo <= value <= hi:
        raise DecodeError(f"field {key!r} = {value}: out of range [{lo}, {hi}]")
    return value


def _str(m: dict, key: str, allowed: tuple[str, ...] | None = None) -> str:
    value = m.get(key)
    if not isinstance(value, str):
        raise DecodeError(f"field {key!r}: expected a string, got {type(value).__name__}")
    if allowed is not None and value not in allowed:
        raise DecodeError(f"field {key!r} = {value!r}: not one of {', '.join(allowed)}")
    return value


def _pos(value: Any, what: str) -> Position:
    # ``type(x) is int``: msgpack gives plain ints, and this refuses booleans (hot: every cell of a query)
    if isinstance(value, (list, tuple)) and len(value) == 2:
        row, col = value
        if type(row) is int and type(col) is int and -_MAX_T <= row <= _MAX_T and -_MAX_T <= col <= _MAX_T:
            return row, col
    raise DecodeError(f"{what}: expected [row, col] integers, got {value!r:.60}")


def _list(m: dict, key: str, max_len: int = 1 << 20) -> list:
    value = m.get(key)
    if not isinstance(value, (list, tuple)):
        raise DecodeError(f"field {key!r}: expected a list, got {type(value).__name__}")
    if len(value) > max_len:
        raise DecodeError(f"field {key!r}: {len(value)} entries, at most {max_len}")
    return list(value)


def _copies(m: dict) -> int:
    """``copies``: how many copies of its messages the asker wants (docs/recovery.md, "Copies and leases");
    1 when absent."""
    return _int(m, "copies", 1, MAX_COPIES) if "copies" in m else 1


def _bits(m: dict, key: str) -> tuple[int, ...]:
    values = _list(m, key)
    if not all(type(x) is int and (x == 0 or x == 1) for x in values):  # plain ints: no booleans
        raise DecodeError(f"field {key!r}: expected bits 0 or 1")
    return tuple(values)


def encode_array(a: np.ndarray) -> dict:
    a = np.ascontiguousarray(a, dtype="<f8")
    return {"shape": list(a.shape), "data": a.tobytes()}


def _array(m: dict, key: str, ndim: int, *, finite: bool = True) -> np.ndarray:
    """The array of field ``key``, a copy of the sender's float64 values; ``finite`` checks them (False: the
    caller bounds every value itself, with bounds no NaN or infinity passes, and calls :func:`_check_finite`
    when they fail, for the reason)."""
    value = m.get(key)
    if not isinstance(value, dict) or set(value) != {"shape", "data"}:
        raise DecodeError(f"field {key!r}: expected an array map with shape and data")
    shape, data = value["shape"], value["data"]
    if not (isinstance(shape, (list, tuple)) and len(shape) == ndim
            and all(isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= 1 << 16 for n in shape)):
        raise DecodeError(f"field {key!r}: shape {shape!r:.40} is not {ndim} positive integers")
    if not isinstance(data, bytes) or len(data) != 8 * math.prod(shape):
        raise DecodeError(f"field {key!r}: data is not {math.prod(shape)} float64 values")
    array = np.frombuffer(data, dtype="<f8").reshape(shape).astype(np.float64, copy=True)
    if finite:
        _check_finite(array, key)
    return array


def _check_finite(array: np.ndarray, key: str) -> None:
    if not np.isfinite(array).all():
        raise DecodeError(f"field {key!r}: holds a value that is not finite")


# ---------------------------------------------------------------- messages

@functools.cache
def _field_names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


class Message:
    """Base of the wire messages: ``to_msgpack`` / ``from_msgpack``."""

    KIND: ClassVar[str] = ""

    def _fields(self) -> dict:
        return {name: getattr(self, name) for name in _field_names(type(self))}

    def to_msgpack(self) -> bytes:
        body = {"v": PROTOCOL_VERSION, "kind": self.KIND}
        for name, value in self._fields().items():
            if isinstance(value, np.ndarray):
                body[name] = encode_array(value)
            else:
                body[name] = value
        return msgpack.packb(body, use_bin_type=True)

    @classmethod
    def from_msgpack(cls, data: bytes):
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise DecodeError(f"{cls.KIND}: payload is not bytes")
        if len(data) > MAX_PAYLOAD_BYTES:
            raise DecodeError(f"{cls.KIND}: payload of {len(data)} bytes is too large")
        try:
            m = msgpack.unpackb(data if type(data) is bytes else bytes(data), raw=False, strict_map_key=True)
        except (ValueError, TypeError, msgpack.UnpackException) as exc:
            raise DecodeError(f"{cls.KIND}: not a msgpack payload ({type(exc).__name__})") from None
        if not isinstance(m, dict):
            raise DecodeError(f"{cls.KIND}: payload is not a map")
        if m.get("v") != PROTOCOL_VERSION:
            raise DecodeError(f"{cls.KIND}: unsupported protocol version {m.get('v')!r:.20}")
        if m.get("kind") != cls.KIND:
            raise DecodeError(f"expected a {cls.KIND} message, got kind {m.get('kind')!r:.20}")
        return cls._decode(m)

    @classmethod
    def _decode(cls, m: dict):  # pragma: no cover - every subclass overrides
        raise NotImplementedError


def _positions(m: dict, key: str) -> tuple[tuple[int, int, int], ...]:
    """``[[id, row, col], ...]`` with unique ids in increasing order."""
    positions = []
    for entry in _list(m, key, 1 << 16):
        if not (isinstance(entry, (list, tuple)) and len(entry) == 3):
            raise DecodeError(f"field {key!r}: expected [id, row, col] entries")
        sid = _int({"id": entry[0]}, "id", 0, _MAX_ID)
        positions.append((sid, *_pos(entry[1:], f"field {key!r}")))
    ids = [p[0] for p in positions]
    if ids != sorted(set(ids)):
        raise DecodeError(f"field {key!r}: ids must be unique and sorted")
    return tuple(positions)


def _ids(m: dict, key: str) -> tuple[int, ...]:
    ids = tuple(_int({"id": x}, "id", 0, _MAX_ID) for x in _list(m, key, 1 << 16))
    if list(ids) != sorted(set(ids)):
        raise DecodeError(f"field {key!r}: ids must be unique and sorted")
    return ids


def _probabilities(m: dict, key: str) -> np.ndarray:
    prior = _array(m, key, 2, finite=False)
    if not (prior.min() >= 0.0 and prior.max() <= 1.0):  # a NaN makes min or max NaN: refused too
        _check_finite(prior, key)
        raise DecodeError(f"field {key!r}: a probability outside [0, 1]")
    return prior


@dataclass(frozen=True, eq=False)
class Belief(Message):
    """``server/belief/searcher/<id>``: one searcher's window of the prior ``b(t)``, the strategy ``pi``
    it was predicted with, the deadline, and its neighbours.

    - ``origin``, ``prior``: the window of ``b(t)`` whose first cell is ``origin`` (bit for bit the
      server's values), at least what the decision of step ``t`` reads;
    - ``peers``: ``(id, row, col)`` of the searchers whose coverage of ``t - 1`` (and intents of ``t``)
      may touch this searcher's decision at ``t``, at their last known positions (the server's);
    - ``send_to``: the searchers to send the coverage of ``t`` to (they wait for it at ``t + 1``).
    Only the searchers the server counts at ``t`` get one.
    """

    KIND: ClassVar[str] = "belief"
    t: int
    origin: Position
    prior: np.ndarray
    pi: np.ndarray
    deadline_ms: int
    peers: tuple[tuple[int, int, int], ...]
    send_to: tuple[int, ...]

    @classmethod
    def _decode(cls, m: dict) -> Belief:
        prior = _probabilities(m, "prior")
        pi = _array(m, "pi", 2, finite=False)
        if pi.shape[0] != pi.shape[1] or pi.shape[0] % 2 != 1:
            raise DecodeError(f"field 'pi': shape {pi.shape} is not an odd square")
        if not (pi.min() >= 0.0 and abs(float(pi.sum()) - 1.0) <= 1e-9):  # NaN or infinity: refused too
            _check_finite(pi, "pi")
            raise DecodeError("field 'pi': not a probability distribution")
        return cls(t=_int(m, "t"), origin=_pos(m.get("origin"), "field 'origin'"), prior=prior, pi=pi,
                   deadline_ms=_int(m, "deadline_ms", 1), peers=_positions(m, "peers"), send_to=_ids(m, "send_to"))

    def _fields(self) -> dict:
        out = super()._fields()
        out["origin"] = list(self.origin)
        out["peers"] = [list(p) for p in self.peers]
        out["send_to"] = list(self.send_to)
        return out


@dataclass(frozen=True, eq=False)
class TargetBelief(Message):
    """``server/belief/target``: step ``t`` begins. What the target's policy reads comes with it: the whole
    prior ``b(t)`` for the ``learned`` target (else None), the members' last known positions (those of
    ``t - 1``) for ``max_distance`` (else empty)."""

    KIND: ClassVar[str] = "target_belief"
    t: int
    prior: np.ndarray | None
    positions: tuple[tuple[int, int, int], ...]

    @classmethod
    def _decode(cls, m: dict) -> TargetBelief:
        prior = None if m.get("prior") is None else _probabilities(m, "prior")
        return cls(t=_int(m, "t"), prior=prior, positions=_positions(m, "positions"))

    def _fields(self) -> dict:
        out = super()._fields()
        out["positions"] = [list(p) for p in self.positions]
        return out


@dataclass(frozen=True)
class Coverage(Message):
    """``searcher/<id>/coverage/<to>``: the position a searcher senses from at ``t`` (``round`` = K),
    or its intent in negotiation round ``round < K`` (the ``negotiation_rounds`` extension)."""

    KIND: ClassVar[str] = "coverage"
    t: int
    id: int
    round: int
    pos: Position

    @classmethod
    def _decode(cls, m: dict) -> Coverage:
        return cls(t=_int(m, "t"), id=_int(m, "id", 0, _MAX_ID), round=_int(m, "round", 0, 1 << 16),
                   pos=_pos(m.get("pos"), "field 'pos'"))


@dataclass(frozen=True)
class Report(Message):
    """``searcher/<id>/report``: one noisy bit per cell of the coverage square of ``pos`` (row-major)."""

    KIND: ClassVar[str] = "report"
    t: int
    id: int
    pos: Position
    bits: tuple[int, ...]

    @classmethod
    def _decode(cls, m: dict) -> Report:
        return cls(t=_int(m, "t"), id=_int(m, "id", 0, _MAX_ID), pos=_pos(m.get("pos"), "field 'pos'"),
                   bits=_bits(m, "bits"))


@dataclass(frozen=True)
class SenseQuery(Message):
    """``target/sense`` query: is the target in each of ``cells`` (the coverage square of ``pos``) at ``t``?
    ``copies`` (1 to ``MAX_COPIES``, 1 if absent): how many copies of the answer the searcher wants."""

    KIND: ClassVar[str] = "sense"
    t: int
    id: int
    pos: Position
    cells: tuple[Position, ...]
    copies: int = 1

    @classmethod
    def _decode(cls, m: dict) -> SenseQuery:
        cells = tuple(_pos(c, "field 'cells'") for c in _list(m, "cells"))
        return cls(t=_int(m, "t"), id=_int(m, "id", 0, _MAX_ID), pos=_pos(m.get("pos"), "field 'pos'"),
                   cells=cells, copies=_copies(m))

    def _fields(self) -> dict:
        out = super()._fields()
        out["cells"] = [list(c) for c in self.cells]
        return out


@dataclass(frozen=True)
class SenseReply(Message):
    """The target's answer: presence per cell (1 where it is), after its move for ``t``."""

    KIND: ClassVar[str] = "sense_reply"
    t: int
    id: int
    presence: tuple[int, ...]

    @classmethod
    def _decode(cls, m: dict) -> SenseReply:
        return cls(t=_int(m, "t"), id=_int(m, "id", 0, _MAX_ID), presence=_bits(m, "presence"))


@dataclass(frozen=True)
class Truth(Message):
    """``target/truth``: the true position at ``t``, for the trace and recorder only."""

    KIND: ClassVar[str] = "truth"
    t: int
    pos: Position

    @classmethod
    def _decode(cls, m: dict) -> Truth:
        return cls(t=_int(m, "t"), pos=_pos(m.get("pos"), "field 'pos'"))


@dataclass(frozen=True)
class JoinRequest(Message):
    """``control/join`` query: a role asks for the run config (``id`` None: hand me one).

    Added field: ``asker``, a random token of the asking process (None from older
    clients), so that a process asking again, after its first answer came too late,
    gets the same answer instead of being refused as a second claim on its id.
    """

    KIND: ClassVar[str] = "join"
    role: str
    id: int | None
    asker: str | None = None

    @classmethod
    def _decode(cls, m: dict) -> JoinRequest:
        role = _str(m, "role", ("searcher", "target"))
        sid = None if m.get("id") is None else _int(m, "id", 0, _MAX_ID)
        asker = m.get("asker")
        if asker is not None and not (isinstance(asker, str) and 0 < len(asker) <= 64):
            raise DecodeError("field 'asker': expected a string of 1 to 64 characters")
        return cls(role=role, id=sid, asker=asker)


@dataclass(frozen=True, eq=False)
class JoinReply(Message):
    """The server's answer to a join: the resolved run config, the id, that searcher's ``p_d``, ``p_f``."""

    KIND: ClassVar[str] = "join_reply"
    role: str
    id: int
    config: dict
    pd: float | None
    pf: float | None

    @classmethod
    def _decode(cls, m: dict) -> JoinReply:
        if not isinstance(m.get("config"), dict):
            raise DecodeError("field 'config': expected a map")
        try:
            config = resolve(m["config"])
        except ConfigError as exc:
            raise DecodeError(f"field 'config': {exc}") from None
        role = _str(m, "role", ("searcher", "target"))
        sid = _int(m, "id", 0, _MAX_ID)
        pd, pf = m.get("pd"), m.get("pf")
        if role == "searcher":
            entry = next((s for s in config["searchers"] if s["id"] == sid), None)
            if entry is None:
                raise DecodeError(f"join reply: searcher id {sid} is not in the config")
            if (pd, pf) != (entry["pd"], entry["pf"]):
                raise DecodeError(f"join reply: pd, pf {pd!r}, {pf!r} differ from the config's")
        return cls(role=role, id=sid, config=config, pd=pd, pf=pf)


@dataclass(frozen=True)
class Ask(Message):
    """A recovery query on the key a message was put on: "send me again your message of step ``t``"
    (negotiation round ``round`` of a coverage; 0 otherwise). The answer is that message, exactly as it
    was put, or no reply while there is none yet (docs/recovery.md, "Asks"). ``copies`` (1 to
    ``MAX_COPIES``, 1 if absent): how many copies of the answer and of the sender's next messages on
    that key the asker wants, from the loss it sees."""

    KIND: ClassVar[str] = "ask"
    t: int
    round: int = 0
    copies: int = 1

    @classmethod
    def _decode(cls, m: dict) -> Ask:
        return cls(t=_int(m, "t"), round=_int(m, "round", 0, 1 << 16), copies=_copies(m))


@dataclass(frozen=True)
class Stop(Message):
    """``control/stop``: the run is over after step ``t`` (``reason``: detected, max_steps, error, interrupted)."""

    KIND: ClassVar[str] = "stop"
    t: int
    reason: str

    @classmethod
    def _decode(cls, m: dict) -> Stop:
        return cls(t=_int(m, "t", -1), reason=_str(m, "reason", ("detected", "max_steps", "error", "interrupted")))


# ---------------------------------------------------------------- checks in context

def _reachable(pos: Position, last: tuple[int, Position] | None, *, t: int, mobility: int, what: str) -> None:
    """``pos`` at ``t`` must be within ``mobility`` per step of the last known ``(t_last, position)``
    (either way in time: a reordered message may be older than the last known one)."""
    if last is None:
        return
    t_last, prev = last
    if chebyshev(pos, prev) > mobility * abs(t - t_last):
        raise DecodeError(f"{what}: {list(pos)} is not a feasible move from {list(prev)} (step {t_last}) at step {t}")


def _in_grid(pos: Position, shape: tuple[int, int], what: str) -> None:
    if not in_grid(pos, shape):
        raise DecodeError(f"{what}: position {list(pos)} is off the {shape[0]}x{shape[1]} grid")


def check_key_id(key_id: int, payload_id: int, what: str) -> None:
    if key_id != payload_id:
        raise DecodeError(f"{what}: id {payload_id} in the payload differs from id {key_id} in the key")


def _window_in_grid(origin: Position, shape_of: tuple[int, ...], grid: tuple[int, int], what: str) -> None:
    r0, c0 = origin
    if r0 < 0 or c0 < 0 or r0 + shape_of[0] > grid[0] or c0 + shape_of[1] > grid[1]:
        raise DecodeError(f"{what}: a window of shape {list(shape_of)} at {list(origin)} is off the "
                          f"{grid[0]}x{grid[1]} grid")


def check_belief(msg: Belief, *, shape: tuple[int, int], target_mobility: int, ids, searcher_id: int) -> Belief:
    """Validate a decoded belief against the run (window on the grid, pi's shape, known ids other than
    the receiver's own, positions on the grid); returns it."""
    _window_in_grid(msg.origin, msg.prior.shape, tuple(shape), "belief")
    size = 2 * target_mobility + 1
    if msg.pi.shape != (size, size):
        raise DecodeError(f"belief: pi of shape {msg.pi.shape}, expected {(size, size)}")
    for sid in [p[0] for p in msg.peers] + list(msg.send_to):
        if sid not in ids or sid == searcher_id:
            raise DecodeError(f"belief: neighbour {sid} is not another searcher of the run")
    for _, r, c in msg.peers:
        _in_grid((r, c), shape, "belief")
    return msg


def check_window(msg: Belief, *, position: Position, radius: int, shape: tuple[int, int]) -> None:
    """The window holds every cell within ``radius`` of ``position`` (on the grid): what the decision reads."""
    rows, cols = window(position, radius, tuple(shape))
    r0, c0 = msg.origin
    if rows.start < r0 or cols.start < c0 or rows.stop > r0 + msg.prior.shape[0] or cols.stop > c0 + msg.prior.shape[1]:
        raise DecodeError(f"belief: the window at {list(msg.origin)} of shape {list(msg.prior.shape)} does not hold "
                          f"the cells within {radius} of {list(position)}")


def check_target_belief(msg: TargetBelief, *, shape: tuple[int, int], ids, needs_prior: bool) -> TargetBelief:
    """Validate a decoded target belief against the run (the prior if its policy reads it, positions)."""
    if needs_prior and msg.prior is None:
        raise DecodeError("target belief: no prior, and the learned target reads it")
    if msg.prior is not None and msg.prior.shape != tuple(shape):
        raise DecodeError(f"target belief: prior of shape {msg.prior.shape}, the grid is {tuple(shape)}")
    for sid, r, c in msg.positions:
        if sid not in ids:
            raise DecodeError(f"target belief: position of unknown searcher {sid}")
        _in_grid((r, c), shape, "target belief")
    return msg


def check_coverage(msg: Coverage, *, key_id: int, ids, shape, mobility: int, rounds: int,
                   last: tuple[int, Position] | None) -> None:
    """Key id = payload id, a known searcher, a valid round, on the grid, reachable from its last position."""
    check_key_id(key_id, msg.id, "coverage")
    if msg.id not in ids:
        raise DecodeError(f"coverage: unknown searcher id {msg.id}")
    if msg.round > rounds:
        raise DecodeError(f"coverage: round {msg.round} above negotiation_rounds {rounds}")
    _in_grid(msg.pos, shape, "coverage")
    _reachable(msg.pos, last, t=msg.t, mobility=mobility, what="coverage")


def check_report(msg: Report, *, key_id: int, ids, shape, radius: int, mobility: int,
                 last: tuple[int, Position] | None) -> None:
    """Key id = payload id, known searcher, reachable position, one bit per cell of its coverage square."""
    check_key_id(key_id, msg.id, "report")
    if msg.id not in ids:
        raise DecodeError(f"report: unknown searcher id {msg.id}")
    _in_grid(msg.pos, shape, "report")
    _reachable(msg.pos, last, t=msg.t, mobility=mobility, what="report")
    n = len(coverage_cells(msg.pos, radius, tuple(shape)))
    if len(msg.bits) != n:
        raise DecodeError(f"report: {len(msg.bits)} bits for a coverage square of {n} cells")


def check_sense_query(msg: SenseQuery, *, ids, shape, radius: int) -> None:
    """A known searcher asking about exactly the coverage square of a position on the grid."""
    if msg.id not in ids:
        raise DecodeError(f"sense: unknown searcher id {msg.id}")
    _in_grid(msg.pos, shape, "sense")
    if msg.cells != coverage_cells(msg.pos, radius, tuple(shape)):
        raise DecodeError(f"sense: cells are not the coverage square of {list(msg.pos)}")


def check_sense_reply(msg: SenseReply, *, t: int, searcher_id: int, n_cells: int) -> None:
    if (msg.t, msg.id) != (t, searcher_id):
        raise DecodeError(f"sense reply for (t={msg.t}, id={msg.id}), asked (t={t}, id={searcher_id})")
    if len(msg.presence) != n_cells:
        raise DecodeError(f"sense reply: {len(msg.presence)} values for {n_cells} cells")
    if sum(msg.presence) > 1:
        raise DecodeError("sense reply: the target is in more than one cell")


def check_truth(msg: Truth, *, shape, mobility: int, last: tuple[int, Position] | None) -> None:
    _in_grid(msg.pos, shape, "truth")
    _reachable(msg.pos, last, t=msg.t, mobility=mobility, what="truth")
