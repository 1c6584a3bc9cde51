"""Ground station: live telemetry, mission upload, logs and plots (to come)."""
