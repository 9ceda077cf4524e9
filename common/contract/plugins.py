"""Plug-in policies at the config edge: ``module:Class`` names and entry points (docs/policies.md).

Importing this module installs :func:`find` as the model's finder (:func:`common.model.protocol.set_finder`),
so every config resolved in a process that imports :mod:`common.contract` (every command, every role, every
campaign worker) can name a plug-in:

- ``"mypkg.sweep:Sweep"``: the class ``Sweep`` of the importable module ``mypkg.sweep``;
- ``"sweep"``: the entry point of that name in the group ``mts.searcher_policies`` (``mts.target_policies``
  for a target policy) of an installed distribution, whose value is such a ``module:Class``.

The class is imported once per process and checked against the protocol. Whatever fails (no such module,
no such attribute, an import that raises, a class without ``decide``) is one :class:`ConfigError` naming the
policy: exit 2 at the command line.
"""

from __future__ import annotations

import importlib
from importlib import metadata

from common.errors import ConfigError
from common.model import protocol

GROUPS = {"searcher": protocol.SEARCHER_GROUP, "target": protocol.TARGET_GROUP}


def find(kind: str, name: str) -> type:
    """The object ``name`` stands for (``kind``: ``searcher`` or ``target``; the model checks it against the
    protocol); :class:`ConfigError` saying why if there is none."""
    target = name
    if ":" not in name:
        found = [ep for ep in metadata.entry_points(group=GROUPS[kind]) if ep.name == name]
        if not found:
            raise ConfigError(f"not built in, not a module:Class, and no installed package registers it under the "
                              f"entry point group {GROUPS[kind]}")
        target = found[0].value
        if ":" not in target:
            raise ConfigError(f"its entry point names {target!r}, not a module:Class")
    module_name, _, attribute = target.partition(":")
    try:
        obj = importlib.import_module(module_name)
    except Exception as exc:  # any error of the user's module is reported, never raised on
        raise ConfigError(f"cannot import {module_name} ({type(exc).__name__}: {exc})") from None
    try:
        for part in attribute.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ConfigError(f"module {module_name} has no {attribute}") from None
    return obj


protocol.set_finder(find)
