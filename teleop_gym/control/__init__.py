# Controllers: the paper's predictive PD, the baselines, and the factory that builds them by name.
"""Controllers as pairs of side halves (see :mod:`teleop_gym.control.base`)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..arm import ArmParams
from .base import (
    OBS_BOUND,
    Controller,
    Half,
    Handshake,
    SideView,
    bounded_observation,
    side_observation,
)
from .couplings import PDHalf, PredictivePDHalf, WaveHalf
from .gains import PAPER_E, Gains
from .impedance import ImpedanceLayer
from .residual import ResidualHalf, with_residual

__all__ = [
    "CONTROLLERS",
    "OBS_BOUND",
    "ResidualHalf",
    "bounded_observation",
    "side_observation",
    "with_residual",
    "PAPER_E",
    "Controller",
    "Gains",
    "Half",
    "Handshake",
    "ImpedanceLayer",
    "PDHalf",
    "PredictivePDHalf",
    "SideView",
    "WaveHalf",
    "make_controller",
]

CONTROLLERS = ("predictive_pd", "pd", "wave", "delay_free")


def make_controller(
    spec: str | Controller = "predictive_pd",
    gains: Gains | dict | None = None,
    theta_hat: Any = None,
    dt: float = 1e-3,
    compensation: str = "measured",
    rate_max: float = 0.0,
    wave: dict | None = None,
) -> Controller:
    """Build a controller by name, or pass a user's :class:`Controller` through.

    ``gains``: a :class:`Gains` or a dict of overrides of eq (40). ``theta_hat``: the
    controllers' initial parameter estimate, one 3-vector for both sides or a dict
    ``{"master": ..., "slave": ...}`` (default: the nominal arm's theta). ``compensation``:
    ``"measured"`` or ``"max"`` (predictive PD only). ``rate_max``: the channel's ``T+``,
    used by the wave scheme's ``sqrt(1 - T+)`` gain. ``wave``: ``{"b": ..., "K_w": ...}``.
    """
    if isinstance(spec, Controller):
        return spec
    if spec not in CONTROLLERS:
        raise ValueError(
            f"controller must be one of {CONTROLLERS} or a Controller object, got {spec!r}"
        )
    if gains is None:
        gains = Gains()
    elif isinstance(gains, dict):
        gains = Gains(**gains)
    elif not isinstance(gains, Gains):
        raise ValueError(f"gains must be a Gains, a dict of overrides or None, got {gains!r}")
    theta = _theta_per_side(theta_hat)
    if wave is not None and spec != "wave":
        raise ValueError(f"wave options given for controller {spec!r}; they apply to 'wave' only")
    if compensation != "measured" and spec not in ("predictive_pd",):
        raise ValueError(
            f"compensation={compensation!r} applies to 'predictive_pd' only, not {spec!r}"
        )

    def half(cls, side, **kw):
        return cls(side, gains=gains, theta_hat0=theta[side], dt=dt, **kw)

    if spec in ("predictive_pd", "delay_free"):
        kw = {"compensation": compensation}
        return Controller(
            half(PredictivePDHalf, "master", **kw),
            half(PredictivePDHalf, "slave", **kw),
            spec,
            zero_delay=spec == "delay_free",
        )
    if spec == "pd":
        return Controller(half(PDHalf, "master"), half(PDHalf, "slave"), spec)
    kw = {"rate_max": rate_max, **(wave or {})}
    return Controller(half(WaveHalf, "master", **kw), half(WaveHalf, "slave", **kw), spec)


def _theta_per_side(theta_hat: Any) -> dict[str, np.ndarray]:
    if theta_hat is None:
        nominal = ArmParams().theta
        return {"master": nominal, "slave": nominal}
    if isinstance(theta_hat, dict):
        unknown = set(theta_hat) - {"master", "slave"}
        if unknown:
            raise ValueError(f"theta_hat keys must be 'master'/'slave', got {sorted(unknown)}")
        nominal = ArmParams().theta
        return {s: theta_hat.get(s, nominal) for s in ("master", "slave")}
    return {"master": theta_hat, "slave": theta_hat}  # checked by each ImpedanceLayer
