# The one place for the project's default numbers: the control tick and the world.
"""Defaults shared by the plants, the scenarios, the env and the benchmarks (SI units).

Changing one here changes it everywhere; nothing else in the package writes these numbers.
"""

from __future__ import annotations

__all__ = [
    "DT",
    "TIP_RADIUS",
    "WALL_DAMPING",
    "WALL_DISTANCE",
    "WALL_FRICTION",
    "WALL_STIFFNESS",
]

DT = 1e-3  # s, the control tick and the physics step: the paper's 1 kHz
WALL_DISTANCE = 0.45  # m, wall face from the slave's base along the wall normal
WALL_STIFFNESS = 5000.0  # N/m, contact stiffness of the rubber cover (force = k x penetration)
WALL_DAMPING = 50.0  # N s/m, contact damping
WALL_FRICTION = 0.8  # 1, Coulomb coefficient of the tip on the wall
TIP_RADIUS = 0.02  # m, the tip sphere of planar_2link.urdf, the only body that touches
