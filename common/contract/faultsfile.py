"""The ``--faults FILE.toml`` format (docs/faults.md), parsed once into frozen objects.

Three kinds of entries: ``[messages.<channel>]`` tables (:class:`MessageFault`: every process
applies them where it sends, :mod:`common.net.faults`), ``[[process]]`` entries
(:class:`ProcessFault`: ``mts run``'s launcher signals its processes) and ``[[container]]`` entries
(:class:`ContainerFault`: ``mts compose`` acts on its containers). :func:`read_faults` is a role's
reading, :func:`read_run_faults` ``mts run``'s and :func:`read_compose_faults` ``mts compose``'s; a
bad file is one :class:`~common.errors.ConfigError` that names the entry, the key and what it must be.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

from common.contract import configfile
from common.contract.keys import ROLES
from common.errors import ConfigError

TABLES = ("messages", "process", "container")
CHANNELS = ("belief", "coverage", "report", "sense")
MESSAGE_KEYS = ("drop", "delay_ms", "jitter_ms", "duplicate", "reorder")
PROCESS_KEYS = ("role", "id", "host", "kill_at_step", "pause_at_step", "pause_steps", "restart_after_s",
                "stall_ms", "stall_from_step", "partition_at_step", "partition_ms")
CONTAINER_KEYS = ("service", "kill_at_step", "restart_after_s", "pause_at_step", "pause_steps",
                  "disconnect_at_step", "disconnect_steps")
# a container fault's step key -> (its kind, the key of its length in steps)
CONTAINER_KINDS = {"kill_at_step": ("kill", None), "pause_at_step": ("pause", "pause_steps"),
                   "disconnect_at_step": ("disconnect", "disconnect_steps")}
MAX_RESTART_AFTER_S = 3600
MAX_PARTITION_MS = 600_000
MAX_STALL_MS = 800  # a stall must end within the 1 s liveliness lease, or the others see the role die


@dataclass(frozen=True)
class MessageFault:
    """One channel's ``[messages.<channel>]``: probabilities and milliseconds (:class:`common.net.faults.MessageFaults`)."""

    drop: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0


@dataclass(frozen=True)
class ProcessFault:
    """One ``[[process]]`` entry: what ``mts run`` does to one role's process, and at which steps."""

    role: str
    id: int | None = None  # a searcher's; None for the server and the target
    host: str | None = None  # a router's (role "router": the host's mts router under mts run --hosts)
    kill_at_step: int | None = None
    restart_after_s: float | None = None  # start the killed role again from its checkpoint
    pause_at_step: int | None = None
    pause_steps: int | None = None
    stall_ms: float | None = None  # frozen this long at every step ...
    stall_from_step: int = 0  # ... from this one on
    partition_at_step: int | None = None
    partition_ms: float | None = None

    def names(self, role: str, node_id: int | None) -> bool:
        """Whether this entry is about ``role`` (searcher ``node_id``)."""
        return self.role == role and (role != "searcher" or self.id == node_id)


@dataclass(frozen=True)
class ContainerFault:
    """One ``[[container]]`` entry: one fault (``kill``, ``pause`` or ``disconnect``) of one service."""

    service: str
    kind: str
    at_step: int
    steps: int | None = None  # a pause's or a disconnection's length in server steps
    restart_after_s: float | None = None  # a kill's: docker start the container again this much later


@dataclass(frozen=True)
class Faults:
    """A parsed faults file."""

    messages: Mapping[str, MessageFault] = field(default_factory=lambda: MappingProxyType({}))
    processes: tuple[ProcessFault, ...] = ()
    containers: tuple[ContainerFault, ...] = ()


# ---------------------------------------------------------------- values
def _bad(where: str, key: str, value, must: str) -> ConfigError:
    return ConfigError(f"invalid faults: {where}.{key} = {value!r}: {must}")


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _step(where: str, key: str, value) -> int | None:
    """An optional step count: an integer >= 0."""
    if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 0):
        raise _bad(where, key, value, "must be an integer >= 0")
    return value


def _restart_after_s(where: str, value) -> float | None:
    if value is not None and (not _number(value) or not 0 <= value <= MAX_RESTART_AFTER_S):
        raise _bad(where, "restart_after_s", value, f"must be seconds in [0, {MAX_RESTART_AFTER_S}]")
    return value


def _table(path, where: str, entry, allowed: Sequence[str]) -> Mapping:
    if not isinstance(entry, dict):
        raise ConfigError(f"{path}: {where}: must be a table")
    unknown = sorted(set(entry) - set(allowed))
    if unknown:
        raise ConfigError(f"{path}: {where}.{unknown[0]}: unknown key; allowed: {', '.join(allowed)}")
    return entry


def _entries(path, raw: Mapping, name: str) -> list:
    entries = raw.get(name) or []
    if not isinstance(entries, list):
        raise ConfigError(f"{path}: {name} must be a list of [[{name}]] tables")
    return entries


def _together(where: str, entry: Mapping, first: str, second: str) -> None:
    if (first in entry) != (second in entry):
        raise ConfigError(f"invalid faults: {where}: {first} and {second} go together")


# ---------------------------------------------------------------- the entries
def _message_fault(path, channel: str, table) -> MessageFault:
    if channel not in CHANNELS:
        raise ConfigError(f"{path}: messages.{channel}: unknown channel; allowed: {', '.join(CHANNELS)}")
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: messages.{channel} must be a table")
    _table(path, f"messages.{channel}", table, MESSAGE_KEYS)
    for key, value in table.items():
        probability = not key.endswith("_ms")
        if not _number(value) or not math.isfinite(value) or value < 0 or (probability and value > 1):
            raise _bad(f"messages.{channel}", key, value,
                       "must be a probability in [0, 1]" if probability else "must be a number >= 0")
    return MessageFault(**{key: float(value) for key, value in table.items()})


def _process_fault(path, n: int, entry) -> ProcessFault:
    where = f"process[{n}]"
    entry = _table(path, where, entry, PROCESS_KEYS)
    role = entry.get("role")
    if role not in (*ROLES, "router"):
        raise _bad(where, "role", role, f"must be one of {', '.join(ROLES)}, router")
    host = entry.get("host") if role == "router" else None
    if role == "router":  # a host's router (mts run --hosts): killed (and restarted) or paused, nothing else
        if not isinstance(host, str):
            raise _bad(where, "host", host, "a router entry needs the name of its host (mts run --hosts)")
        other = sorted(set(entry) & {"stall_ms", "stall_from_step", "partition_at_step", "partition_ms"})
        if other:
            raise ConfigError(f"invalid faults: {where}.{other[0]}: a router is killed or paused, no more")
    node_id = entry.get("id") if role == "searcher" else None
    if role == "searcher" and not isinstance(node_id, int):
        raise _bad(where, "id", node_id, "a searcher entry needs its integer id")
    restart_after_s = entry.get("restart_after_s")
    if restart_after_s is not None:
        _restart_after_s(where, restart_after_s)
        if entry.get("kill_at_step") is None:
            raise ConfigError(f"invalid faults: {where}.restart_after_s: restarts a killed process; "
                              "it needs kill_at_step")
    steps = {key: _step(where, key, entry.get(key)) for key in ("kill_at_step", "pause_at_step", "pause_steps")}
    _together(where, entry, "pause_at_step", "pause_steps")
    stall_ms = entry.get("stall_ms")
    if stall_ms is not None:
        if not _number(stall_ms) or not 0 < stall_ms <= MAX_STALL_MS:
            raise _bad(where, "stall_ms", stall_ms, f"must be milliseconds in (0, {MAX_STALL_MS}] (a longer "
                                                    "stall outlasts the 1 s liveliness lease)")
        if "pause_at_step" in entry:
            raise ConfigError(f"invalid faults: {where}: stall_ms and pause_at_step cannot share an entry "
                              "(a stall's SIGCONT would end the pause)")
    elif "stall_from_step" in entry:
        raise ConfigError(f"invalid faults: {where}.stall_from_step: needs stall_ms")
    stall_from_step = _step(where, "stall_from_step", entry.get("stall_from_step"))
    _together(where, entry, "partition_at_step", "partition_ms")
    partition_at_step = _step(where, "partition_at_step", entry.get("partition_at_step"))
    partition_ms = entry.get("partition_ms")
    if partition_ms is not None and (not _number(partition_ms) or not 0 < partition_ms <= MAX_PARTITION_MS):
        raise _bad(where, "partition_ms", partition_ms, f"must be milliseconds in (0, {MAX_PARTITION_MS}]")
    return ProcessFault(role=role, id=node_id, host=host, restart_after_s=restart_after_s, stall_ms=stall_ms,
                        stall_from_step=stall_from_step or 0, partition_at_step=partition_at_step,
                        partition_ms=partition_ms, **steps)


def _container_fault(path, n: int, entry, services: Sequence[str]) -> ContainerFault:
    where = f"container[{n}]"
    entry = _table(path, where, entry, CONTAINER_KEYS)
    service = entry.get("service")
    if service not in services:
        raise _bad(where, "service", service, f"must be one of {', '.join(services)}")
    for key in ("kill_at_step", "pause_at_step", "pause_steps", "disconnect_at_step", "disconnect_steps"):
        _step(where, key, entry.get(key))
    kinds = [key for key in CONTAINER_KINDS if key in entry]
    if len(kinds) != 1:
        raise ConfigError(f"invalid faults: {where}: needs exactly one of kill_at_step, pause_at_step, "
                          f"disconnect_at_step (one fault per entry){f'; it has {kinds}' if kinds else ''}")
    for at_key, (_, length_key) in CONTAINER_KINDS.items():
        if length_key is None:
            continue
        _together(where, entry, at_key, length_key)
        if service in ("server", "target") and entry.get(length_key, 0) != 0:
            raise _bad(where, length_key, entry[length_key],
                       f"must be 0 for the {service} (the server does no step while the {service} is "
                       f"{'paused' if at_key == 'pause_at_step' else 'cut off'})")
    restart_after_s = entry.get("restart_after_s")
    if restart_after_s is not None:
        _restart_after_s(where, restart_after_s)
        if "kill_at_step" not in entry:
            raise ConfigError(f"invalid faults: {where}.restart_after_s: starts a killed container again; "
                              "it needs kill_at_step")
    kind, length_key = CONTAINER_KINDS[kinds[0]]
    return ContainerFault(service=service, kind=kind, at_step=entry[kinds[0]],
                          steps=entry.get(length_key) if length_key else None, restart_after_s=restart_after_s)


# ---------------------------------------------------------------- the file
def _load(path: str) -> tuple[dict, Faults]:
    """The raw table of ``path`` and its messages and processes (its ``[[container]]`` entries not read)."""
    raw = configfile.load_file(path)
    unknown = sorted(set(raw) - set(TABLES))
    if unknown:
        raise ConfigError(f"{path}: unknown table {unknown[0]!r}; allowed: {', '.join(TABLES)}")
    messages = raw.get("messages") or {}
    if not isinstance(messages, dict):
        raise ConfigError(f"{path}: messages must be a table of [messages.<channel>] tables")
    parsed = {channel: _message_fault(path, channel, table) for channel, table in messages.items()}
    processes = tuple(_process_fault(path, n, e) for n, e in enumerate(_entries(path, raw, "process")))
    return raw, Faults(messages=MappingProxyType(parsed), processes=processes)


def read_faults(path: str) -> Faults:
    """A role's reading of ``--faults FILE``: its messages (and processes); ``[[container]]`` entries are
    ``mts compose``'s, not read here."""
    return _load(path)[1]


def read_run_faults(path: str, *, searcher_ids: Sequence[int]) -> Faults:
    """``mts run``'s: messages and ``[[process]]`` entries, each about a role of the run; no ``[[container]]``."""
    raw, faults = _load(path)
    if raw.get("container"):
        raise ConfigError(f"{path}: [[container]] faults act on docker containers: they need mts compose "
                          "(mts run takes [[process]] entries)")
    ids = list(searcher_ids)
    for fault in faults.processes:
        if fault.role == "searcher" and fault.id not in ids:
            raise ConfigError(f"invalid faults: process id {fault.id} is not a searcher of the run (ids {ids})")
    return faults


def service_names(searcher_ids: Sequence[int]) -> list[str]:
    """The services of ``mts compose``'s swarm: ``server``, ``target``, ``searcher-<id>`` for each searcher."""
    return ["server", "target", *(f"searcher-{i}" for i in searcher_ids)]


def read_compose_faults(path: str, *, searcher_ids: Sequence[int]) -> Faults:
    """``mts compose``'s: messages (the roles apply them) and ``[[container]]`` entries; no ``[[process]]``."""
    raw, faults = _load(path)
    if faults.processes:
        raise ConfigError(f"{path}: [[process]] faults are mts run's (signals to its own processes); "
                          "under mts compose write [[container]] entries")
    services = service_names(searcher_ids)
    containers = tuple(_container_fault(path, n, e, services) for n, e in enumerate(_entries(path, raw, "container")))
    return Faults(messages=faults.messages, containers=containers)


def messages_toml(messages: Mapping[str, MessageFault]) -> str:
    """The ``[messages.<channel>]`` tables as TOML (every key): a faults file of the message faults alone."""
    lines = []
    for channel, fault in messages.items():
        lines.append(f"[messages.{channel}]")
        lines.extend(f"{key} = {getattr(fault, key)!r}" for key in MESSAGE_KEYS)
    return "\n".join(lines) + "\n"
