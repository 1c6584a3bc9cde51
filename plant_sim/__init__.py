"""Plant simulator: the "true" vehicle integrated with RK4, actuators and the ocean current."""
from .current import CurrentConfig, OceanCurrent
from .plant import Plant
from .simulate import SimResult, simulate

__all__ = ["CurrentConfig", "OceanCurrent", "Plant", "SimResult", "simulate"]
