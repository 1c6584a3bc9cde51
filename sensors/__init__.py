"""Sensor models (INS, depth, acoustic beacon): pure, seeded, time-stamped, no clock of their own."""
from .beacon import Beacon
from .config import build_sensors, load_sensor_config
from .depth import DepthSensor
from .ins import ChannelNoise, Ins

__all__ = ["Beacon", "DepthSensor", "Ins", "ChannelNoise", "build_sensors", "load_sensor_config"]
