# The plant contract: what every physics backend provides, and the registry that builds them.
"""Plants: the two arms, their joint stops and the slave's wall, behind one contract.

A plant is any object with the methods of :class:`Plant` (a :class:`typing.Protocol`), built
by a factory that takes the keywords of :data:`PLANT_KEYWORDS`. Three ship with the package:

* ``"pybullet"``: :class:`~teleop_gym.plants.bullet.TeleopSim` (``plants/bullet.py``, the only
  module that imports PyBullet);
* ``"numpy"``: :class:`~teleop_gym.plants.analytic.AnalyticPlant` (``plants/analytic.py``, the
  same world in numpy);
* ``"mujoco"``: :class:`~teleop_gym.plants.mujoco.MujocoPlant` (``plants/mujoco.py``, the same
  world in MuJoCo; the ``mujoco`` extra, refused by name without it).

A third backend is one file: a class that satisfies :class:`Plant`, made known with
:func:`register_plant` (``tests/toy_plant.py`` is a worked example). The system
(:mod:`teleop_gym.system`) knows only this contract, never a backend.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

from .. import checks
from ..arm import ArmParams

__all__ = [
    "PLANT_KEYWORDS",
    "Plant",
    "PlantState",
    "backends",
    "checked_world",
    "make_plant",
    "register_plant",
    "top_view_extent",
]

# The top-view camera both plants draw with: straight down from CAMERA_HEIGHT m above the
# bases' midpoint, vertical field of view CAMERA_FOV degrees, image up = world +y.
CAMERA_HEIGHT = 3.0
CAMERA_FOV = 40.0


class PlantState(NamedTuple):
    """Joint states of both arms: angles in rad, velocities in rad/s, each of shape (2,)."""

    q_m: np.ndarray
    dq_m: np.ndarray
    q_s: np.ndarray
    dq_s: np.ndarray


# The keywords every plant factory takes (all optional, SI units; defaults in
# teleop_gym.defaults): the true arms, the control tick, the wall and the GUI switch.
PLANT_KEYWORDS = (
    "dt",
    "master_params",
    "slave_params",
    "master_base",
    "slave_base",
    "wall",
    "wall_distance",
    "wall_angle",
    "wall_stiffness",
    "wall_damping",
    "wall_friction",
    "gui",
)


def checked_world(
    *,
    dt,
    master_base,
    slave_base,
    wall_distance,
    wall_angle,
    wall_stiffness,
    wall_damping,
    wall_friction,
) -> dict[str, Any]:
    """The numbers of :data:`PLANT_KEYWORDS` every backend takes, checked the one way: the tick
    (s), the two base positions (m), the wall's pose (m, rad), stiffness (N/m, > 0), damping
    (N s/m) and Coulomb coefficient (>= 0). Returns them as floats and arrays."""
    return {
        "dt": checks.positive("dt", dt, "s"),
        "master_base": checks.vector("master_base", master_base, 3, "m"),
        "slave_base": checks.vector("slave_base", slave_base, 3, "m"),
        "wall_distance": checks.finite("wall_distance", wall_distance),
        "wall_angle": checks.finite("wall_angle", wall_angle),
        "wall_stiffness": checks.positive("wall_stiffness", wall_stiffness, "N/m"),
        "wall_damping": checks.nonnegative("wall_damping", wall_damping, "N s/m"),
        "wall_friction": checks.nonnegative("wall_friction", wall_friction),
    }  # fmt: skip


def set_world(plant: Any, world: dict[str, Any], master_params, slave_params, wall) -> None:
    """Set the world attributes the analytic-model plants share (the numpy and MuJoCo
    plants: ``joint_limits``, the arms' ``*_params`` and bases, ``theta_m``/``theta_s``, the
    wall's ``wall_enabled``, pose, ``wall_normal``, ``k``, ``c``, ``mu`` and ``tip_radius``)
    from :func:`checked_world`'s ``world``; an arm's parameters must be an ``ArmParams`` or
    None (the default arm)."""
    from .. import defaults
    from ..arm import JOINT_LIMITS

    for name, params in (("master_params", master_params), ("slave_params", slave_params)):
        if params is not None and not isinstance(params, ArmParams):
            raise ValueError(f"{name} must be an ArmParams or None, actual value: {params!r}")
    plant.joint_limits = JOINT_LIMITS
    plant.master_params = master_params or ArmParams()
    plant.slave_params = slave_params or ArmParams()
    plant.master_base = world["master_base"]
    plant.slave_base = world["slave_base"]
    plant.theta_m = plant.master_params.theta
    plant.theta_s = plant.slave_params.theta
    plant.wall_enabled = bool(wall)
    plant.wall_distance = world["wall_distance"]
    angle = plant.wall_angle = world["wall_angle"]
    plant.wall_normal = np.array([math.cos(angle), math.sin(angle)])
    plant.k = world["wall_stiffness"]
    plant.c = world["wall_damping"]
    plant.mu = world["wall_friction"]
    plant.tip_radius = defaults.TIP_RADIUS


@runtime_checkable
class Plant(Protocol):
    """What :class:`~teleop_gym.system.TeleopSystem` and the env need of a physics backend.

    Frames: each arm's base frame is world-aligned; joint angles, tip positions and Jacobians
    are in it (:mod:`teleop_gym.arm`). The wall fills ``n . p >= wall_distance`` in the slave
    base frame, ``n = (cos wall_angle, sin wall_angle)``.
    """

    dt: float
    master_params: ArmParams
    slave_params: ArmParams
    wall_enabled: bool
    wall_distance: float

    def reset(self, q_master, q_slave, dq_master=None, dq_slave=None) -> None:
        """Place both arms (rad, rad/s; velocities default to zero); no contact force until
        the next step."""

    def step(self, tau_master, tau_slave) -> None:
        """Apply joint torques (N m, shape (2,)) for one tick: ``tau_master`` includes the
        operator's torque; the wall's force acts on the slave inside the step."""

    def state(self) -> PlantState:
        """``(q_m, dq_m, q_s, dq_s)`` now."""

    def tau_env(self, q_s: np.ndarray | None = None) -> np.ndarray:
        """Joint torque (N m) of the force the slave applied to the environment in the last
        step, ``J_s(q_s)^T F_env`` plus the friction moment, so ``M ddq_s + C dq_s = tau_s -
        tau_env``; ``q_s``: the slave's angles if the caller has them."""

    def contact_force(self) -> np.ndarray:
        """Force the wall exerted on the slave tip in the last step (N, world frame, (3,))."""

    # Optional: ``read_state(out)`` writes ``q_m, dq_m, q_s, dq_s`` and the wall's wrench on
    # the tip (``F_x, F_y``, N; the friction moment, N m) into ``out`` (11,). A plant that has
    # it runs the built-in controllers on the compiled tick (``TeleopSystem``); one without
    # it runs them on the Python halves, with the same numbers.

    def render_rgb(
        self, width: int = 640, height: int = 360, targets: Sequence[Sequence[float]] | None = None
    ) -> np.ndarray:
        """Top view of both arms and the wall, uint8 ``(height, width, 3)``; ``targets``:
        world points (m) to mark."""

    def close(self) -> None:
        """Release what the plant holds; safe to call twice."""


_REGISTRY: dict[str, str | Callable[..., Plant]] = {
    "pybullet": "teleop_gym.plants.bullet:TeleopSim",
    "numpy": "teleop_gym.plants.analytic:AnalyticPlant",
    "mujoco": "teleop_gym.plants.mujoco:MujocoPlant",
}


def top_view_extent(master_base, slave_base, width: int, height: int) -> tuple[float, ...]:
    """``(x_min, x_max, y_min, y_max)`` (m) of the plane of the bases that a top view of
    ``width`` x ``height`` pixels shows (the camera of ``render_rgb``, both plants)."""
    cx = (float(master_base[0]) + float(slave_base[0])) / 2
    cy = (float(master_base[1]) + float(slave_base[1])) / 2
    half_h = CAMERA_HEIGHT * math.tan(math.radians(CAMERA_FOV / 2))
    half_w = half_h * width / height
    return (cx - half_w, cx + half_w, cy - half_h, cy + half_h)


def register_plant(name: str, factory: Callable[..., Plant]) -> None:
    """Make ``backend=name`` build plants with ``factory(**keywords of PLANT_KEYWORDS)``."""
    if not (isinstance(name, str) and name):
        raise ValueError(f"backend name must be a non-empty string, actual value: {name!r}")
    if not callable(factory):
        raise ValueError(f"plant factory must be callable, actual value: {factory!r}")
    _REGISTRY[name] = factory


def backends() -> tuple[str, ...]:
    """The backend names :func:`make_plant` knows."""
    return tuple(_REGISTRY)


def make_plant(backend: str = "pybullet", **kwargs: Any) -> Plant:
    """The plant of ``backend`` built with ``kwargs`` (names among :data:`PLANT_KEYWORDS`)."""
    checks.choice("backend", backend, backends())
    unknown = sorted(set(kwargs) - set(PLANT_KEYWORDS))
    if unknown:
        raise ValueError(f"unknown plant keyword(s) {unknown}, expected some of {PLANT_KEYWORDS}")
    factory = _REGISTRY[backend]
    if isinstance(factory, str):  # a shipped backend, imported on first use
        module, name = factory.split(":")
        factory = getattr(importlib.import_module(module), name)
    return factory(**kwargs)
