"""Build a controller from a scenario's ``controller`` section (gains from configs/)."""
from __future__ import annotations


from vehicle.config import ConfigError, Section
from vehicle.model import VehicleModel

from .backstepping import Backstepping, BacksteppingGains
from .base import SafeController
from .pch import FORMS, PHI_FORMS, PCHController, PCHGains
from .underactuated import DOF, UnderactuatedGains, UnderactuatedPCH
from .underactuated_bounded import BoundedShaping, BoundedUnderactuatedPCH

TYPES = ("pch", "underactuated_pch", "backstepping")
# thesis: eq 5.15 as designed; bounded: the saturation-aware form (underactuated_bounded.py)
UNDERACTUATED_FORMS = ("thesis", "bounded")


def build_controller(sec: Section, model: VehicleModel) -> SafeController:
    kind = sec.string("type", choices=TYPES)
    try:
        if kind == "pch":
            ad = sec.section("adaptive") if sec.has("adaptive") else None
            gains = PCHGains(
                Q_hat=sec.vector("Q_hat", 6), D_a=sec.vector("D_a", 6),
                form=sec.string("form", default="literal", choices=FORMS),
                gamma=sec.number("gamma", positive=True) if sec.has("gamma") else None,
                l2_sign=sec.number("l2_sign", default=-1.0),
                adaptive_Q=ad.vector("Q", 6) if ad else None,
                phi_form=ad.string("phi_form", default="corrected", choices=PHI_FORMS) if ad else "corrected",
                theta0=ad.vector("theta0", 6, default=[0.0] * 6) if ad else None)
            inner = PCHController(model, gains)
        elif kind == "underactuated_pch":
            act = sec.raw("actuated", default=["surge", "heave", "pitch", "yaw"])
            if not isinstance(act, list) or any(a not in DOF for a in act):
                raise sec.error("actuated", f"expected a list of axes from {list(DOF)}")
            gains = UnderactuatedGains(
                q_pos=sec.number("q_pos", positive=True), q_ang=sec.number("q_ang", positive=True),
                D_a=sec.vector("D_a", 6), actuated=tuple(act))
            form = sec.string("form", default="thesis", choices=UNDERACTUATED_FORMS)
            if form == "bounded":
                b = sec.section("bounded", default={})
                d = BoundedShaping()
                shaping = BoundedShaping(
                    alpha=b.number("alpha", default=d.alpha, positive=True, hi=1.0),
                    beta=b.number("beta", default=d.beta, positive=True, hi=1.0),
                    heave_share=b.number("heave_share", default=d.heave_share, positive=True, hi=1.0),
                    u_min=b.number("u_min", "m/s", default=d.u_min, positive=True),
                    u_max=b.number("u_max", "m/s", default=d.u_max, positive=True))
                inner = BoundedUnderactuatedPCH(model, gains, shaping)
            else:
                inner = UnderactuatedPCH(model, gains)
        else:
            gains = BacksteppingGains(
                k_e=sec.number("k_e", positive=True), K_phi=sec.vector("K_phi", 3),
                K_z2=sec.vector("K_z2", 2), delta=sec.vector("delta", 3),
                fd_eps=sec.number("fd_eps", "s", default=1e-3, positive=True))
            inner = Backstepping(model, gains)
    except ConfigError:
        raise
    except ValueError as exc:
        raise sec.error("type", f"invalid {kind} gains: {exc}") from None
    return SafeController(inner)
