"""A third backend in one file: what a newcomer writes to add a plant.

``ToyPlant`` integrates the two arms of :mod:`teleop_gym.arm` with explicit Euler (no wall, no
joint stops): a deliberately different integrator, so tests can tell it apart from the shipped
plants. It satisfies :class:`teleop_gym.plants.Plant` and takes the keywords of
:data:`teleop_gym.plants.PLANT_KEYWORDS`; ``register_plant("toy", ToyPlant)`` makes
``backend="toy"`` work everywhere (``gym.make``, ``run_scenario``, the benchmarks).
"""

from __future__ import annotations

import numpy as np

from teleop_gym import checks, defaults
from teleop_gym.arm import ArmParams, forward_dynamics
from teleop_gym.plants import PlantState


class ToyPlant:
    def __init__(
        self,
        *,
        dt=defaults.DT,
        master_params=None,
        slave_params=None,
        master_base=(-1.0, 0.0, 0.1),
        slave_base=(1.0, 0.0, 0.1),
        wall=False,
        wall_distance=defaults.WALL_DISTANCE,
        wall_angle=0.0,
        wall_stiffness=defaults.WALL_STIFFNESS,
        wall_damping=defaults.WALL_DAMPING,
        wall_friction=defaults.WALL_FRICTION,
        gui=False,
    ):
        if wall:
            raise ValueError(f"wall must be False for the toy plant, actual value: {wall!r}")
        self.dt = checks.positive("dt", dt, "s")
        self.master_params = master_params or ArmParams()
        self.slave_params = slave_params or ArmParams()
        self.master_base = np.asarray(master_base, float)
        self.slave_base = np.asarray(slave_base, float)
        self.wall_enabled = False
        self.wall_distance = float(wall_distance)
        self.reset(np.zeros(2), np.zeros(2))

    def reset(self, q_master, q_slave, dq_master=None, dq_slave=None):
        self.x = [np.array(q_master, float), np.zeros(2) if dq_master is None else
                  np.array(dq_master, float), np.array(q_slave, float),
                  np.zeros(2) if dq_slave is None else np.array(dq_slave, float)]  # fmt: skip

    def step(self, tau_master, tau_slave):
        q_m, dq_m, q_s, dq_s = self.x
        a_m = forward_dynamics(
            self.master_params.theta, q_m, dq_m, checks.vector("tau", tau_master)
        )
        a_s = forward_dynamics(self.slave_params.theta, q_s, dq_s, checks.vector("tau", tau_slave))
        dt = self.dt
        self.x = [q_m + dt * dq_m, dq_m + dt * a_m, q_s + dt * dq_s, dq_s + dt * a_s]

    def state(self):
        return PlantState(*(v.copy() for v in self.x))

    def tau_env(self, q_s=None):
        return np.zeros(2)

    def contact_force(self):
        return np.zeros(3)

    def render_rgb(self, width=640, height=360, targets=None):
        return np.zeros((height, width, 3), dtype=np.uint8)

    def close(self):
        pass
