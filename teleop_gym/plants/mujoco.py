# The MuJoCo world: master and slave 2-link arms and the wall, as an MJCF built from ArmParams.
"""A third physics backend (``backend="mujoco"``): the same world in MuJoCo, an engine whose soft
contact model (``solref`` / ``solimp``) is independent of Bullet's. The only module that
imports :mod:`mujoco` (the ``mujoco`` extra: ``pip install 'teleop_gym[mujoco]'``).

The model (:func:`world_mjcf`, one MJCF text from the two :class:`~teleop_gym.arm.ArmParams`):

* **Arms.** Each arm is two bodies on hinge joints about z at its base (world-aligned, as in
  PyBullet): body 1 carries ``m1`` at ``lc1`` with ``I1``, body 2 ``m2`` at ``lc2`` with
  ``I2`` (explicit ``<inertial>``, no inertia from the geoms, no armature, no joint damping
  or friction loss), so MuJoCo's joint-space mass matrix is :func:`teleop_gym.arm.mass_matrix`
  to rounding (``tests/test_mujoco.py``: 1e-9). Gravity is off (the arms are horizontal; in
  the other plants gravity does no work on the joints either): the motion is planar.
* **Integrator.** MuJoCo's ``Euler`` integrator is semi-implicit Euler, ``dq' = dq + dt
  M^-1 (tau - C dq + J^T f)``, ``q' = q + dt dq'``, the numpy plant's: in free motion off
  the stops the two plants agree to rounding (1e-9 and better over seconds, tested). The
  step is the control tick (1 kHz by default).
* **Joint stops** (:data:`~teleop_gym.arm.JOINT_LIMITS`) are MuJoCo joint limits made as
  hard as MuJoCo allows and tuned to Bullet's stop: impedance :data:`STOP_IMPEDANCE`
  (``solimplimit`` ``d`` constant) and the direct ``solreflimit = (-d erp / dt^2, -d / dt)``
  with ``erp`` = :data:`STOP_ERP` (0.2), so that the reference acceleration is ``-dq / dt -
  erp depth / dt^2``: the joint loses its velocity into the stop in one tick and is asked
  back at ``erp depth / dt``, the numpy plant's row, up to MuJoCo's regularisation ``1 - d``.
* **The wall** is a box geom whose face is ``n . p = wall_distance`` (slave base frame),
  touched only by the slave's tip sphere (one explicit ``<pair>``, ``condim`` 3, elliptic
  friction cone). MuJoCo's soft contact obeys, on the normal row, ``R f = a_ref - a1`` with
  ``a_ref = -B v - K r`` (``r`` the signed distance, ``-p`` in penetration; ``v = dr/dt``;
  ``a1`` the row's acceleration), ``R = (1 - d) / d * w``, ``d`` the impedance
  (:data:`CONTACT_IMPEDANCE`, constant: ``solimp = (d, d, ...)``) and ``w`` MuJoCo's
  approximate inverse mass of the row (``body_invweight0`` of the tip's body). The direct
  ``solref = (-k0, -b0)`` gives ``K = k0 / d`` and ``B = b0 / d``. **The mapping**: with
  ``k0 = k d R`` and ``b0 = c d R`` (``k`` = ``wall_stiffness``, ``c`` = ``wall_damping``)
  the normal force is

      ``F = k p + c dp/dt - a1 / R``,

  a spring-damper evaluated at the *start* of the tick (explicit, where Bullet's and the
  numpy plant's ``F = k p' + c dp'/dt`` is at its end) plus an added mass ``1 / R`` on the
  contact's normal (``d / (1 - d) / w``: 1 % of the tip's inverse weight at ``d = 0.01``). At
  rest ``a1 = 0`` and ``F = k p`` exactly (tested within 1 %: it is to 1e-6). There is no
  speculative row: the tip enters the wall in the tick of the impact and the spring pushes it
  out from the next tick on (Bullet stops it at the surface within the tick).
* **Friction** is Coulomb's with the same coefficient, ``|f_t| <= mu f_n`` (elliptic cone), on
  the velocity of the tip's surface point at the contact (MuJoCo's contact point, half the
  penetration inside the sphere). MuJoCo's friction is soft too: a sticking contact creeps at
  ``v = R_f dt F_t`` under a tangential load ``F_t``, with ``R_f = R / impratio`` and
  ``impratio`` = :data:`IMPRATIO`, and the friction rows aim at ``a_ref = -v / dt`` (direct
  ``solreffriction``). At the defaults the creep is about 1e-5 m/s per N (tested).

``contact_force()`` is the wall's force on the tip in the last step (from
:func:`mujoco.mj_contactForce`, world frame) and ``tau_env()`` its joint torque ``J_s(q_s)^T
F_env`` plus the moment about the tip centre, as the other plants compute it. ``render_rgb``
renders the model with MuJoCo's OpenGL renderer (EGL when there is no display) from a camera
at the shared top view (:data:`~teleop_gym.plants.CAMERA_HEIGHT`, :data:`CAMERA_FOV`).
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Sequence

import numpy as np

from .. import checks, defaults
from ..arm import JOINT_LIMITS, ArmParams, jacobian
from . import CAMERA_FOV, CAMERA_HEIGHT, PlantState, checked_world, set_world

try:
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        os.environ.setdefault("MUJOCO_GL", "egl")  # headless: render offscreen with EGL
    import mujoco
except ImportError as _err:  # pragma: no cover - exercised by the refusal test
    raise ImportError(
        "backend 'mujoco' needs the mujoco package (MuJoCo's Python bindings): "
        "pip install 'teleop_gym[mujoco]'"
    ) from _err

__all__ = [
    "CONTACT_IMPEDANCE",
    "IMPRATIO",
    "STOP_ERP",
    "STOP_IMPEDANCE",
    "MujocoPlant",
    "world_mjcf",
]

CONTACT_IMPEDANCE = 0.01  # d of the wall's contact (solimp dmin = dmax): added mass d/(1-d)/w
IMPRATIO = 3000.0  # friction-to-normal impedance ratio: the friction rows' R_f = R / IMPRATIO
STOP_IMPEDANCE = 0.9999  # d of the joint stops (MuJoCo's largest): nearly hard
STOP_ERP = 0.2  # the stops' error reduction per tick, Bullet's (the numpy plant's STOP_ERP)
SOLVER_TOLERANCE = 1e-12  # Newton solver's tolerance (its few rows converge in a few steps)
_WALL_HALF = (0.02, 0.4, 0.15)  # m, half sizes of the wall box (wall.urdf's 0.04 x 0.8 x 0.3)
_SIDES = ("master", "slave")


def _f(x: float) -> str:
    return repr(float(x))


def _arm(side: str, p: ArmParams, base: np.ndarray, rgba: tuple[str, str]) -> str:
    (lo1, hi1), (lo2, hi2) = JOINT_LIMITS
    r = _f(defaults.TIP_RADIUS)

    def joint(i: int, lo: float, hi: float) -> str:
        return (
            f'<joint name="{side}_joint{i}" type="hinge" axis="0 0 1" '
            f'range="{_f(lo)} {_f(hi)}" limited="true" damping="0" armature="0" frictionloss="0"/>'
        )

    def link(length: float, width: float, colour: str) -> str:
        return (f'<geom type="box" pos="{_f(length / 2)} 0 0" size="{_f(length / 2)} '
                f'{_f(width / 2)} 0.015" rgba="{colour}" contype="0" conaffinity="0" '
                'mass="0"/>')  # fmt: skip

    return f"""
    <body name="{side}_link1" pos="{_f(base[0])} {_f(base[1])} {_f(base[2])}">
      {joint(1, lo1, hi1)}
      <inertial pos="{_f(p.lc1)} 0 0" mass="{_f(p.m1)}" diaginertia="{_f(p.I1)} {_f(p.I1)} {_f(p.I1)}"/>
      {link(p.l1, 0.04, rgba[0])}
      <body name="{side}_link2" pos="{_f(p.l1)} 0 0">
        {joint(2, lo2, hi2)}
        <inertial pos="{_f(p.lc2)} 0 0" mass="{_f(p.m2)}" diaginertia="{_f(p.I2)} {_f(p.I2)} {_f(p.I2)}"/>
        {link(p.l2, 0.03, rgba[1])}
        <geom name="{side}_tip" type="sphere" pos="{_f(p.l2)} 0 0" size="{r}" mass="0"
              rgba="0.8 0.8 0.8 1" contype="0" conaffinity="0"/>
      </body>
    </body>"""  # noqa: E501


def world_mjcf(
    *,
    dt: float = defaults.DT,
    master_params: ArmParams | None = None,
    slave_params: ArmParams | None = None,
    master_base: Sequence[float] = (-1.0, 0.0, 0.1),
    slave_base: Sequence[float] = (1.0, 0.0, 0.1),
    wall: bool = True,
    wall_distance: float = defaults.WALL_DISTANCE,
    wall_angle: float = 0.0,
    wall_friction: float = defaults.WALL_FRICTION,
    solref: tuple[float, float] = (-1.0, -1.0),
) -> str:
    """MJCF text of the world (both arms, the wall, the top camera). ``solref``: the wall
    pair's direct ``(-k0, -b0)``; :class:`MujocoPlant` sets it from the stiffness mapping
    after compiling (it needs the compiled inverse weight ``w``)."""
    mp, sp = master_params or ArmParams(), slave_params or ArmParams()
    mb, sb = np.asarray(master_base, float), np.asarray(slave_base, float)
    d_stop = STOP_IMPEDANCE
    stop_ref = f"{_f(-d_stop * STOP_ERP / dt**2)} {_f(-d_stop / dt)}"
    stop_imp = f"{_f(d_stop)} {_f(d_stop)} 0.001 0.5 2"
    centre = (mb + sb) / 2
    eye = centre + (0.0, 0.0, CAMERA_HEIGHT)
    wall_xml = pair = ""
    if wall:
        n = np.array([math.cos(wall_angle), math.sin(wall_angle), 0.0])
        c = sb + (wall_distance + _WALL_HALF[0]) * n
        size = " ".join(_f(v) for v in _WALL_HALF)
        wall_xml = (f'<geom name="wall" type="box" pos="{_f(c[0])} {_f(c[1])} {_f(c[2])}" '
                    f'euler="0 0 {_f(wall_angle)}" size="{size}" rgba="0.15 0.15 0.15 1" '
                    'contype="0" conaffinity="0"/>')  # fmt: skip
        d = CONTACT_IMPEDANCE
        mu = _f(wall_friction)
        pair = (f'<contact><pair geom1="slave_tip" geom2="wall" condim="3" '
                f'friction="{mu} {mu} 0 0 0" solref="{_f(solref[0])} {_f(solref[1])}" '
                f'solreffriction="-1 {_f(-d / dt)}" solimp="{_f(d)} {_f(d)} 0.001 0.5 2" '
                'margin="0" gap="0"/></contact>')  # fmt: skip
    return f"""<mujoco model="teleop_gym">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{_f(dt)}" gravity="0 0 0" integrator="Euler" cone="elliptic"
          impratio="{_f(IMPRATIO)}" solver="Newton" iterations="100"
          tolerance="{_f(SOLVER_TOLERANCE)}"/>
  <visual><global offwidth="4096" offheight="4096"/><headlight ambient="0.5 0.5 0.5"/></visual>
  <default><joint solreflimit="{stop_ref}" solimplimit="{stop_imp}"/></default>
  <worldbody>
    <camera name="top" pos="{_f(eye[0])} {_f(eye[1])} {_f(eye[2])}" fovy="{_f(CAMERA_FOV)}"/>
    <geom name="floor" type="plane" size="3 2 0.01" rgba="0.93 0.93 0.93 1" contype="0"
          conaffinity="0"/>
    {_arm("master", mp, mb, ("0.2 0.4 0.8 1", "0.9 0.5 0.1 1"))}
    {_arm("slave", sp, sb, ("0.2 0.4 0.8 1", "0.9 0.5 0.1 1"))}
    {wall_xml}
  </worldbody>
  {pair}
</mujoco>
"""


class MujocoPlant:
    """Master and slave arms, their joint stops and the slave's wall, in MuJoCo.

    The keywords of :data:`teleop_gym.plants.PLANT_KEYWORDS` with the other plants' defaults;
    ``gui`` must be False (``render_rgb`` draws frames headless).
    """

    def __init__(
        self,
        *,
        dt: float = defaults.DT,
        master_params: ArmParams | None = None,
        slave_params: ArmParams | None = None,
        master_base: Sequence[float] = (-1.0, 0.0, 0.1),
        slave_base: Sequence[float] = (1.0, 0.0, 0.1),
        wall: bool = True,
        wall_distance: float = defaults.WALL_DISTANCE,
        wall_angle: float = 0.0,
        wall_stiffness: float = defaults.WALL_STIFFNESS,
        wall_damping: float = defaults.WALL_DAMPING,
        wall_friction: float = defaults.WALL_FRICTION,
        gui: bool = False,
    ) -> None:
        self._model = None  # set first, so close() works if init fails
        world = checked_world(
            dt=dt, master_base=master_base, slave_base=slave_base, wall_distance=wall_distance,
            wall_angle=wall_angle, wall_stiffness=wall_stiffness, wall_damping=wall_damping,
            wall_friction=wall_friction,
        )  # fmt: skip
        self.dt = world["dt"]
        if checks.boolean("gui", gui):
            raise ValueError(
                "gui must be False for the mujoco plant (it opens no viewer; render_rgb "
                f"draws it), actual value: {gui!r}"
            )
        set_world(self, world, master_params, slave_params, wall)
        self._viewer = None  # no GUI: the compiled tick may pass its checked torques as they are
        self.mjcf = world_mjcf(
            dt=self.dt, master_params=self.master_params, slave_params=self.slave_params,
            master_base=self.master_base, slave_base=self.slave_base, wall=self.wall_enabled,
            wall_distance=self.wall_distance, wall_angle=self.wall_angle,
            wall_friction=self.mu,
        )  # fmt: skip
        m = mujoco.MjModel.from_xml_string(self.mjcf)
        self._data = mujoco.MjData(m)
        self._model = m
        self._tip = m.geom("slave_tip").id
        if self.wall_enabled:
            # the stiffness mapping (module docstring): R = (1 - d) / d * w, k0 = k d R, b0 = c d R
            d = CONTACT_IMPEDANCE
            self.inverse_weight = float(m.body_invweight0[m.body("slave_link2").id, 0])
            self.regularisation = (1.0 - d) / d * self.inverse_weight
            m.pair_solref[0] = (-self.k * d * self.regularisation,
                                -self.c * d * self.regularisation)  # fmt: skip
        self._renderer = None
        self._markers = 0
        self._wrench = np.zeros(3)  # the wall's force on the tip (x, y) and its moment (z)
        self._f6 = np.zeros(6)
        self.reset(np.zeros(2), np.zeros(2))

    # ----------------------------------------------------------------------------- physics

    def _live(self):
        if self._model is None:
            raise RuntimeError("MujocoPlant is closed")
        return self._model, self._data

    def reset(self, q_master, q_slave, dq_master=None, dq_slave=None) -> None:
        """Place both arms (rad, rad/s; velocities default to zero); no contact force until
        the next step."""
        m, d = self._live()
        q_m = checks.vector("q_master", q_master, 2, "rad")
        q_s = checks.vector("q_slave", q_slave, 2, "rad")
        dq_m = np.zeros(2) if dq_master is None else checks.vector("dq_master", dq_master)
        dq_s = np.zeros(2) if dq_slave is None else checks.vector("dq_slave", dq_slave)
        mujoco.mj_resetData(m, d)
        d.qpos[:] = (*q_m, *q_s)
        d.qvel[:] = (*dq_m, *dq_s)
        mujoco.mj_forward(m, d)
        self._wrench[:] = 0.0

    def step(self, tau_master, tau_slave) -> None:
        """Apply joint torques (N m, shape (2,)) for one tick and advance the physics."""
        self._live()
        self.step_unchecked((*_torque(tau_master, "tau_master"),
                             *_torque(tau_slave, "tau_slave")))  # fmt: skip

    def step_unchecked(self, tau: Sequence[float]) -> None:
        """:meth:`step` with ``tau = (tau_m1, tau_m2, tau_s1, tau_s2)``, four finite floats the
        caller has checked (the compiled tick's)."""
        m, d = self._model, self._data
        d.qfrc_applied[:] = tau
        mujoco.mj_step(m, d)
        # the contacts and forces of the step are those of its start (mj_step's forward pass)
        if d.ncon:
            self._read_contact(m, d)
        else:
            self._wrench[:] = 0.0

    def _read_contact(self, m, d) -> None:
        """The wall's force on the tip (world, N) and its moment about the tip centre (N m),
        summed over the step's contacts (geom1 is the tip: MuJoCo's force in the contact
        frame is the tip's on the wall)."""
        fx = fy = moment = 0.0
        centre = d.geom_xpos[self._tip]
        for i in range(d.ncon):
            con = d.contact[i]
            if con.efc_address < 0:  # an inactive contact (none with margin = gap = 0)
                continue
            mujoco.mj_contactForce(m, d, i, self._f6)
            force = -(con.frame.reshape(3, 3).T @ self._f6[:3])
            arm = con.pos - centre
            fx += force[0]
            fy += force[1]
            moment += arm[0] * force[1] - arm[1] * force[0]
        self._wrench[:] = (fx, fy, moment)

    def state(self) -> PlantState:
        """``(q_m, dq_m, q_s, dq_s)`` in rad and rad/s."""
        _, d = self._live()
        q, v = d.qpos, d.qvel
        return PlantState(q[0:2].copy(), v[0:2].copy(), q[2:4].copy(), v[2:4].copy())

    def read_state(self, out: np.ndarray) -> None:
        """``q_m, dq_m, q_s, dq_s`` and the wall's wrench on the tip (``F_x, F_y`` in N, the
        moment in N m) into ``out`` (11,): what a compiled system measures each tick."""
        d = self._data
        q, v = d.qpos, d.qvel
        out[0:2] = q[0:2]
        out[2:4] = v[0:2]
        out[4:6] = q[2:4]
        out[6:8] = v[2:4]
        out[8:11] = self._wrench

    def contact_force(self) -> np.ndarray:
        """Force the wall exerted on the slave tip in the last step (N, world frame, (3,))."""
        self._live()
        return np.array([self._wrench[0], self._wrench[1], 0.0])

    def tau_env(self, q_s: np.ndarray | None = None) -> np.ndarray:
        """``J_s(q_s)^T F_env`` plus the moment of the wall's force about the tip centre (N m),
        as the other plants: ``F_env = -contact_force()[:2]``, ``J_s`` at the current ``q_s``
        (the force acted over the last step, from its start: an O(dt |dq_s|) lag)."""
        _, d = self._live()
        f1, f2, moment = self._wrench.tolist()
        if not (f1 or f2):
            return np.zeros(2)
        q = d.qpos[2:4].copy() if q_s is None else np.asarray(q_s, dtype=float)
        return jacobian(self.slave_params, q).T @ np.array((-f1, -f2)) - moment

    def mass_matrix(self, side: str, q: Sequence[float]) -> np.ndarray:
        """MuJoCo's joint-space mass matrix of ``side`` ("master" or "slave") at ``q``."""
        m, _ = self._live()
        i = 2 * _SIDES.index(checks.choice("side", side, _SIDES))
        probe = mujoco.MjData(m)
        probe.qpos[i : i + 2] = checks.vector("q", q, 2, "rad")
        mujoco.mj_forward(m, probe)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, probe, full)
        return full[i : i + 2, i : i + 2].copy()

    # ----------------------------------------------------------------------------- drawing

    def render_rgb(
        self,
        width: int = 640,
        height: int = 360,
        targets: Sequence[Sequence[float]] | None = None,
    ) -> np.ndarray:
        """Top view of both arms and the wall, uint8 ``(height, width, 3)``, from the shared
        camera (``CAMERA_HEIGHT`` m above the bases' midpoint, ``CAMERA_FOV`` degrees, image
        up = world +y); ``targets``: world points (m; 2 values: at the arms' height) drawn as
        red spheres."""
        m, d = self._live()
        for name, value in (("width", width), ("height", height)):
            if not (isinstance(value, int) and 1 <= value <= 4096):
                raise ValueError(f"{name} must be an int in [1, 4096], actual value: {value!r}")
        if self._renderer is None or (self._renderer.height, self._renderer.width) != (
            height,
            width,
        ):
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(m, height, width)
        r = self._renderer
        r.update_scene(d, camera="top")
        for index, point in enumerate(targets or ()):
            p = np.asarray(point, dtype=float)
            if p.shape == (2,):
                p = np.append(p, self.slave_base[2])
            p = checks.vector(f"targets[{index}]", p, 3)
            scene = r.scene
            if scene.ngeom >= scene.maxgeom:
                break
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                                np.array([0.025, 0.0, 0.0]), p, np.eye(3).ravel(),
                                np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32))  # fmt: skip
            scene.ngeom += 1
        return np.ascontiguousarray(r.render()[:, :, :3])

    def close(self) -> None:
        """Release the renderer and the model; safe to call twice."""
        renderer, self._renderer = getattr(self, "_renderer", None), None
        if renderer is not None:
            renderer.close()
        self._model = None

    def __enter__(self) -> MujocoPlant:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


def _torque(value, name: str) -> tuple[float, float]:
    tau = np.asarray(value, dtype=float)
    if tau.shape != (2,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"{name} must be 2 finite torques (N m), got {value!r}")
    return float(tau[0]), float(tau[1])
