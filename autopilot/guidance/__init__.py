"""Guidance: reference trajectories and line-of-sight desired attitude."""
from .los import LineOfSight
from .trajectories import Helix, Reference, SpeedProfile, Waypoints

__all__ = ["Helix", "LineOfSight", "Reference", "SpeedProfile", "Waypoints"]
