# Analytic model of the planar 2-link arm: parameters, M, C, the Slotine-Li regressor, kinematics.
"""Pure-numpy model of a planar, horizontal 2-link revolute arm (gravity does no work).

The paper's three-parameter form (docs/design.md section 3)::

    M = [[th1 + 2 th2 c2, th3 + th2 c2], [th3 + th2 c2, th3]]
    C = th2 s2 [[-dq2, -(dq1 + dq2)], [dq1, 0]]
    Y(q, dq, dqr, ddqr) theta = M ddqr + C dqr

Joint angles are in rad, velocities in rad/s, torques in N m, lengths in m.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from teleop_gym import checks

__all__ = [
    "JOINT_LIMITS",
    "ArmParams",
    "asset_path",
    "coriolis",
    "forward_dynamics",
    "forward_kinematics",
    "inverse_dynamics",
    "jacobian",
    "mass_matrix",
    "regressor",
    "regressor_entries",
    "tip_force",
]


# rad, (lower, upper) of joint 1 and joint 2: the hard stops of planar_2link.urdf, of the URDFs
# that teleop_gym.sim writes for other ArmParams, and of the numpy plant (tests/test_arm.py
# checks the shipped URDF against these).
JOINT_LIMITS = ((-2.7, 2.7), (-2.6, 2.6))


def asset_path(name: str) -> Path:
    """Path of a shipped asset, e.g. ``asset_path("planar_2link.urdf")``.

    Works from a source checkout (top-level ``assets/urdf``) and from an installed wheel,
    where the same folder is shipped as the package ``teleop_gym.assets.urdf``.
    """
    checkout = Path(__file__).resolve().parent.parent / "assets" / "urdf" / name
    if checkout.is_file():
        return checkout
    try:
        installed = Path(str(resources.files("teleop_gym.assets.urdf").joinpath(name)))
    except ModuleNotFoundError:
        installed = None
    if installed is None or not installed.is_file():
        raise FileNotFoundError(f"asset {name!r} not found in {checkout.parent} nor installed")
    return installed


@dataclass(frozen=True)
class ArmParams:
    """Rigid-body parameters of one planar 2-link arm (SI units).

    ``l1``: joint 1 to joint 2 (m); ``l2``: joint 2 to the tip centre (m);
    ``m1, m2``: masses of body 1 and body 2 (body 2 includes the tip), kg;
    ``lc1, lc2``: distance of each body's centre of mass from its joint, m;
    ``I1, I2``: inertia of each body about its centre of mass, vertical axis, kg m^2
    (direct-drive rotors and stators at the joints are folded in).
    """

    l1: float = 0.30
    l2: float = 0.25
    m1: float = 2.0
    m2: float = 0.8
    lc1: float = 0.15
    lc2: float = 0.13625
    I1: float = 0.035
    I2: float = 0.00949475

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            name, value = f"ArmParams.{field.name}", getattr(self, field.name)
            if field.name in ("lc1", "lc2"):
                checks.nonnegative(name, value, "m")
            else:
                checks.positive(name, value)

    @property
    def theta(self) -> np.ndarray:
        """The paper's parameter vector ``[th1, th2, th3]`` (kg m^2)."""
        th3 = self.m2 * self.lc2**2 + self.I2
        th1 = self.m1 * self.lc1**2 + self.I1 + self.m2 * self.l1**2 + th3
        th2 = self.m2 * self.l1 * self.lc2
        return np.array([th1, th2, th3])

    def scaled(self, mass_scale: float = 1.0, inertia_scale: float | None = None) -> ArmParams:
        """A copy with masses (and inertias, by default the same factor) scaled.

        Used to build a plant that differs from the controller's estimate.
        """
        inertia_scale = mass_scale if inertia_scale is None else inertia_scale
        return dataclasses.replace(
            self,
            m1=self.m1 * mass_scale,
            m2=self.m2 * mass_scale,
            I1=self.I1 * inertia_scale,
            I2=self.I2 * inertia_scale,
        )

    @classmethod
    def from_urdf(cls, path: str | Path | None = None) -> ArmParams:
        """Read the parameters from a URDF of the planar 2-link arm.

        Bodies rigidly attached (fixed joints) below ``link2`` are folded into body 2;
        centres of mass must lie on the link's x axis (no lateral offset), because the
        three-parameter model assumes so.
        """
        path = asset_path("planar_2link.urdf") if path is None else Path(path)
        root = ET.parse(path).getroot()
        links = {link.get("name"): link for link in root.findall("link")}
        joints = root.findall("joint")
        revolute = [j for j in joints if j.get("type") in ("revolute", "continuous")]
        if len(revolute) != 2:
            raise ValueError(f"{path}: expected 2 revolute joints, found {len(revolute)}")
        j1, j2 = revolute
        for joint in revolute:
            axis = np.array(_floats(joint.find("axis"), "xyz", "0 0 1"))
            if not np.allclose(np.abs(axis), [0, 0, 1]):
                raise ValueError(f"{path}: joint {joint.get('name')} axis {axis} is not vertical")
        l1 = _floats(j2.find("origin"), "xyz", "0 0 0")[0]
        body1 = _rigid_body(links, joints, j1.find("child").get("link"), stop=j2)
        body2 = _rigid_body(links, joints, j2.find("child").get("link"), stop=None)
        tip_x = max(x for x, _, _ in body2["frames"])
        (m1, c1, i1), (m2, c2, i2) = body1["inertia"], body2["inertia"]
        values = (l1, tip_x, m1, m2, c1, c2, i1, i2)
        return cls(*(float(v) for v in values))


def _floats(element: ET.Element | None, attr: str, default: str) -> list[float]:
    text = default if element is None else element.get(attr, default)
    return [float(v) for v in text.split()]


def _rigid_body(links, joints, name, stop) -> dict:
    """Mass, COM distance and COM inertia of ``name`` and everything fixed to it.

    Frames are expressed in the frame of ``name`` (its joint); ``stop`` is the revolute
    joint that starts the next body.
    """
    parts = []  # (mass, x, y, izz) in the body frame
    frames = [(0.0, 0.0, 0.0)]
    stack = [(name, np.zeros(3))]
    while stack:
        link_name, offset = stack.pop()
        inertial = links[link_name].find("inertial")
        if inertial is not None:
            mass = float(inertial.find("mass").get("value"))
            xyz = np.array(_floats(inertial.find("origin"), "xyz", "0 0 0")) + offset
            izz = float(inertial.find("inertia").get("izz"))
            parts.append((mass, xyz[0], xyz[1], izz))
        for joint in joints:
            if joint.find("parent").get("link") != link_name or joint is stop:
                continue
            if joint.get("type") != "fixed":
                continue
            child_offset = offset + np.array(_floats(joint.find("origin"), "xyz", "0 0 0"))
            frames.append(tuple(child_offset))
            stack.append((joint.find("child").get("link"), child_offset))
    mass = sum(p[0] for p in parts)
    cx = sum(p[0] * p[1] for p in parts) / mass
    cy = sum(p[0] * p[2] for p in parts) / mass
    if abs(cy) > 1e-12:
        raise ValueError(f"link {name}: centre of mass is off the link axis (y = {cy})")
    izz = sum(p[3] + p[0] * ((p[1] - cx) ** 2 + p[2] ** 2) for p in parts)
    return {"inertia": (mass, cx, izz), "frames": frames}


def mass_matrix(theta: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Inertia matrix ``M(q)`` (kg m^2)."""
    th1, th2, th3 = theta
    c2 = math.cos(q[1])
    m12 = th3 + th2 * c2
    return np.array([[th1 + 2.0 * th2 * c2, m12], [m12, th3]])


def coriolis(theta: np.ndarray, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """Coriolis/centrifugal matrix ``C(q, dq)`` with ``dM/dt - 2C`` skew-symmetric."""
    h = theta[1] * math.sin(q[1])
    return np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])


def regressor_entries(q2: float, dq1: float, dq2: float, dqr1, dqr2, ddqr1, ddqr2) -> tuple:
    """The six entries ``(Y11, Y12, Y13, Y21, Y22, Y23)`` of :func:`regressor`, as floats.

    The controllers' hot path uses this scalar form; :func:`regressor` wraps it.
    """
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    return (
        ddqr1,
        c2 * (2.0 * ddqr1 + ddqr2) - s2 * (dq2 * dqr1 + (dq1 + dq2) * dqr2),
        ddqr2,
        0.0,
        c2 * ddqr1 + s2 * dq1 * dqr1,
        ddqr1 + ddqr2,
    )


def regressor(q: np.ndarray, dq: np.ndarray, dqr: np.ndarray, ddqr: np.ndarray) -> np.ndarray:
    """Slotine-Li regressor ``Y`` (2x3) with ``Y theta = M(q) ddqr + C(q, dq) dqr``."""
    y = regressor_entries(q[1], dq[0], dq[1], dqr[0], dqr[1], ddqr[0], ddqr[1])
    return np.array([y[:3], y[3:]], dtype=float)


def inverse_dynamics(theta: np.ndarray, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray):
    """Joint torques ``M ddq + C dq`` (N m)."""
    return mass_matrix(theta, q) @ ddq + coriolis(theta, q, dq) @ dq


def forward_dynamics(theta: np.ndarray, q: np.ndarray, dq: np.ndarray, tau: np.ndarray):
    """Joint accelerations ``M^-1 (tau - C dq)`` (rad/s^2)."""
    return np.linalg.solve(mass_matrix(theta, q), tau - coriolis(theta, q, dq) @ dq)


def forward_kinematics(params: ArmParams, q: np.ndarray) -> np.ndarray:
    """Tip position ``(x, y)`` in the arm's base frame (m)."""
    q12 = q[0] + q[1]
    return np.array(
        [
            params.l1 * math.cos(q[0]) + params.l2 * math.cos(q12),
            params.l1 * math.sin(q[0]) + params.l2 * math.sin(q12),
        ]
    )


def jacobian(params: ArmParams, q: np.ndarray) -> np.ndarray:
    """Tip Jacobian ``d(x, y)/dq`` (2x2, m/rad); ``tau = J^T F`` maps a tip force to torques."""
    q12 = q[0] + q[1]
    s1, c1 = math.sin(q[0]), math.cos(q[0])
    s12, c12 = math.sin(q12), math.cos(q12)
    return np.array(
        [
            [-params.l1 * s1 - params.l2 * s12, -params.l2 * s12],
            [params.l1 * c1 + params.l2 * c12, params.l2 * c12],
        ]
    )


TIP_FORCE_DAMPING = 0.005  # m, tip_force's least-squares damping (docs/design.md section 3.3)


def tip_force(params: ArmParams, q: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """The tip force ``F`` (N, base frame) whose joint torques ``J(q)^T F`` are ``tau`` (N m).

    Damped least squares, ``F = (J J^T + d^2 I)^-1 J tau`` with ``d = TIP_FORCE_DAMPING``, so
    that it stays bounded (at most ``|tau| / (2 d)``) where the arm is straight and ``J`` is
    singular; elsewhere it equals ``J^-T tau`` to a relative ``d^2 / s^2`` on the direction
    of ``J``'s smaller singular value ``s`` (1e-3 at ``s = 0.16`` m). Rows: ``q`` and ``tau``
    of shape ``(2,)`` or ``(n, 2)``, the result of the same shape.
    """
    q, tau = np.asarray(q, dtype=float), np.asarray(tau, dtype=float)
    q1, q12 = q[..., 0], q[..., 0] + q[..., 1]
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
    j11, j12 = -params.l1 * s1 - params.l2 * s12, -params.l2 * s12
    j21, j22 = params.l1 * c1 + params.l2 * c12, params.l2 * c12
    d2 = TIP_FORCE_DAMPING**2
    # A = J J^T + d^2 I (symmetric), b = J tau, F = A^-1 b by Cramer's rule
    a11 = j11 * j11 + j12 * j12 + d2
    a12 = j11 * j21 + j12 * j22
    a22 = j21 * j21 + j22 * j22 + d2
    b1 = j11 * tau[..., 0] + j12 * tau[..., 1]
    b2 = j21 * tau[..., 0] + j22 * tau[..., 1]
    det = a11 * a22 - a12 * a12
    return np.stack([(a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det], axis=-1)
