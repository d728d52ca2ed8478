# What a person sees of a running system: overlays on the top view (docs/design.md section 13).
"""Overlays of what the system knows, drawn on either plant's top view.

:func:`overlay_of` collects, after a tick, what a frame shows besides the arms; everything is
read from what already exists, nothing is simulated for the view:

* on each side, a **ghost** of the remote arm *as this side last received it*: the joint
  angles carried by the newest packet that arrived at this side (the remote half's desired
  position ``q_d`` for the built-in controllers, ``q`` for a half whose packet has ``q1, q2``),
  drawn from this side's base, so the delay shows as the gap between ghost and arm. It is
  drawn from the packet this side's half received, never from the remote's true state; a
  packet without joint angles draws no ghost;
* the **contact force** of the wall on the slave's tip (the plant's ``contact_force``) and
  the **force reflected** to the operator, the tip force ``F`` with ``J_m^T F = tau_m`` that
  the master's torque exerts on the hand, as arrows of :data:`FORCE_SCALE` m per N;
* per side, the current nominal **delay** of the link that feeds it, the **age** of the newest
  packet it holds and the packets **lost** on that link; the time, the scenario's **phase**
  and the controller.

:func:`render_frame` draws them on the plant's own top view (``render_rgb``: PyBullet's
TinyRenderer or the numpy plant's drawing, both with the camera of
:func:`teleop_gym.plants.top_view_extent`), with matplotlib (the extra ``render``);
:func:`gui_items` turns them into PyBullet debug lines and texts for the GUI.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .arm import ArmParams, forward_kinematics, jacobian
from .plants import top_view_extent

__all__ = [
    "CONTACT_RGB",
    "FORCE_SCALE",
    "GHOST_RGB",
    "REFLECTED_RGB",
    "Overlay",
    "SideOverlay",
    "can_draw",
    "draw_overlay",
    "gui_items",
    "overlay_of",
    "received_angles",
    "reflected_force",
    "render_frame",
    "world_to_pixel",
]

FORCE_SCALE = 0.05  # m of arrow per N of force
GHOST_RGB = (0.85, 0.1, 0.85)  # magenta, drawn at GHOST_ALPHA over the view
GHOST_ALPHA = 0.55
CONTACT_RGB = (0.9, 0.1, 0.1)  # the wall's force on the slave tip
REFLECTED_RGB = (0.05, 0.65, 0.15)  # the force the master exerts on the operator's hand
_ANGLE_FIELDS = (("q_d1", "q_d2"), ("q1", "q2"))


@dataclass(frozen=True)
class SideOverlay:
    """What one side's part of a frame shows (SI units; angles in rad, forces in N)."""

    side: str
    base: np.ndarray  # (x, y) of the arm's base, m
    params: ArmParams
    q: np.ndarray  # this arm's measured joint angles
    remote_params: ArmParams
    ghost: np.ndarray | None  # remote joint angles from the newest packet received here
    packet_age: float | None  # s, age of that packet (None: nothing arrived yet)
    delay: float  # s, nominal delay of the link into this side
    lost: int  # packets lost on the link into this side
    sent: int  # packets sent on it
    force: np.ndarray  # slave: the wall's force on the tip; master: force on the hand

    @property
    def tip(self) -> np.ndarray:
        return self.base + forward_kinematics(self.params, self.q)


@dataclass(frozen=True)
class Overlay:
    """Everything a frame shows besides the arms; ``t`` (s) is the time of the arms' state
    shown, right after the tick (packet ages are measured at that time too)."""

    t: float
    phase: str
    controller: str
    master: SideOverlay
    slave: SideOverlay


def received_angles(half, packet) -> np.ndarray | None:
    """The remote joint angles a packet from ``half`` carries, or None if it carries none."""
    if packet is None:
        return None
    fields = tuple(getattr(half, "packet_fields", ()))
    for names in _ANGLE_FIELDS:
        if all(n in fields for n in names):
            return np.array([packet.payload[fields.index(n)] for n in names], dtype=float)
    return None


def reflected_force(system, tick) -> np.ndarray:
    """The tip force ``F`` (N, world frame) with ``J_m^T F = tau_m``: what the master's torque
    of ``tick`` exerts on the operator's hand (zero at a singular pose, where none is defined)."""
    plant = system.plant
    q_m = plant.state()[0]
    J = jacobian(plant.master_params, q_m)
    try:
        return np.linalg.solve(J.T, np.asarray(tick.tau_m, dtype=float))
    except np.linalg.LinAlgError:
        return np.zeros(2)


def overlay_of(system, tick) -> Overlay:
    """The overlay after ``tick`` (a :class:`~teleop_gym.system.Tick` of ``system``)."""
    plant = system.plant
    for name in ("master_base", "slave_base", "master_params", "slave_params"):
        if not hasattr(plant, name):
            raise ValueError(
                f"overlays need the plant's {name} (a top-view plant such as 'pybullet' or "
                f"'numpy'), actual plant: {type(plant).__name__}"
            )
    k = tick.k
    ctrl = system.controller
    fwd, bwd = system.forward, system.backward  # with channel faults: what they drop counts
    q_m, _, q_s, _ = plant.state()
    reflected = reflected_force(system, tick)
    contact = np.asarray(plant.contact_force(), dtype=float)[:2]
    t_now = (k + 1) * system.dt  # the time of the state shown: after the tick

    def age(packet):
        return None if packet is None else t_now - packet.time

    master = SideOverlay(
        "master", np.asarray(plant.master_base[:2], dtype=float), plant.master_params, q_m,
        plant.slave_params, received_angles(ctrl.slave, tick.packet_m), age(tick.packet_m),
        bwd.delay(k), bwd.n_lost, bwd.n_sent, reflected,
    )  # fmt: skip
    slave = SideOverlay(
        "slave", np.asarray(plant.slave_base[:2], dtype=float), plant.slave_params, q_s,
        plant.master_params, received_angles(ctrl.master, tick.packet_s), age(tick.packet_s),
        fwd.delay(k), fwd.n_lost, fwd.n_sent, contact,
    )  # fmt: skip
    phase = ""
    if system.operator is not None and hasattr(system.operator, "phase"):
        phase = system.operator.phase(tick.t)
    return Overlay(t_now, phase, ctrl.name, master, slave)


def _arm_points(base: np.ndarray, params: ArmParams, q: np.ndarray) -> np.ndarray:
    elbow = base + params.l1 * np.array([math.cos(q[0]), math.sin(q[0])])
    return np.array([base, elbow, base + forward_kinematics(params, q)])


def _side_text(side: SideOverlay) -> str:
    age = "none yet" if side.packet_age is None else f"{side.packet_age:.3f} s"
    loss = f"{side.lost}/{side.sent}" + (
        f" ({100 * side.lost / side.sent:.1f} %)" if side.sent else ""
    )
    what = "reflected" if side.side == "master" else "contact"
    return (f"{side.side.upper()}\nreceives: delay {side.delay:.3f} s, age {age}\n"
            f"lost {loss}; {what} force {np.linalg.norm(side.force):.2f} N")  # fmt: skip


def draw_overlay(ax, overlay: Overlay, force_scale: float = FORCE_SCALE) -> list:
    """Draw ``overlay`` on a matplotlib Axes whose data coordinates are world metres; returns
    the artists added (a video that reuses its figure removes them for the next frame)."""
    added = []
    for side, colour in ((overlay.master, REFLECTED_RGB), (overlay.slave, CONTACT_RGB)):
        if side.ghost is not None:
            pts = _arm_points(side.base, side.remote_params, side.ghost)
            added += ax.plot(pts[:, 0], pts[:, 1], "-", color=GHOST_RGB, alpha=GHOST_ALPHA,
                             lw=6, solid_capstyle="round", zorder=5)  # fmt: skip
            added += ax.plot(pts[-1, 0], pts[-1, 1], "o", color=GHOST_RGB, alpha=GHOST_ALPHA,
                             ms=10, zorder=5)  # fmt: skip
        force = np.asarray(side.force, dtype=float)
        length = float(np.linalg.norm(force)) * force_scale
        if length > 1e-4:
            tip = side.tip
            dx, dy = force * force_scale
            added.append(ax.arrow(tip[0], tip[1], dx, dy, color=colour, width=0.008,
                     head_width=min(0.04, 0.6 * length), head_length=min(0.04, 0.5 * length),
                     length_includes_head=True, zorder=6))  # fmt: skip
        added.append(ax.text(side.base[0], side.base[1] - 0.52, _side_text(side), ha="center",
                             va="top", fontsize=7, family="monospace", zorder=7,
                             bbox={"facecolor": "white", "alpha": 0.7, "lw": 0}))  # fmt: skip
    head = f"t = {overlay.t:6.3f} s   phase: {overlay.phase or '-'}   {overlay.controller}"
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    added.append(ax.text((x0 + x1) / 2, y1 - 0.03 * (y1 - y0), head, ha="center", va="top",
                         fontsize=8, family="monospace", zorder=7,
                         bbox={"facecolor": "white", "alpha": 0.7, "lw": 0}))  # fmt: skip
    added.append(ax.text(x0 + 0.01 * (x1 - x0), y0 + 0.02 * (y1 - y0),
                         "ghost: remote arm as this side last received it", color=GHOST_RGB,
                         fontsize=7, zorder=7))  # fmt: skip
    return added


def world_to_pixel(extent: Sequence[float], width: int, height: int, xy) -> tuple[float, float]:
    """``(column, row)`` of world point ``xy`` (m) in an image of the view ``extent``."""
    x0, x1, y0, y1 = extent
    return (float(xy[0]) - x0) / (x1 - x0) * width, (y1 - float(xy[1])) / (y1 - y0) * height


def can_draw() -> bool:
    """Whether matplotlib, which draws the overlays of :func:`render_frame`, is installed."""
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def _figure(width: int, height: int):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as err:
        raise ImportError(
            "overlays are drawn with matplotlib: pip install 'teleop_gym[render]'"
        ) from err
    fig = Figure(figsize=(width / 100, height / 100), dpi=100)
    return fig, FigureCanvasAgg(fig)


def render_frame(
    system,
    tick=None,
    width: int = 640,
    height: int = 360,
    overlays: bool = True,
    targets: Sequence[Sequence[float]] | None = None,
    force_scale: float = FORCE_SCALE,
) -> np.ndarray:
    """The plant's top view, with the overlays of ``tick`` drawn on it when ``overlays`` and a
    tick are given; uint8 ``(height, width, 3)``."""
    plant = system.plant
    base = plant.render_rgb(width=width, height=height, targets=targets)
    if not overlays or tick is None:
        return base
    overlay = overlay_of(system, tick)
    extent = top_view_extent(plant.master_base, plant.slave_base, width, height)
    fig, canvas = _figure(width, height)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.imshow(base, extent=extent, origin="upper", interpolation="nearest", aspect="auto")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_axis_off()
    draw_overlay(ax, overlay, force_scale)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def gui_items(overlay: Overlay, z: float, force_scale: float = FORCE_SCALE):
    """The overlay as PyBullet debug items at height ``z`` (m): ``(lines, texts)`` with lines
    ``(from, to, rgb, width)`` (the force arrows) and texts ``(text, position, rgb, size)``.
    The ghosts are bodies of the viewer (``TeleopSim.show_ghosts``), not debug items: a debug
    item waits for a frame of the GUI (about 30 ms under software rendering)."""
    lines, texts = [], []
    for side, colour in ((overlay.master, REFLECTED_RGB), (overlay.slave, CONTACT_RGB)):
        force = np.asarray(side.force, dtype=float) * force_scale
        if float(np.linalg.norm(force)) > 1e-4:
            tip = side.tip
            lines.append(((tip[0], tip[1], z), (tip[0] + force[0], tip[1] + force[1], z),
                          colour, 5.0))  # fmt: skip
        age = "-" if side.packet_age is None else f"{side.packet_age:.2f}"
        line = (f"{side.side.upper()}: delay {side.delay:.2f} s, age {age} s, lost "
                f"{side.lost}, force {np.linalg.norm(side.force):.1f} N")  # fmt: skip
        texts.append((line, (side.base[0] - 0.4, side.base[1] - 0.45, z), (0.1, 0.1, 0.1), 1.0))
    head = f"t = {overlay.t:.2f} s  phase: {overlay.phase or '-'}  {overlay.controller}"
    texts.append((head, (-0.6, 0.75, z), (0.1, 0.1, 0.1), 1.4))
    return lines, texts
