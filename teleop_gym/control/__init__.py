# Controllers: the paper's predictive PD, the baselines, and the factory that builds them by name.
"""Controllers as pairs of side halves (see :mod:`teleop_gym.control.base`)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from .. import checks
from ..arm import ArmParams
from ..defaults import DT
from .base import (
    OBS_BOUND,
    Controller,
    Half,
    Handshake,
    SideView,
    bounded_observation,
    side_observation,
)
from .classics import (
    GainCondition,
    PDDampingHalf,
    SmithMasterHalf,
    SmithSlaveHalf,
    TDPAHalf,
    WaveIntegralHalf,
    pd_damping_condition,
)
from .couplings import (
    COMPENSATION_MODES,
    WAVE_DEFAULTS,
    PDHalf,
    PredictivePDHalf,
    WaveHalf,
    resolve_compensation,
)
from .gains import PAPER_E, Gains
from .impedance import ImpedanceLayer
from .residual import ResidualHalf, with_residual

__all__ = [
    "ALL_CONTROLLERS",
    "ENGINE_CONTROLLERS",
    "CLASSICS",
    "COMPENSATION_MODES",
    "CONTROLLERS",
    "GainCondition",
    "PDDampingHalf",
    "SmithMasterHalf",
    "SmithSlaveHalf",
    "TDPAHalf",
    "WaveIntegralHalf",
    "pd_damping_condition",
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
    "TUNINGS",
    "WAVE_DEFAULTS",
    "common_tuning",
    "coupling_stiffness",
    "make_controller",
    "resolve_compensation",
]

# the paper's comparison (its benchmark tables) and the literature's classics (the grid)
CONTROLLERS = ("predictive_pd", "pd", "wave", "delay_free")
CLASSICS = ("pd_damping", "tdpa", "smith", "wave_matched")
ALL_CONTROLLERS = CONTROLLERS + CLASSICS
# the controllers the compiled kernel runs (teleop_gym.kernels.loop's kinds): every built-in one
ENGINE_CONTROLLERS = ALL_CONTROLLERS
# how a named controller's scheme parameters are chosen: "paper" (eq (40) and each scheme's
# published defaults) or "common" (the common tuning rule, :func:`common_tuning`)
TUNINGS = ("paper", "common")


def coupling_stiffness(
    spec: str, gains: Gains | dict | None = None, dt: float = DT, **params: Any
) -> np.ndarray:
    """The delay-free static stiffness (N m/rad per joint, length 2) of a scheme's coupling:
    the torque per radian that the operator feels at the master while the slave is held, once
    everything is at rest, on a channel of zero delay (a packet sent at tick ``k`` is used at
    tick ``k``). ``params``: the scheme's own parameters (``b``, ``K_w``, ``damping``; default:
    its published ones).

    - ``predictive_pd``, ``delay_free``, ``pd``, ``tdpa``, ``smith``: ``Kp``. At rest the
      ``Kd`` term, the passivity controller and the Smith model's correction vanish; the
      predictions equal the states.
    - ``pd_damping``: ``Kp`` (the local damping ``D`` acts on velocity only).
    - ``wave``: ``K_w + b / dt``. With the slave held, the master's wave ``u(k) = sqrt(2b)
      dq_md(k) - v(k - 1)`` and the slave's ``v(k) = -u(k - 1)`` give ``u(k) = sqrt(2b)
      dq_md(k) + u(k - 2)``: ``u = sqrt(2b) dq / (2 dt)`` per radian moved, and the torque
      ``sqrt(2b) u = b / dt`` per radian. With a one-way delay ``T`` the same argument gives
      ``b / T``: the wave's stiffness falls with the delay (Niemeyer and Slotine's transmission
      line behaves as a spring of stiffness ``b / T`` at low frequency).
    - ``wave_matched``: ``b / dt`` (the same waves, no drift spring).
    """
    checks.choice("controller", spec, ALL_CONTROLLERS)
    gains = Gains.from_spec(gains)
    dt = checks.positive("dt", dt, "s")
    kp = np.diag(gains.Kp).astype(float)
    if spec == "wave":
        checks.keys("wave parameters", params, ("b", "K_w"))
        b = checks.positive_vector("wave impedance b", params.get("b", WAVE_DEFAULTS["b"]), 2,
                                   "N m s/rad")  # fmt: skip
        k_w = checks.nonnegative_vector("drift gain K_w", params.get("K_w", WAVE_DEFAULTS["K_w"]),
                                        2, "N m/rad")  # fmt: skip
        return k_w + b / dt
    if spec == "wave_matched":
        checks.keys("wave_matched parameters", params, ("b",))
        b = params.get("b", np.diag(gains.Bbar_m))  # matched: b = Bbar (WaveIntegralHalf)
        return checks.positive_vector("wave impedance b", b, 2, "N m s/rad") / dt
    checks.keys(f"{spec} parameters", params, ("damping",) if spec == "pd_damping" else ())
    return kp


def common_tuning(spec: str, gains: Gains | dict | None = None, dt: float = DT) -> dict:
    """The common tuning rule: every scheme's coupling is tuned so that, without delay, the
    operator feels the same static stiffness, the paper's coupling ``Kp`` (eq (40): 6 and
    2 N m/rad per joint), so that a comparison at a delay compares how each scheme handles the
    delay, not how stiff it was made (:func:`coupling_stiffness` gives each scheme's
    stiffness). Returns the scheme's parameters under the rule, the keywords of
    :func:`make_controller` that set them (``{"wave": ...}`` or ``{"options": ...}``; ``{}``
    where eq (40)'s gains and the scheme's defaults already meet the rule):

    - ``predictive_pd``, ``delay_free``, ``pd``, ``tdpa``, ``smith``, ``pd_damping``: their
      static stiffness is ``Kp`` already; nothing changes (each keeps its own damping: ``Kd``,
      or ``D`` for PD + damping, which the rule leaves to the scheme).
    - ``wave``: ``K_w`` kept, ``b = (Kp - K_w) dt`` per joint (needs ``Kp > K_w``); the
      published ``b = (3, 1)`` is ``b / dt`` = 3000 and 1000 N m/rad, 500 times ``Kp``.
    - ``wave_matched``: ``b = Kp dt`` (no longer matched to ``Bbar``).

    ``gains``: the gains whose ``Kp`` is the target (None: eq (40)); ``dt`` the control tick
    (s). The rule fixes the stiffness without delay only: a wave's ``b / T`` falls with the
    delay, a PD's ``Kp`` does not."""
    checks.choice("controller", spec, ALL_CONTROLLERS)
    gains = Gains.from_spec(gains)
    dt = checks.positive("dt", dt, "s")
    kp = np.diag(gains.Kp).astype(float)
    if spec == "wave":
        k_w = np.array(WAVE_DEFAULTS["K_w"])
        if not np.all(kp > k_w):
            raise ValueError(f"the common tuning of 'wave' needs Kp > K_w = {k_w.tolist()} per "
                             f"joint, actual Kp diagonal: {kp.tolist()}")  # fmt: skip
        return {"wave": {"b": tuple((kp - k_w) * dt), "K_w": tuple(k_w)}}
    if spec == "wave_matched":
        return {"options": {"b": tuple(kp * dt)}}
    return {}


def make_controller(
    spec: str | Controller = "predictive_pd",
    gains: Gains | dict | None = None,
    theta_hat: Any = None,
    dt: float = DT,
    compensation: str = "auto",
    rate_max: float = 0.0,
    wave: dict | None = None,
    symmetric: bool | None = None,
    delay_bounds: tuple[float, float] | None = None,
    options: dict | None = None,
    tuning: str = "paper",
) -> Controller:
    """Build a controller by name, or pass a user's :class:`Controller` through.

    ``gains``: None, a :class:`Gains` or a dict of overrides of eq (40), parsed by
    :meth:`Gains.from_spec` (an unknown name is a ``ValueError`` listing the known ones).
    ``theta_hat``: the controllers' initial parameter estimate, one 3-vector for both sides or
    a dict ``{"master": ..., "slave": ...}`` (default: the nominal arm's theta). ``compensation``:
    ``"auto"`` (default), ``"measured"`` or ``"max"``; other than ``"auto"`` it applies to
    ``predictive_pd`` (and ``delay_free``'s ``"measured"``) only. ``rate_max``: the channel's
    ``T+``, used by the wave scheme's ``sqrt(1 - T+)`` gain. ``wave``: ``{"b": ..., "K_w":
    ...}``. ``symmetric``: whether the channel is symmetric (``Channel.symmetric``: the same
    delay both ways, no loss, no jitter); given, ``"auto"`` is resolved here (``"measured"``
    if symmetric, else ``"max"``) and a ``"measured"`` forced onto an asymmetric channel warns;
    ``None`` leaves ``"auto"`` to :class:`~teleop_gym.system.TeleopSystem`, which resolves it
    from the channel it runs (see :func:`resolve_compensation`).

    The classics (:data:`CLASSICS`, docs/design.md section 16): ``"pd_damping"`` (options
    ``{"damping": D}``; its gain condition is checked against ``delay_bounds = (T*_f, T*_b)``
    (s), stored as ``controller.gain_condition`` and warned about when it fails),
    ``"tdpa"``, ``"smith"`` and ``"wave_matched"`` (options ``{"b": ...}``).

    ``tuning``: ``"paper"`` (the gains and each scheme's published parameters) or
    ``"common"``, the common tuning rule (:func:`common_tuning`: the same delay-free static
    stiffness for every scheme), which sets the wave schemes' ``b`` itself (``wave`` and
    ``options`` must then be left out).
    """
    checks.choice("compensation", compensation, COMPENSATION_MODES)
    checks.choice("tuning", tuning, TUNINGS)
    if symmetric is not None:
        checks.boolean("symmetric", symmetric)
    if isinstance(spec, Controller):
        if tuning != "paper":
            raise ValueError(f"tuning={tuning!r} applies to a controller by name, not to a "
                             f"Controller object ({spec!r})")  # fmt: skip
        if symmetric is None:
            return spec
        return resolve_compensation(spec, bool(symmetric) or spec.zero_delay)
    if spec not in ALL_CONTROLLERS:
        raise ValueError(
            f"controller must be one of {ALL_CONTROLLERS} or a Controller object, actual value: "
            f"{spec!r}"
        )
    gains = Gains.from_spec(gains)
    if tuning == "common":
        if wave is not None or options:
            raise ValueError(
                f"tuning='common' sets {spec!r}'s parameters itself; leave out wave= and "
                f"options=, actual values: wave={wave!r}, options={options!r}"
            )
        rule = common_tuning(spec, gains, dt)
        wave, options = rule.get("wave"), rule.get("options")
    theta = _theta_per_side(theta_hat)
    if wave is not None and spec != "wave":
        raise ValueError(f"wave options given for controller {spec!r}; they apply to 'wave' only")
    if compensation not in ("auto", "measured") and spec not in ("predictive_pd",):
        raise ValueError(
            f"compensation={compensation!r} applies to 'predictive_pd' only, not {spec!r}"
        )

    if options and spec not in ("pd_damping", "wave_matched"):
        raise ValueError(f"options given for controller {spec!r}; it takes none")

    def half(cls, side, **kw):
        return cls(side, gains=gains, theta_hat0=theta[side], dt=dt, **kw)

    if spec in CLASSICS:
        return _classic(spec, half, options or {}, delay_bounds)

    if spec in ("predictive_pd", "delay_free"):
        kw = {"compensation": compensation}
        ctrl = Controller(
            half(PredictivePDHalf, "master", **kw),
            half(PredictivePDHalf, "slave", **kw),
            spec,
            zero_delay=spec == "delay_free",
        )
        if symmetric is not None:
            # delay_free runs over a zero-delay channel, which is symmetric
            resolve_compensation(ctrl, bool(symmetric) or ctrl.zero_delay)
        return ctrl
    if spec == "pd":
        return Controller(half(PDHalf, "master"), half(PDHalf, "slave"), spec)
    kw = {"rate_max": rate_max, **(wave or {})}
    return Controller(half(WaveHalf, "master", **kw), half(WaveHalf, "slave", **kw), spec)


def _classic(spec: str, half, options: dict, delay_bounds) -> Controller:
    if spec == "pd_damping":
        checks.keys("pd_damping options", options, ("damping",))
        ctrl = Controller(half(PDDampingHalf, "master", **options),
                          half(PDDampingHalf, "slave", **options), spec)  # fmt: skip
        ctrl.gain_condition = None  # not checked: no delay bounds, or gains not diagonal
        if delay_bounds is not None:
            kp, b_m, b_s = (ctrl.master.gains.Kp, ctrl.master.total_damping(),
                            ctrl.slave.total_damping())  # fmt: skip
            if all(np.count_nonzero(m - np.diag(np.diag(m))) == 0 for m in (kp, b_m, b_s)):
                condition = pd_damping_condition(kp, b_m, b_s, delay_bounds)
                ctrl.gain_condition = condition
                if not condition.holds:
                    warnings.warn(str(condition), UserWarning, stacklevel=4)
            else:
                warnings.warn("PD + damping gain condition not checked: it is stated for "
                              "diagonal Kp, Bbar and D", UserWarning, stacklevel=4)  # fmt: skip
        return ctrl
    if spec == "tdpa":
        return Controller(half(TDPAHalf, "master"), half(TDPAHalf, "slave"), spec)
    if spec == "smith":
        return Controller(half(SmithMasterHalf, "master"), half(SmithSlaveHalf, "slave"), spec)
    checks.keys("wave_matched options", options, ("b",))
    return Controller(half(WaveIntegralHalf, "master", **options),
                      half(WaveIntegralHalf, "slave", **options), spec)  # fmt: skip


def _theta_per_side(theta_hat: Any) -> dict[str, np.ndarray]:
    if theta_hat is None:
        nominal = ArmParams().theta
        return {"master": nominal, "slave": nominal}
    if isinstance(theta_hat, dict):
        checks.keys("theta_hat", theta_hat, ("master", "slave"))
        nominal = ArmParams().theta
        return {s: theta_hat.get(s, nominal) for s in ("master", "slave")}
    return {"master": theta_hat, "slave": theta_hat}  # checked by each ImpedanceLayer
