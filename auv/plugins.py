"""Registries of the parts a scenario names by ``type:``: controllers, observers and guidance.

Each is a group of Python entry points (``auv.controllers``, ``auv.observers``,
``auv.guidance``); the entry point's name is the ``type:`` a scenario writes, its value names
a plugin class (``"package.module:ClassName"``). The stack's own laws and observers are
registered the same way, in the project's pyproject.toml; an installed package adds its own
in its pyproject.toml::

    [project.entry-points."auv.controllers"]
    pd_feedforward = "auv_pd_feedforward:PDFeedForwardPlugin"

What a plugin class provides (its attributes and static methods; the registry makes no
instance of it) is described for each group in docs/plugins.md. Reading the installed
distributions' metadata takes about 10 ms (once for all groups), so the tables are kept while
the import path is unchanged: the folders on ``sys.path`` and their modification times (installing or removing
a package adds or removes a ``*.dist-info`` folder, which changes its folder's time), so a
package installed while a process runs is seen by the next scenario it loads.
"""
from __future__ import annotations

import difflib
import functools
import os
import sys
from importlib.metadata import EntryPoint, entry_points
from typing import Any

GROUPS = {"controller": "auv.controllers", "observer": "auv.observers", "guidance": "auv.guidance"}


class PluginError(LookupError):
    """No plugin of that name, or one that cannot be loaded."""


def _path_state() -> tuple:
    """The import path and each folder's modification time (what the metadata scan reads)."""
    out = []
    for p in sys.path:
        try:
            out.append((p, os.stat(p or ".").st_mtime_ns))
        except OSError:
            out.append((p, None))
    return tuple(out)


@functools.lru_cache(maxsize=4)
def _scan(state: tuple) -> dict[str, dict[str, EntryPoint]]:
    """Every group's entry points from one read of the installed distributions (a read per
    group took 3 of them: about 32 ms against 10 ms at a process start)."""
    eps = entry_points()
    return {group: {ep.name: ep for ep in eps.select(group=group)} for group in GROUPS.values()}


def _entries(kind: str) -> dict[str, EntryPoint]:
    if kind not in GROUPS:
        raise ValueError(f"unknown plugin kind {kind!r} (one of {sorted(GROUPS)})")
    return dict(_scan(_path_state())[GROUPS[kind]])


def names(kind: str) -> tuple[str, ...]:
    """The registered names of ``kind`` ("controller", "observer", "guidance"), sorted."""
    return tuple(sorted(_entries(kind)))


def lookup(kind: str, name: str) -> Any:
    """The plugin class registered as ``name``; PluginError with the known names otherwise."""
    eps = _entries(kind)
    if name not in eps:
        known = sorted(eps)
        if not known:
            raise PluginError(f"no {kind} plugins are registered (entry point group "
                              f"{GROUPS[kind]!r}): is the project installed? "
                              "(python -m pip install -e .)")
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise PluginError(f"unknown {kind} {name!r}{hint}; known: {', '.join(known)}")
    try:
        return eps[name].load()
    except Exception as exc:                   # a broken third-party package: say which
        raise PluginError(f"{kind} {name!r} ({eps[name].value}) cannot be loaded: "
                          f"{type(exc).__name__}: {exc}") from None
