# The PyBullet world: master and slave 2-link arms, the wall, torques in, states and contact out.
"""Physics of the teleoperator: the only module that imports PyBullet.

Frames and conventions
----------------------
* World: z up, gravity ``-9.81`` m/s^2 along z. The arms are horizontal (joint axes along z),
  so gravity does no work on the joints.
* Each arm's base frame is world-aligned (no rotation), at ``master_base`` (default
  ``(-1, 0, 0.1)``) and ``slave_base`` (default ``(+1, 0, 0.1)``) m; joint angles, tip
  positions (:func:`teleop_gym.arm.forward_kinematics`) and Jacobians are in that frame,
  so a planar force in the base frame is the world ``(x, y)`` force.
* The wall stands on the slave side. Its face is the line ``n . p = wall_distance`` in the
  slave base plane, with unit normal ``n = (cos wall_angle, sin wall_angle)``; the wall fills
  ``n . p >= wall_distance``. The tip is a sphere of radius :data:`TIP_RADIUS`, so it touches
  the wall when its centre reaches ``n . p = wall_distance - TIP_RADIUS``.
* After construction both arms rest at :data:`HOME_Q`; :meth:`TeleopSim.reset` does not
  check for penetration, so a start inside the wall produces a large contact force.
* :meth:`TeleopSim.contact_force` is the force the wall exerts *on the tip* (world frame, N);
  :meth:`TeleopSim.tau_env` is the joint torque of the force the slave applies *to the
  environment*, so that ``M ddq_s + C dq_s = tau_s - tau_env`` (the paper's convention).
* Joint limits of the URDF (joint 1 +/- 2.7 rad, joint 2 +/- 2.6 rad) are hard stops in
  PyBullet; inside them the arms obey :mod:`teleop_gym.arm` exactly (motors off, no damping).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

from .. import checks, defaults
from ..arm import JOINT_LIMITS, ArmParams, asset_path, forward_kinematics, jacobian
from . import CAMERA_FOV, CAMERA_HEIGHT, PlantState, checked_world

__all__ = ["DEFAULT_DT", "HOME_Q", "TIP_RADIUS", "TeleopSim", "arm_urdf"]

TIP_RADIUS = defaults.TIP_RADIUS  # m, collision sphere of the tip (planar_2link.urdf)
_WALL_HALF_THICKNESS = 0.02  # m, half the x size of wall.urdf's box
_JOINTS = (0, 1)  # the two revolute joints; link 2 (fixed joint) is the tip
_TIP_LINK = 2
_GRAVITY = -9.81  # m/s^2 along z
# the per-tick PyBullet calls, called with an explicit physicsClientId
_set_torques = pybullet.setJointMotorControlArray
_step_simulation = pybullet.stepSimulation
_joint_states = pybullet.getJointStates
_NO_FORCE = (0.0, 0.0, 0.0)
_TORQUE_CONTROL = pybullet.TORQUE_CONTROL
_VIEW_EVERY = 33  # ticks between copies of the arms to the GUI viewer (30 frames per s)
_MARKER_PARK = (0.0, 0.0, -10.0)  # where unused target markers wait, out of the camera's view
DEFAULT_DT = defaults.DT  # s, the paper's 1 kHz control rate
HOME_Q = (0.0, math.pi / 2)  # rad, joint angles of both arms after construction (off the wall)


def arm_urdf(params: ArmParams) -> str:
    """URDF text of a planar 2-link arm whose PyBullet mass matrix is ``M(params.theta, q)``.

    Body 1 carries ``m1`` at ``lc1`` with ``I1``; body 2 carries ``m2`` at ``lc2`` with ``I2``
    (tip included); the tip link is massless and holds the collision sphere at ``l2``.
    Same joint and link names, order and limits as ``planar_2link.urdf``.
    """
    p = params

    def inertial(mass: float, x: float, izz: float) -> str:
        # Only izz enters the planar dynamics; ixx = iyy = izz keeps the tensor physical.
        return (
            f'<inertial><origin xyz="{x!r} 0 0"/><mass value="{mass!r}"/>'
            f'<inertia ixx="{izz!r}" ixy="0" ixz="0" iyy="{izz!r}" iyz="0" izz="{izz!r}"/>'
            "</inertial>"
        )

    def box(length: float, width: float, rgba: str) -> str:
        return (
            f'<visual><origin xyz="{length / 2!r} 0 0"/>'
            f'<geometry><box size="{length!r} {width!r} 0.03"/></geometry>'
            f'<material name="c{rgba.replace(" ", "_")}"><color rgba="{rgba}"/></material>'
            "</visual>"
        )

    sphere = f'<geometry><sphere radius="{TIP_RADIUS!r}"/></geometry>'
    (lo1, hi1), (lo2, hi2) = JOINT_LIMITS
    return f"""<?xml version="1.0"?>
<robot name="planar_2link_from_params">
  <link name="base">
    <inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="{lo1!r}" upper="{hi1!r}" effort="40" velocity="10"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link1">{inertial(p.m1, p.lc1, p.I1)}{box(p.l1, 0.04, "0.2 0.4 0.8 1")}</link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="{p.l1!r} 0 0"/><axis xyz="0 0 1"/>
    <limit lower="{lo2!r}" upper="{hi2!r}" effort="20" velocity="10"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link2">{inertial(p.m2, p.lc2, p.I2)}{box(p.l2, 0.03, "0.9 0.5 0.1 1")}</link>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/><child link="tip"/><origin xyz="{p.l2!r} 0 0"/>
  </joint>
  <link name="tip">
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual>{sphere}<material name="steel"><color rgba="0.8 0.8 0.8 1"/></material></visual>
    <collision>{sphere}</collision>
  </link>
</robot>
"""


def _torque(name: str, value) -> tuple[float, float]:
    """Fast check of a 2-vector of joint torques (N m): this runs twice per tick."""
    if type(value) is np.ndarray and value.shape == (2,) and value.dtype == np.float64:
        first, second = value.tolist()  # the per-tick case, without the generic checks
    else:
        if isinstance(value, np.ndarray) and value.shape != (2,):
            raise ValueError(f"{name} must have shape (2,), actual value: {value!r}")
        try:
            first, second = value
            first, second = float(first), float(second)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must have shape (2,), actual value: {value!r}") from None
    if not (math.isfinite(first) and math.isfinite(second)):
        raise ValueError(f"{name} must be finite, actual value: {value!r}")
    return first, second


class TeleopSim:
    """Two planar 2-link arms (master, slave) and a soft wall on the slave side, in PyBullet.

    Arguments (all keyword-only):

    | name | type | default | meaning |
    |---|---|---|---|
    | `dt` | float | `1e-3` | physics time step, s, in (0, 0.01] |
    | `master_params`, `slave_params` | ArmParams/None | None | true plant; None: the URDF |
    | `master_base`, `slave_base` | 3 floats | `(-1, 0, 0.1)`, `(1, 0, 0.1)` | base positions, m |
    | `wall` | bool | True | whether the wall exists |
    | `wall_distance` | float | `0.45` | distance of the wall face from the slave base, m |
    | `wall_angle` | float | `0.0` | wall normal in the slave base frame, rad from +x |
    | `wall_stiffness` | float | `5000.0` | contact stiffness, N/m (force = it x penetration) |
    | `wall_damping` | float | `50.0` | contact damping, N s/m |
    | `wall_friction` | float | `0.8` | friction coefficient of the tip-wall contact |
    | `gui` | bool | False | open PyBullet's GUI instead of a headless (DIRECT) server |

    None for a plant loads ``planar_2link.urdf`` (parameters ``ArmParams.from_urdf()``);
    other ``ArmParams`` plants are written to a temporary URDF (:func:`arm_urdf`), so the
    geometry (``l1``, ``l2``, ``lc1``, ``lc2``) may differ too, not only masses and inertias.
    Contact parameters are set on the wall only: PyBullet puts the two bodies in series.
    """

    def __init__(
        self,
        *,
        dt: float = DEFAULT_DT,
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
        self._client: BulletClient | None = None  # set first, so close() works if init fails
        world = checked_world(
            dt=dt, master_base=master_base, slave_base=slave_base, wall_distance=wall_distance,
            wall_angle=wall_angle, wall_stiffness=wall_stiffness, wall_damping=wall_damping,
            wall_friction=wall_friction,
        )  # fmt: skip
        self.dt = world["dt"]
        if self.dt > 0.01:
            raise ValueError(f"dt must be <= 0.01 s, actual value: {dt!r}")
        for name, params in (("master_params", master_params), ("slave_params", slave_params)):
            if params is not None and not isinstance(params, ArmParams):
                raise TypeError(f"{name} must be an ArmParams or None, actual value: {params!r}")
        self.master_params = master_params if master_params is not None else ArmParams.from_urdf()
        self.slave_params = slave_params if slave_params is not None else ArmParams.from_urdf()
        self.master_base = world["master_base"]
        self.slave_base = world["slave_base"]
        self.wall_enabled = bool(wall)
        self.wall_distance = world["wall_distance"]
        self.wall_angle = world["wall_angle"]
        self.wall_stiffness = world["wall_stiffness"]
        self.wall_damping = world["wall_damping"]
        self.wall_friction = world["wall_friction"]

        if gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            # PyBullet's GUI ends the whole process when it finds no X server: refuse first
            raise RuntimeError(
                "gui=True (render_mode='human') needs a display, but DISPLAY is not set; "
                "use render_mode='rgb_array' on a headless machine"
            )
        # The physics always runs in a DIRECT client, at the speed of the headless plant; with
        # gui a second, GUI client is a viewer: the same bodies, their joints copied from the
        # physics every _VIEW_EVERY ticks (stepping through a GUI client costs ~10 ms a tick).
        # The viewer connects first: PyBullet answers getDebugVisualizerCamera (the window's
        # size, needed to map the mouse onto the plane) with zeros for a GUI client opened
        # after a DIRECT one.
        self._viewer = BulletClient(connection_mode=pybullet.GUI) if gui else None
        self._client = BulletClient(connection_mode=pybullet.DIRECT)
        c = self._client
        c.setGravity(0.0, 0.0, _GRAVITY)
        c.setTimeStep(self.dt)
        self._master = self._load_arm(master_params, self.master_base)
        self._slave = self._load_arm(slave_params, self.slave_base)
        self._wall = self._load_wall() if self.wall_enabled else None
        self._exclude_contacts()
        self._markers: list[int] = []
        self.gui = bool(gui)
        self._ticks = 0
        if self.gui:
            self._open_viewer(master_params, slave_params)

        # The per-tick calls go to pybullet with the client id (BulletClient.__getattr__ builds
        # a partial on every call); each first checks that this instance is still open, since
        # a closed client's id may be handed to the next one.
        self._cid: int = c._client
        self._contact_points = c.getContactPoints
        self._contact_cache: tuple[np.ndarray, float] | None = None
        self.reset(HOME_Q, HOME_Q)

    # ----------------------------------------------------------------------------- building

    def _open_viewer(self, master_params, slave_params) -> None:
        """The GUI client: a top view of both arms; the mouse drives the master (no picking)."""
        v = self._viewer
        v.configureDebugVisualizer(pybullet.COV_ENABLE_MOUSE_PICKING, 0)
        v.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
        # no shadow pass: a top view of planar arms needs none, and on a software renderer
        # (Mesa under Xvfb) it was two thirds of each frame, which the GUI's input and
        # viewer calls wait on (a keyboard session ran at 0.2x real time here, 0.6x without)
        v.configureDebugVisualizer(pybullet.COV_ENABLE_SHADOWS, 0)
        self._view_bodies = (
            self._load_arm(master_params, self.master_base, v),
            self._load_arm(slave_params, self.slave_base, v),
        )
        if self.wall_enabled:
            self._load_wall(v)
        # ghosts: translucent copies of each arm, drawn at the other side's base (views.py);
        # moved with resetJointState, which is fast (a debug line waits for a frame, ~30 ms)
        self._ghosts = (
            self._load_arm(slave_params, np.array(_MARKER_PARK), v),  # at the master
            self._load_arm(master_params, np.array(_MARKER_PARK), v),  # at the slave
        )
        for body in self._ghosts:
            for link in range(-1, v.getNumJoints(body)):
                v.changeVisualShape(body, link, rgbaColor=(0.85, 0.1, 0.85, 0.45))
        shape = v.createVisualShape(pybullet.GEOM_SPHERE, radius=0.02, rgbaColor=(0, 0, 0, 1))
        self._target_marker = v.createMultiBody(baseMass=0.0, baseVisualShapeIndex=shape,
                                                basePosition=_MARKER_PARK)  # fmt: skip
        centre = (self.master_base + self.slave_base) / 2
        v.resetDebugVisualizerCamera(1.4, 0.0, -89.9, centre.tolist())

    def show_ghosts(self, at_master=None, at_slave=None, target=None) -> None:
        """In the GUI viewer: the slave's ghost at the master's base with joint angles
        ``at_master`` (rad) and the master's at the slave's base (None: hidden), and a marker
        at the world point ``target`` (m; None: hidden)."""
        v = self._gui()
        for body, q, base in ((self._ghosts[0], at_master, self.master_base),
                              (self._ghosts[1], at_slave, self.slave_base)):  # fmt: skip
            place = base + (0.0, 0.0, 0.01) if q is not None else np.array(_MARKER_PARK)
            v.resetBasePositionAndOrientation(body, place.tolist(), (0.0, 0.0, 0.0, 1.0))
            if q is not None:
                for joint, angle in zip(_JOINTS, q, strict=True):
                    v.resetJointState(body, joint, float(angle))
        where = _MARKER_PARK if target is None else (target[0], target[1], self.master_base[2])
        v.resetBasePositionAndOrientation(self._target_marker, where, (0.0, 0.0, 0.0, 1.0))

    def sync_view(self) -> None:
        """Copy both arms' joint angles from the physics to the GUI viewer (if any)."""
        if self._viewer is None or not self._viewer.isConnected():
            return
        q_m, _, q_s, _ = self.state()
        for body, q in zip(self._view_bodies, (q_m, q_s), strict=True):
            for joint, angle in zip(_JOINTS, q, strict=True):
                self._viewer.resetJointState(body, joint, float(angle))

    def _load_arm(self, params: ArmParams | None, base: np.ndarray, client=None) -> int:
        c = self._client if client is None else client
        flags = pybullet.URDF_USE_INERTIA_FROM_FILE
        if params is None:
            body = c.loadURDF(
                str(asset_path("planar_2link.urdf")), base, useFixedBase=True, flags=flags
            )
        else:
            # PyBullet reads the file during loadURDF, so the folder can go right after.
            with tempfile.TemporaryDirectory(prefix="teleop_gym_") as folder:
                path = Path(folder) / "arm.urdf"
                path.write_text(arm_urdf(params))
                body = c.loadURDF(str(path), base, useFixedBase=True, flags=flags)
        c.setJointMotorControlArray(
            body, _JOINTS, pybullet.VELOCITY_CONTROL, targetVelocities=(0.0, 0.0), forces=(0, 0)
        )
        for link in range(-1, c.getNumJoints(body)):
            c.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0)
        # Bullet multiplies the two bodies' friction coefficients: 1 on the tip makes the wall's
        # coefficient the contact's.
        c.changeDynamics(body, _TIP_LINK, lateralFriction=1.0)
        return body

    def _load_wall(self, client=None) -> int:
        c = self._client if client is None else client
        n = np.array([math.cos(self.wall_angle), math.sin(self.wall_angle), 0.0])
        centre = self.slave_base + (self.wall_distance + _WALL_HALF_THICKNESS) * n
        orientation = pybullet.getQuaternionFromEuler((0.0, 0.0, self.wall_angle))
        body = c.loadURDF(str(asset_path("wall.urdf")), centre, orientation, useFixedBase=True)
        c.changeDynamics(
            body,
            -1,
            contactStiffness=self.wall_stiffness,
            contactDamping=self.wall_damping,
            lateralFriction=self.wall_friction,
        )
        return body

    def _exclude_contacts(self) -> None:
        """Only the slave tip may touch the wall; the arms never touch each other."""
        c = self._client
        pairs = [(self._master, self._slave)]
        if self._wall is not None:
            pairs.append((self._master, self._wall))
        for a, b in pairs:
            for link_a in range(-1, c.getNumJoints(a)):
                for link_b in range(-1, c.getNumJoints(b)):
                    c.setCollisionFilterPair(a, b, link_a, link_b, enableCollision=0)

    # ----------------------------------------------------------------------------- lifecycle

    @property
    def closed(self) -> bool:
        return self._client is None

    @property
    def client_id(self) -> int:
        """PyBullet's physics client id of this world (for tests and diagnostics)."""
        return self._live()._client

    def _live(self) -> BulletClient:
        if self._client is None:
            raise RuntimeError("TeleopSim is closed")
        return self._client

    def close(self) -> None:
        """Disconnect from the physics server; safe to call more than once."""
        client, self._client = self._client, None
        if client is not None:
            client.disconnect()
        viewer, self._viewer = getattr(self, "_viewer", None), None
        if viewer is not None and viewer.isConnected():
            viewer.disconnect()

    def __enter__(self) -> TeleopSim:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:  # interpreter shutdown: pybullet may already be gone
            pass

    # ----------------------------------------------------------------------------- physics

    def reset(
        self,
        q_master: Sequence[float],
        q_slave: Sequence[float],
        dq_master: Sequence[float] | None = None,
        dq_slave: Sequence[float] | None = None,
    ) -> None:
        """Place both arms at joint angles (rad) and velocities (rad/s, default zero)."""
        c = self._live()
        values = (
            (self._master, checks.vector("q_master", q_master), dq_master, "dq_master"),
            (self._slave, checks.vector("q_slave", q_slave), dq_slave, "dq_slave"),
        )
        for body, q, dq, dq_name in values:
            dq = np.zeros(2) if dq is None else checks.vector(dq_name, dq)
            for joint in _JOINTS:
                c.resetJointState(body, joint, float(q[joint]), float(dq[joint]))
        # PyBullet keeps the last step's contact points across a reset: no step, no force
        self._contact_cache = (np.zeros(3), 0.0)
        if getattr(self, "_viewer", None) is not None and self._viewer.isConnected():
            self._ticks = 0
            self.sync_view()  # the new pose at once, and no ghost of the last episode
            if hasattr(self, "_ghosts"):
                self.show_ghosts()

    def step(self, tau_master: Sequence[float], tau_slave: Sequence[float]) -> None:
        """Apply joint torques (N m, shape (2,)) for one time step and advance the physics.

        TORQUE_CONTROL lasts a single stepSimulation, so this sends both torques every call.
        """
        if self._client is None:
            raise RuntimeError("TeleopSim is closed")
        tau_m = _torque("tau_master", tau_master)
        tau_s = _torque("tau_slave", tau_slave)
        cid = self._cid
        _set_torques(self._master, _JOINTS, _TORQUE_CONTROL, forces=tau_m, physicsClientId=cid)
        _set_torques(self._slave, _JOINTS, _TORQUE_CONTROL, forces=tau_s, physicsClientId=cid)
        _step_simulation(cid)
        self._contact_cache = None
        if self._viewer is not None:
            self._ticks += 1
            if self._ticks % _VIEW_EVERY == 0:
                self.sync_view()

    def _arm_state(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        self._live()
        j1, j2 = _joint_states(body, _JOINTS, self._cid)
        return np.array((j1[0], j2[0])), np.array((j1[1], j2[1]))

    def master_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q_m, dq_m)`` of the master, rad and rad/s."""
        return self._arm_state(self._master)

    def slave_state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q_s, dq_s)`` of the slave, rad and rad/s."""
        return self._arm_state(self._slave)

    def state(self) -> PlantState:
        """Joint states of both arms (one call per tick: kept to two PyBullet queries)."""
        self._live()
        cid = self._cid
        (m1, m2), (s1, s2) = (
            _joint_states(self._master, _JOINTS, cid),
            _joint_states(self._slave, _JOINTS, cid),
        )
        return PlantState(
            np.array((m1[0], m2[0])),
            np.array((m1[1], m2[1])),
            np.array((s1[0], s2[0])),
            np.array((s1[1], s2[1])),
        )

    def step_unchecked(self, tau: Sequence[float]) -> None:
        """:meth:`step` with ``tau = (tau_m1, tau_m2, tau_s1, tau_s2)``, four finite floats the
        caller has checked (the compiled tick's): no conversion, no viewer."""
        cid = self._cid
        _set_torques(self._master, _JOINTS, _TORQUE_CONTROL, forces=tau[0:2], physicsClientId=cid)
        _set_torques(self._slave, _JOINTS, _TORQUE_CONTROL, forces=tau[2:4], physicsClientId=cid)
        _step_simulation(cid)
        self._contact_cache = None

    def read_state(self, out: np.ndarray) -> None:
        """``q_m, dq_m, q_s, dq_s`` and the wall's wrench on the tip (``F_x, F_y`` in N, the
        friction moment in N m, as :meth:`tau_env` uses them) into ``out`` (11,): what a
        compiled system (:class:`teleop_gym.system.TeleopSystem`) measures each tick."""
        self._live()
        cid = self._cid
        (m1, m2), (s1, s2) = (
            _joint_states(self._master, _JOINTS, cid),
            _joint_states(self._slave, _JOINTS, cid),
        )
        force, moment = self._contact() if self._wall is not None else (_NO_FORCE, 0.0)
        out[:] = (m1[0], m2[0], m1[1], m2[1], s1[0], s2[0], s1[1], s2[1], force[0], force[1],
                  moment)  # fmt: skip

    def _contact(self) -> tuple[np.ndarray, float]:
        """Total wall force on the slave tip (world, N) and its moment about the tip centre.

        The moment (N m, about z) comes from friction only: the normal of a sphere contact
        passes through the sphere's centre, and the contact point is ``-TIP_RADIUS * n``.
        """
        self._live()
        if self._contact_cache is not None:
            return self._contact_cache
        force = np.zeros(3)
        moment = 0.0
        if self._wall is not None:
            for point in self._contact_points(self._slave, self._wall):
                # Field 7 is the normal on B (the wall) pointing towards A (the tip), so each
                # term is a force on the tip; fields 10-13 are the two friction components.
                n = point[7]
                f = [
                    point[9] * n[i] + point[10] * point[11][i] + point[12] * point[13][i]
                    for i in range(3)
                ]
                force += f
                moment += -TIP_RADIUS * (n[0] * f[1] - n[1] * f[0])
        self._contact_cache = (force, moment)
        return self._contact_cache

    def contact_force(self) -> np.ndarray:
        """Force the wall exerts on the slave tip in the last step (world frame, N, shape (3,)).

        Sum over PyBullet's contact points of normal force along the contact normal plus the
        two lateral friction forces; zeros when not in contact or without a wall.
        """
        return self._contact()[0].copy()

    def tau_env(self, q_s: np.ndarray | None = None) -> np.ndarray:
        """Joint torque (N m) of the force the slave applies to the environment.

        ``q_s``: the slave's current joint angles if the caller has just read them (saves
        one joint-state query per tick); read from PyBullet when None.

        ``tau_env = J_s(q_s)^T F_env + m_env [1, 1]`` with ``F_env = -contact_force()[:2]``
        (the slave base is world-aligned) and the analytic Jacobian of the slave's
        ``ArmParams`` at the current ``q_s`` (the force acted over the last step, from the
        previous ``q_s``: an O(dt |dq_s|) lag, like a sensor's). ``m_env`` is the moment of
        the friction force, applied on the tip surface, about the tip centre (zero for
        frictionless contact, where ``tau_env = J^T F_env`` exactly).
        With it, ``M ddq_s + C dq_s = tau_s - tau_env``.
        """
        if self._wall is None:
            self._live()
            return np.zeros(2)
        force, moment = self._contact()
        f1, f2, f3 = force.tolist()
        if not (f1 or f2 or f3):  # force.any(), several times faster on three floats
            return np.zeros(2)
        if q_s is None:
            q_s, _ = self.slave_state()
        return jacobian(self.slave_params, q_s).T @ -force[:2] - moment

    # ----------------------------------------------------------------------------- helpers

    def slave_tip(self) -> np.ndarray:
        """Slave tip centre in the world frame, m, shape (3,)."""
        return self.slave_base + np.append(
            forward_kinematics(self.slave_params, self.slave_state()[0]), 0
        )

    def mass_matrix(self, side: str, q: Sequence[float]) -> np.ndarray:
        """PyBullet's joint-space mass matrix of ``side`` ("master" or "slave") at ``q``."""
        c = self._live()
        body = self._body(side)
        return np.array(c.calculateMassMatrix(body, [float(v) for v in checks.vector("q", q)]))

    def inverse_dynamics(
        self, side: str, q: Sequence[float], dq: Sequence[float], ddq: Sequence[float]
    ) -> np.ndarray:
        """PyBullet's joint torques (N m) for ``(q, dq, ddq)`` of ``side``, without contacts."""
        c = self._live()
        named = (("q", q), ("dq", dq), ("ddq", ddq))
        args = [[float(v) for v in checks.vector(n, x)] for n, x in named]
        return np.array(c.calculateInverseDynamics(self._body(side), *args))

    def _body(self, side: str) -> int:
        if side == "master":
            return self._master
        if side == "slave":
            return self._slave
        raise ValueError(f"side must be 'master' or 'slave', actual value: {side!r}")

    def gui_connected(self) -> bool:
        """Whether the GUI window is still open (False without ``gui``)."""
        return self._viewer is not None and bool(self._viewer.isConnected())

    def _gui(self) -> BulletClient:
        if self._viewer is None:
            raise RuntimeError("this plant has no GUI: build it with gui=True")
        return self._viewer

    def gui_input(self, z: float) -> dict:
        """The GUI's input since the last call: ``{"pointer": (x, y) or None, "button":
        bool or None, "arrows": (dx, dy)}``: the world point (m) of the plane at height ``z``
        under the newest mouse position, the left button's new state (None: unchanged) and the
        arrow keys held (each -1, 0 or 1)."""
        c = self._gui()
        pointer, button = None, None
        for kind, x, y, index, state in c.getMouseEvents():
            if kind == pybullet.MOUSE_BUTTON_EVENT and index == 0:
                button = bool(state & pybullet.KEY_IS_DOWN)
            pointer = (x, y)
        keys = c.getKeyboardEvents()

        def held(code: int) -> int:
            return int(bool(keys.get(code, 0) & pybullet.KEY_IS_DOWN))

        arrows = (held(pybullet.B3G_RIGHT_ARROW) - held(pybullet.B3G_LEFT_ARROW),
                  held(pybullet.B3G_UP_ARROW) - held(pybullet.B3G_DOWN_ARROW))  # fmt: skip
        point = None if pointer is None else self._pointer_on_plane(*pointer, z)
        return {"pointer": point, "button": button, "arrows": arrows}

    def _pointer_on_plane(self, x: float, y: float, z: float):
        """The world point (x, y) of the plane at height ``z`` under the GUI's pixel (x, y)."""
        width, height, _, _, _, forward, horizontal, vertical, _, _, dist, target = (
            self._gui().getDebugVisualizerCamera()
        )
        forward, horizontal, vertical, target = (
            np.asarray(v, dtype=float) for v in (forward, horizontal, vertical, target)
        )
        if width <= 0 or height <= 0:  # the window has not been drawn yet
            return None
        eye = target - dist * forward
        far = (
            eye + forward * (10000.0 / np.linalg.norm(forward)) - 0.5 * horizontal + 0.5 * vertical
        )
        direction = far + horizontal * (x / width) - vertical * (y / height) - eye
        if abs(direction[2]) < 1e-12:
            return None
        s = (z - eye[2]) / direction[2]
        return (
            (float(eye[0] + s * direction[0]), float(eye[1] + s * direction[1])) if s > 0 else None
        )

    def debug_draw(self, lines=(), texts=()) -> None:
        """Show debug lines ``(from, to, rgb, width)`` and texts ``(text, position, rgb,
        size)`` (world frame, m) in the GUI, replacing the previous call's items (the overlays
        of :func:`teleop_gym.views.gui_items`); the headless renderer does not draw them."""
        c = self._gui()
        items = getattr(self, "_debug_items", {"line": [], "text": []})
        for kind, wanted in (("line", list(lines)), ("text", list(texts))):
            ids = items[kind]
            for i, item in enumerate(wanted):
                replace = ids[i] if i < len(ids) else -1
                if kind == "line":
                    start, end, rgb, width = item
                    new = c.addUserDebugLine(start, end, rgb, lineWidth=width,
                                             replaceItemUniqueId=replace)  # fmt: skip
                else:
                    text, position, rgb, size = item
                    new = c.addUserDebugText(text, position, rgb, textSize=size,
                                             replaceItemUniqueId=replace)  # fmt: skip
                if i < len(ids):
                    ids[i] = new
                else:
                    ids.append(new)
            for stale in ids[len(wanted) :]:
                c.removeUserDebugItem(stale)
            del ids[len(wanted) :]
        self._debug_items = items

    def render_rgb(
        self,
        width: int = 640,
        height: int = 360,
        targets: Sequence[Sequence[float]] | None = None,
    ) -> np.ndarray:
        """Top view of both arms and the wall as a uint8 image of shape (height, width, 3).

        ``targets`` are points in the world frame (m; 2 values put them at the arms' height)
        drawn as small red spheres, e.g. desired tip positions. Uses the TinyRenderer, so it
        works headless.
        """
        c = self._live()
        for name, value in (("width", width), ("height", height)):
            if not (isinstance(value, int) and 1 <= value <= 4096):
                raise ValueError(f"{name} must be an int in [1, 4096], actual value: {value!r}")
        points = [] if targets is None else list(targets)
        while len(self._markers) < len(points):
            shape = c.createVisualShape(
                pybullet.GEOM_SPHERE, radius=0.025, rgbaColor=(0.9, 0.1, 0.1, 1.0)
            )
            self._markers.append(c.createMultiBody(baseMass=0.0, baseVisualShapeIndex=shape))
        for index, marker in enumerate(self._markers):
            if index < len(points):
                point = np.asarray(points[index], dtype=float)
                if point.shape == (2,):
                    point = np.append(point, self.slave_base[2])
                position = checks.vector(f"targets[{index}]", point, 3)
            else:
                position = np.array(_MARKER_PARK)
            c.resetBasePositionAndOrientation(marker, position, (0.0, 0.0, 0.0, 1.0))
        centre = (self.master_base + self.slave_base) / 2
        eye = centre + (0.0, 0.0, CAMERA_HEIGHT)
        view = c.computeViewMatrix(eye, centre, (0.0, 1.0, 0.0))
        projection = c.computeProjectionMatrixFOV(CAMERA_FOV, width / height, 0.1, 10.0)
        _, _, rgba, _, _ = c.getCameraImage(
            width, height, view, projection, renderer=pybullet.ER_TINY_RENDERER
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()
