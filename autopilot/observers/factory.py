"""Build an observer from a scenario's ``observer`` section."""
from __future__ import annotations

import numpy as np

from vehicle.config import ConfigError, Section
from vehicle.model import VehicleModel

from .ekf import EKF, EKFGains
from .fused import DEAD_RECKONING, DRIFT_FRAMES, FusedGains, FusedObserver
from .lyapunov import LyapunovGains, LyapunovObserver
from .pch import PCHObserver, PCHObserverGains

TYPES = ("pch", "fused", "lyapunov", "ekf")


def build_observer(sec: Section, model: VehicleModel, eta0: np.ndarray, nu0: np.ndarray, t0: float = 0.0):
    kind = sec.string("type", choices=TYPES)
    g = sec.section("gains", default={})
    if kind == "ekf":
        return EKF(model, EKFGains(), eta0, nu0, t0)
    if kind == "lyapunov":
        d = LyapunovGains()
        lg = LyapunovGains(
            fix_rate_hz=g.number("fix_rate_hz", "Hz", default=d.fix_rate_hz, positive=True),
            fix_rates=tuple(g.vector("fix_rates", 3, "1/s", default=list(d.fix_rates))),
            depth_rates=tuple(g.vector("depth_rates", 3, "1/s", default=list(d.depth_rates))),
            att_rate=g.number("att_rate", "1/s", default=d.att_rate, positive=True),
            bias_T=g.number("bias_T", "s", default=d.bias_T, positive=True))
        try:
            return LyapunovObserver(model, lg, eta0, nu0, t0)
        except ValueError as exc:
            raise g.error("fix_rates", f"cannot place the observer poles: {exc}") from None
    try:
        pg = PCHObserverGains(
            lambda_z=g.number("lambda_z", "N/m", default=PCHObserverGains.lambda_z),
            Lambda2=tuple(g.vector("Lambda2", 3, "N m/rad", default=list(PCHObserverGains.Lambda2))),
            D_o1=g.number("D_o1", default=PCHObserverGains.D_o1),
            D_o2=tuple(g.vector("D_o2", 3, default=list(PCHObserverGains.D_o2))),
            D_o3=tuple(g.vector("D_o3", 6, default=list(PCHObserverGains.D_o3))))
    except ConfigError:
        raise
    except ValueError as exc:
        raise g.error("D_o3", str(exc)) from None
    pch = PCHObserver(model, pg, eta0, nu0, t0)
    if kind == "pch":
        return pch
    fg = sec.section("fusion", default={})
    return FusedObserver(pch, FusedGains(
        drift_accel_psd=fg.number("drift_accel_psd", default=FusedGains.drift_accel_psd, nonneg=True),
        pos_psd=fg.number("pos_psd", default=FusedGains.pos_psd, nonneg=True),
        gate_chi2=fg.number("gate_chi2", default=FusedGains.gate_chi2, positive=True),
        dead_reckoning=fg.string("dead_reckoning", default=FusedGains.dead_reckoning, choices=DEAD_RECKONING),
        drift_frame=fg.string("drift_frame", default=FusedGains.drift_frame, choices=DRIFT_FRAMES)))
