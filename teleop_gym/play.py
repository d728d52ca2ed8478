# A person at the master: drive its tip with the mouse or the keyboard in PyBullet's GUI.
"""``python -m teleop_gym.play [--delay case2] [--controller pd] [--seconds 60]``.

Opens PyBullet's GUI on a top view of both arms. The person holds the master's tip through a
virtual spring: the tip is pulled towards a target point that the **mouse** sets (hold the
left button and move: the target follows the pointer on the arms' plane) or the **arrow keys**
move (0.15 m/s while held). The spring and damper (:class:`HumanOperator`) give the operator
torque ``tau_op = J_m^T (K (x_target - x) - D dx)``, limited to ``--max-force`` N, which enters
the master exactly where the scripted operator's does; the slave follows through the channel
and the controller. The overlays of :mod:`teleop_gym.views` show each side's ghost of the
remote arm as last received, the contact and reflected forces, the delays, packet ages and
loss; the target is drawn as a cross. A gamepad is not read (PyBullet's GUI has no joystick
events).

The session runs in real time (slower if this machine cannot keep up) for ``--seconds`` or
until the window is closed, printing ``session started`` at its first tick and then, each
simulated second, the simulated time and the pace (``t = 3 s of 60 s (0.98x real time)``: a
script driving the session reads its time there). It is recorded by the runner as the
benchmark records a run: a CSV with one row per 1 ms tick of the same series (``t``, ``q_m1``
... ``tau_s2``, the desired states, packet ages, delays; :func:`read_session` reads it back)
plus the person's target, and beside it a JSON of the benchmark's metrics over the whole
session (:func:`score`). Without a display it says so and exits with status 1.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import checks, views
from .arm import ArmParams, forward_kinematics, jacobian
from .channel import delay_argument
from .config import TeleopConfig

__all__ = ["HumanOperator", "main", "read_session", "score", "write_session"]

KEY_SPEED = 0.15  # m/s of the target while an arrow key is held
_INPUT_EVERY = 10  # ticks between reads of the GUI's input events
_GHOST_EVERY = 33  # ticks between updates of the ghosts and the target marker (30 per s)
_TEXT_EVERY = 495  # ticks between updates of the texts and arrows (each waits for a frame)
_PROGRESS_EVERY = 1000  # ticks between the progress lines on stdout (1 s of simulated time)


class HumanOperator:
    """The person's hand on the master's tip: a spring ``K`` (N/m) and damper ``D`` (N s/m)
    towards :attr:`target` (m, in the master's base frame), force limited to ``max_force``
    (N). The target starts at the tip's first measured position."""

    def __init__(self, params: ArmParams, K: float = 150.0, D: float = 8.0,
                 max_force: float = 15.0) -> None:  # fmt: skip
        self.params = params
        self.K = checks.positive("K", K, "N/m")
        self.D = checks.nonnegative("D", D, "N s/m")
        self.max_force = checks.positive("max_force", max_force, "N")
        self.target = None
        self.source = "keyboard"

    def reset(self, rng: np.random.Generator) -> None:
        self.target = None  # set from the first measured tip position

    def phase(self, t: float) -> str:
        return f"person ({self.source})"

    def info(self) -> dict[str, Any]:
        return {"K": self.K, "D": self.D, "max_force": self.max_force}

    def torque(self, t: float, q_m, dq_m) -> np.ndarray:
        x = forward_kinematics(self.params, q_m)
        if self.target is None:
            self.target = x.copy()
        J = jacobian(self.params, q_m)
        force = self.K * (self.target - x) - self.D * (J @ dq_m)
        norm = float(np.linalg.norm(force))
        if norm > self.max_force:
            force *= self.max_force / norm
        return J.T @ force


def has_display() -> str | None:
    """None when a GUI can open here, else why not."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        return (
            "teleop_gym.play needs a display for PyBullet's GUI, and DISPLAY is not set: run it "
            "on a desktop, or under a virtual display (xvfb-run python -m teleop_gym.play)"
        )
    return None


class _Session:
    """The observer of the run: input, overlays, real-time pacing; records the target."""

    def __init__(self, operator: HumanOperator, n: int, realtime: float) -> None:
        self.operator = operator
        self.n = n
        self.targets = np.full((n, 2), np.nan)
        self.realtime = realtime
        self.started = None
        self.mouse_down = False
        self.ended = ""

    def __call__(self, system, tick) -> bool:
        plant, k = system.plant, tick.k
        op = self.operator
        base = np.asarray(plant.master_base[:2], dtype=float)
        if op.target is not None:
            self.targets[k] = base + op.target
        if self.started is None:
            self.started = time.perf_counter()
            print("session started", flush=True)  # a driver (a test, a script) waits for it
        if not plant.gui_connected():
            self.ended = "window closed"
            return True
        z = float(plant.master_base[2])
        if k % _INPUT_EVERY == 0 and op.target is not None:
            read = plant.gui_input(z)
            if read["button"] is not None:
                self.mouse_down = read["button"]
            if self.mouse_down and read["pointer"] is not None:
                op.target = np.asarray(read["pointer"]) - base
                op.source = "mouse"
            if read["arrows"] != (0, 0):
                op.target = op.target + KEY_SPEED * system.dt * _INPUT_EVERY * np.asarray(
                    read["arrows"], dtype=float
                )
                op.source = "keyboard"
        if k % _GHOST_EVERY == 0:
            overlay = views.overlay_of(system, tick)
            target = None if op.target is None else base + op.target
            plant.show_ghosts(overlay.master.ghost, overlay.slave.ghost, target)
            if k % _TEXT_EVERY == 0:
                plant.debug_draw(*views.gui_items(overlay, z + 0.05))
        if (k + 1) % _PROGRESS_EVERY == 0:  # (a driver reads the simulated time here)
            wall = time.perf_counter() - self.started
            t = (k + 1) * system.dt
            print(f"t = {t:g} s of {self.n * system.dt:g} s ({t / max(wall, 1e-9):.2f}x "
                  "real time)", flush=True)  # fmt: skip
        ahead = (k + 1) * system.dt / self.realtime - (time.perf_counter() - self.started)
        if ahead > 0:
            time.sleep(ahead)
        return False


def _columns(series: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray]]:
    out = []
    for name, values in series.items():
        values = np.asarray(values)
        if values.ndim == 1:
            out.append((name, values))
        else:
            out += [(f"{name}{i + 1}", values[:, i]) for i in range(values.shape[1])]
    return out


def write_session(path: str | Path, series: dict[str, np.ndarray]) -> None:
    """One row per tick, one column per entry of each series (``q_m`` -> ``q_m1, q_m2``)."""
    columns = _columns(series)
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow([name for name, _ in columns])
        for row in zip(*(values for _, values in columns), strict=True):
            writer.writerow([repr(float(v)) for v in row])


def read_session(path: str | Path) -> dict[str, np.ndarray]:
    """The series of a session CSV, joined back (``q_m1, q_m2`` -> ``q_m`` of shape (n, 2))."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    header, data = rows[0], np.array(rows[1:], dtype=float).reshape(len(rows) - 1, len(rows[0]))
    series: dict[str, Any] = {}
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(header):
        stem = name.rstrip("0123456789")
        if stem != name and stem not in ("t",):
            groups.setdefault(stem, []).append(i)
        else:
            series[name] = data[:, i]
    for stem, idx in groups.items():
        series[stem] = data[:, idx]
    return series


def score(series: dict[str, np.ndarray], scenario: str = "case1.2") -> dict[str, Any]:
    """The benchmark's metrics of a session (the runner's summary), over the whole session: a
    person follows no script, so the scenario's windows become the session's length."""
    from .runner import summarize_series
    from .scenarios import get_scenario

    t = np.asarray(series["t"])
    end = float(t[-1]) if t.size else 0.0
    keys = ("t", "q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env", "z_md", "z_sd", "zhat")
    return summarize_series(get_scenario(scenario), {k: series[k] for k in keys if k in series},
                            None, end, whole=True)  # fmt: skip


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m teleop_gym.play",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("--scenario", default="case1.2", help="world and delay (default: wall)")
    parser.add_argument("--delay", default=None, help="delay spec: seconds, 'case1', 'case2'")
    parser.add_argument("--controller", default="predictive_pd")
    parser.add_argument("--seconds", type=float, default=60.0, help="session length (s)")
    parser.add_argument("--out", type=Path, default=Path("session.csv"), help="recorded CSV")
    parser.add_argument("--max-force", type=float, default=15.0, help="hand force limit (N)")
    parser.add_argument("--realtime", type=float, default=1.0,
                        help="simulated seconds per wall second (default 1)")  # fmt: skip
    args = parser.parse_args(argv)
    reason = has_display()
    if reason:
        print(reason, file=sys.stderr)
        return 1
    delay = delay_argument(args.delay)
    try:
        if not (math.isfinite(args.seconds) and args.seconds > 0):
            raise ValueError(f"--seconds must be > 0, actual value: {args.seconds!r}")
        checks.positive("--realtime", args.realtime)
        config = TeleopConfig.make(args.scenario, delay=delay, controller=args.controller,
                                   backend="pybullet", duration=args.seconds, gui=True)  # fmt: skip
        params = config.master_params or ArmParams()
        operator = HumanOperator(params, max_force=args.max_force)
    except ValueError as err:
        parser.error(str(err))
    from .runner import run_config

    session = _Session(operator, config.n_ticks, args.realtime)
    print(__doc__.split("\n\n")[1], file=sys.stderr)
    result = run_config(config, 0, delay_free_partner=False, observe=session,
                        operator=operator)  # fmt: skip
    series = dict(result.series)
    series["target"] = session.targets[: len(series["t"])]
    write_session(args.out, series)
    metrics = score(series, args.scenario)
    summary = args.out.with_suffix(".json")
    summary.write_text(
        json.dumps(
            {"metrics": metrics, "ended": session.ended or "time up", "command": sys.argv},
            indent=1,
            default=float,
        )
        + "\n"
    )
    print(
        f"{len(series['t'])} ticks recorded -> {args.out} (metrics: {summary}); RMS "
        f"coordination error {metrics['rms_coordination_error']:.4f} rad"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
