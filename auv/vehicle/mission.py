"""Mission items as MAVLink carries them (MISSION_ITEM_INT), shared by the mission files, the
vehicle's MAVLink side and the ground station.

Positions are geodetic (lat/lon in degrees, altitude in m above the configured origin's
altitude, so a depth d is ``alt = -d``); the vehicle converts them to NED about its origin
with pymap3d. ``command`` is a MAV_CMD number, ``frame`` a MAV_FRAME number.
"""
from __future__ import annotations

from dataclasses import dataclass

# MAV_CMD numbers used by the missions (common dialect)
NAV_WAYPOINT = 16
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
DO_CHANGE_SPEED = 178
SUPPORTED_COMMANDS = (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED)

# MAV_FRAME numbers
FRAME_GLOBAL = 0
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6


@dataclass(frozen=True)
class MissionItem:
    seq: int
    command: int
    frame: int = FRAME_GLOBAL_RELATIVE_ALT
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat: float = 0.0          # deg
    lon: float = 0.0          # deg
    alt: float = 0.0          # m above the origin (negative: depth)


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the NED frame the vehicle works in."""

    lat: float                # deg
    lon: float                # deg
    alt: float = 0.0          # m (the sea surface)


# the harbour of the shipped missions (Leixoes): the origin of a run that names none
DEFAULT_ORIGIN = Origin(41.1780, -8.5980, 0.0)
