# The composition root: every knob of a teleoperator parsed once, and the one place that builds it.
"""One configuration object and one builder for a teleoperation system.

:class:`TeleopConfig` holds everything but the agent: the scenario, the delay channel spec,
the controller (name, :class:`~teleop_gym.control.Controller` or factory) with its gains,
parameter estimate and compensation mode, the true plants, the wall, the faults, the backend,
the scripted operator's noise and the run's duration. :meth:`TeleopConfig.make` validates and
normalises each value once (a bad value raises ``ValueError`` naming it); the object is
frozen. :func:`build_system` turns it into a :class:`~teleop_gym.system.TeleopSystem`, and is
what the env, the runner, the robustness and speed benchmarks and the baselines call; no other
module constructs a system. :func:`delay_free_twin` is the same configuration at ``T = 0``
(the reference of the delay-free deviation, the paper's objective 4).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from . import checks, defaults
from .arm import ArmParams
from .channel import make_channel
from .control import COMPENSATION_MODES, TUNINGS, Controller, Gains, make_controller
from .faults import FaultSet, make_faults
from .scenarios import Scenario, get_scenario

__all__ = ["MAX_DELAY_BOUND", "TeleopConfig", "build_system", "delay_free_twin"]

MAX_DELAY_BOUND = 60.0  # s, largest declared T*: the halves keep T* / 1 ms ticks of history


@dataclass(frozen=True)
class TeleopConfig:
    """Every knob of one teleoperation system (SI units); build with :meth:`make`.

    | field | meaning |
    |---|---|
    | `scenario` | the :class:`~teleop_gym.scenarios.Scenario` (operator, phases, start, windows) |
    | `delay` | channel spec (anything :func:`~teleop_gym.channel.make_channel` takes) |
    | `controller` | name in :data:`~teleop_gym.control.CONTROLLERS`, a Controller, or a factory |
    | `gains` | :class:`~teleop_gym.control.Gains` |
    | `theta_hat` | the controllers' initial parameter estimate (None: the nominal arm's) |
    | `compensation` | predictive PD's `"auto"`, `"measured"` or `"max"` |
    | `tuning` | `"paper"`, or `"common"`: the common tuning rule (`control.common_tuning`) |
    | `master_params`, `slave_params` | the true plants (None: the URDF arm) |
    | `wall`, `wall_distance` | whether the wall exists; its face from the slave base, m |
    | `wall_stiffness`, `wall_damping`, `wall_friction` | N/m, N s/m, Coulomb coefficient |
    | `faults` | a :class:`~teleop_gym.faults.FaultSet` |
    | `backend` | `"pybullet"` or `"numpy"` |
    | `operator_kwargs` | keywords of the scripted operator (e.g. `noise_std`, N m) |
    | `duration` | s |
    | `dt` | the control tick, s |
    | `gui` | open PyBullet's GUI (needs a display) |
    """

    scenario: Scenario
    delay: Any
    controller: Any = "predictive_pd"
    gains: Gains = field(default_factory=Gains)
    theta_hat: Any = None
    compensation: str = "auto"
    tuning: str = "paper"
    master_params: ArmParams | None = None
    slave_params: ArmParams | None = None
    wall: bool = False
    wall_distance: float = defaults.WALL_DISTANCE
    wall_stiffness: float = defaults.WALL_STIFFNESS
    wall_damping: float = defaults.WALL_DAMPING
    wall_friction: float = defaults.WALL_FRICTION
    faults: FaultSet = field(default_factory=FaultSet)
    backend: str = "pybullet"
    operator_kwargs: Mapping[str, Any] = field(default_factory=dict)
    duration: float = 35.0
    dt: float = defaults.DT
    gui: bool = False

    @classmethod
    def make(
        cls,
        scenario: str | Scenario = "case1.1",
        *,
        delay: Any = None,
        controller: Any = "predictive_pd",
        gains: Any = None,
        theta_hat: Any = None,
        compensation: str = "auto",
        tuning: str = "paper",
        master_params: Any = None,
        slave_params: Any = None,
        wall: bool | None = None,
        wall_distance: float | None = None,
        wall_stiffness: float = defaults.WALL_STIFFNESS,
        wall_damping: float = defaults.WALL_DAMPING,
        wall_friction: float = defaults.WALL_FRICTION,
        faults: Any = None,
        backend: str = "pybullet",
        operator_noise: float = 0.0,
        operator_kwargs: Mapping[str, Any] | None = None,
        duration: float | None = None,
        gui: bool = False,
    ) -> TeleopConfig:
        """Parse and validate every knob; the scenario supplies delay, wall and duration
        unless they are given."""
        sc = get_scenario(scenario)
        from .plants import backends

        checks.choice("backend", backend, backends())
        delay = sc.delay if delay is None else delay
        t_max = make_channel(copy.deepcopy(delay)).t_max  # a bad spec fails here, once
        if t_max > MAX_DELAY_BOUND:
            raise ValueError(
                f"delay bound T* must be <= {MAX_DELAY_BOUND} s (each half keeps T* / 1 ms "
                f"ticks of history), actual value: {t_max!r}"
            )
        if not (
            isinstance(controller, (str, Controller))
            or (callable(controller) and not isinstance(controller, str))
        ):
            raise ValueError(
                "controller must be a name, a Controller or a factory returning one, "
                f"actual value: {controller!r}"
            )
        checks.choice("compensation", compensation, COMPENSATION_MODES)
        checks.choice("tuning", tuning, TUNINGS)
        if tuning != "paper" and not isinstance(controller, str):
            raise ValueError(f"tuning={tuning!r} applies to a controller by name, actual "
                             f"controller: {controller!r}")  # fmt: skip
        noise = checks.nonnegative("operator_noise", operator_noise, "N m")
        op_kwargs = dict(operator_kwargs or {})
        if noise:
            op_kwargs["noise_std"] = noise
        return cls(
            scenario=sc,
            delay=delay,
            controller=controller,
            gains=Gains.from_spec(gains),
            theta_hat=theta_hat,
            compensation=compensation,
            tuning=tuning,
            master_params=_params("master_params", master_params),
            slave_params=_params("slave_params", slave_params),
            wall=sc.contact if wall is None else checks.boolean("wall", wall),
            wall_distance=sc.wall_distance
            if wall_distance is None
            else checks.finite("wall_distance", wall_distance),
            wall_stiffness=checks.positive("wall_stiffness", wall_stiffness, "N/m"),
            wall_damping=checks.nonnegative("wall_damping", wall_damping, "N s/m"),
            wall_friction=checks.nonnegative("wall_friction", wall_friction),
            faults=make_faults(faults),
            backend=backend,
            operator_kwargs=op_kwargs,
            duration=sc.duration if duration is None else _duration(duration),
            gui=checks.boolean("gui", gui),
        )

    def replace(self, **changes: Any) -> TeleopConfig:
        """A copy with ``changes`` (already valid values of the fields)."""
        return dataclasses.replace(self, **changes)

    @property
    def n_ticks(self) -> int:
        """Control ticks of one run of ``duration``."""
        return int(round(self.duration / self.dt))

    def plant_kwargs(self) -> dict[str, Any]:
        """The plant's keywords (:class:`~teleop_gym.plants.Plant`), plant faults applied."""
        kwargs = dict(
            master_params=self.master_params,
            slave_params=self.slave_params,
            wall=self.wall,
            wall_distance=self.wall_distance,
            wall_stiffness=self.wall_stiffness,
            wall_damping=self.wall_damping,
            wall_friction=self.wall_friction,
            dt=self.dt,
        )
        if self.gui:
            kwargs["gui"] = True
        return self.faults.plant_kwargs(kwargs)

    def build_system(self, operator: Any = "scripted", copy_controller: bool = True,
                     compiled: bool = True):  # fmt: skip
        """:func:`build_system` of this config."""
        return build_system(self, operator, copy_controller, compiled)

    def make_operator(self, target: Any = None):
        """The scenario's scripted operator on the true master (``reset(rng)`` before use)."""
        params = self.master_params if self.master_params is not None else ArmParams()
        return self.scenario.make_operator(params, target=target, **self.operator_kwargs)

    def make_controller(self, channel, copy_controller: bool = True) -> Controller:
        """A fresh controller for ``channel``. A Controller spec is copied unless
        ``copy_controller`` is False: one config may serve several systems, e.g. the envs of a
        vector env; a factory is called anew."""
        spec = self.controller
        if isinstance(spec, Controller) and copy_controller:
            spec = copy.deepcopy(spec)
        elif callable(spec) and not isinstance(spec, str):
            spec = spec()
            if not isinstance(spec, Controller):
                raise ValueError(
                    f"controller factory must return a Controller, actual value: {spec!r}"
                )
        rate = max(channel.forward.profile.rate_max, channel.backward.profile.rate_max)
        return make_controller(
            spec,
            gains=self.gains,
            theta_hat=self.theta_hat,
            dt=self.dt,
            compensation=self.compensation,
            rate_max=rate,
            delay_bounds=(channel.forward.t_max, channel.backward.t_max),
            tuning=self.tuning,
        )


def build_system(
    config: TeleopConfig,
    operator: Any = "scripted",
    copy_controller: bool = True,
    compiled: bool = True,
):
    """The :class:`~teleop_gym.system.TeleopSystem` of ``config``: a fresh channel, controller
    and plant. ``operator``: ``"scripted"`` (the scenario's, from ``config``), None (the
    caller sets ``system.operator`` before each reset, e.g. for a new task target) or an
    operator object. ``copy_controller``: see :meth:`TeleopConfig.make_controller`.
    ``compiled``: run a built-in controller (by name, without faults) on the compiled tick
    (:class:`teleop_gym.batch.CompiledTick`); False: on its Python halves, channel and
    operator (the reference the tests hold the kernel to)."""
    from .plants import make_plant
    from .system import TeleopSystem

    channel = make_channel(copy.deepcopy(config.delay), dt=config.dt)
    controller = config.make_controller(channel, copy_controller)
    plant = make_plant(config.backend, **config.plant_kwargs())
    if isinstance(operator, str):
        checks.choice("operator", operator, ("scripted",))
        operator = config.make_operator()
    from .control import ENGINE_CONTROLLERS

    kernel = compiled and not config.faults and config.controller in ENGINE_CONTROLLERS
    return TeleopSystem(plant, channel, controller, operator, dt=config.dt, faults=config.faults,
                        compiled=config if kernel else None)  # fmt: skip


def delay_free_twin(config: TeleopConfig) -> TeleopConfig:
    """The same system at ``T = 0``: same controller, plants, faults, operator and duration."""
    return config.replace(delay=0.0, gui=False)


def _duration(value: Any) -> float:
    duration = checks.positive("duration", value, "s")
    if duration < defaults.DT:
        raise ValueError(
            f"duration must be at least one control tick ({defaults.DT} s), actual value: {value!r}"
        )
    return duration


def _params(name: str, value: Any) -> ArmParams | None:
    if value is None or isinstance(value, ArmParams):
        return value
    if isinstance(value, Mapping):
        checks.keys(name, value, [f.name for f in dataclasses.fields(ArmParams)])
        return ArmParams(**value)
    raise ValueError(
        f"{name} must be an ArmParams, a dict of its fields or None, actual value: {value!r}"
    )
