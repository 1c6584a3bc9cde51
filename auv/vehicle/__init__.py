"""Shared vehicle code: the MARES model, its PCH form, thruster geometry, configs, messages.

Both the plant simulator and the autopilot import this package; it does no I/O other than
reading config files on request, and has no clock.

The names below are loaded on first use (PEP 562): a process that needs only a light
submodule (the ground station: ``auv.vehicle.mission``) does not import the model, and with
it numba (about 0.35 s of every start).
"""
from __future__ import annotations

import importlib
from typing import Any

_LAZY = {"ConfigError": ".config", "VehicleModel": ".model", "VehicleParams": ".model",
         "load_vehicle": ".model", "PCHModel": ".pch", "ThrusterGeometry": ".thrusters"}

__all__ = list(_LAZY)


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(mod, __name__), name)
