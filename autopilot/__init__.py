"""Autopilot: observers, guidance and controllers (pure core), later its process and MAVLink side."""
