# A person at the master: the GUI session under a virtual display, driven by synthetic keys.
"""teleop_gym.play: the HumanOperator's spring, the session CSV, and a whole session under
Xvfb with xdotool pressing the arrow keys (skipped, with the reason, where either is missing;
``.ci/run`` installs both)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from teleop_gym import play
from teleop_gym.arm import ArmParams, forward_kinematics, jacobian


def test_the_hand_is_a_spring_to_the_target_with_a_force_limit() -> None:
    params = ArmParams()
    hand = play.HumanOperator(params, K=100.0, D=5.0, max_force=10.0)
    q = np.array([0.2, 1.2])
    x = forward_kinematics(params, q)
    assert np.allclose(hand.torque(0.0, q, np.zeros(2)), 0.0)  # the target starts at the tip
    hand.target = x + np.array([0.05, 0.0])  # 5 cm: 5 N, inside the limit
    np.testing.assert_allclose(hand.torque(0.0, q, np.zeros(2)),
                               jacobian(params, q).T @ np.array([5.0, 0.0]))  # fmt: skip
    hand.target = x + np.array([0.0, 0.5])  # 50 N asked: limited to 10 N
    np.testing.assert_allclose(hand.torque(0.0, q, np.zeros(2)),
                               jacobian(params, q).T @ np.array([0.0, 10.0]))  # fmt: skip
    with pytest.raises(ValueError, match="K must be"):
        play.HumanOperator(params, K=-1.0)


def test_without_a_display_it_says_so_and_exits(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    done = subprocess.run([sys.executable, "-m", "teleop_gym.play", "--out",
                           str(tmp_path / "s.csv")], env=env, capture_output=True, text=True,
                          timeout=60)  # fmt: skip
    assert done.returncode == 1
    assert "needs a display" in done.stderr and "Traceback" not in done.stderr
    assert not (tmp_path / "s.csv").exists()


def test_session_csv_round_trip(tmp_path: Path) -> None:
    series = {"t": np.arange(3) * 1e-3, "q_m": np.arange(6.0).reshape(3, 2) / 7,
              "age_m": np.array([np.nan, 0.1, 0.2])}  # fmt: skip
    play.write_session(tmp_path / "s.csv", series)
    back = play.read_session(tmp_path / "s.csv")
    assert set(back) == set(series)
    for key, values in series.items():
        np.testing.assert_array_equal(back[key], values)  # repr() floats: exact


@pytest.fixture
def virtual_display():
    missing = [tool for tool in ("Xvfb", "xdotool") if shutil.which(tool) is None]
    if missing:
        pytest.skip(f"{' and '.join(missing)} not installed (apt-get install xvfb xdotool)")
    number = 90 + os.getpid() % 100
    server = subprocess.Popen(
        ["Xvfb", f":{number}", "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    socket = Path(f"/tmp/.X11-unix/X{number}")  # fmt: skip
    for _ in range(100):
        if socket.exists():
            break
        time.sleep(0.05)
    yield f":{number}"
    server.terminate()
    server.wait(10)


def test_a_session_driven_by_the_keyboard_is_recorded_and_scored(virtual_display, tmp_path):
    """Five seconds in case 1.1's world with a 0.2 s delay; the right arrow is held from the
    session's first simulated second to its second (read from its progress lines, so a session
    slower than real time holds it as long): the target moves right at the key speed, the
    master's tip follows, the slave follows it, and the CSV holds every tick of the benchmark's
    series, scored with the benchmark's metrics."""
    env = {**os.environ, "DISPLAY": virtual_display}
    out = tmp_path / "session.csv"
    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "teleop_gym.play", "--scenario", "case1.1", "--delay", "0.2",
         "--seconds", "5", "--out", str(out)],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    progress = re.compile(r"^t = ([0-9.]+) s of 5 s \(([0-9.]+)x real time\)$")
    lines: list[str] = []

    def simulated(at_least: float, or_end: bool = False) -> float:
        """Read the session's lines until it has run ``at_least`` s; the time it says (the end,
        5 s, if it ends first and ``or_end``)."""
        for line in proc.stdout:
            lines.append(line)
            found = progress.match(line.strip())
            if found and float(found.group(1)) >= at_least:
                return float(found.group(1))
        if or_end:
            return 5.0
        raise AssertionError(f"the session ended before t = {at_least} s: {lines}")

    try:
        deadline = time.monotonic() + 120
        for line in proc.stdout:  # wait until the first tick has run
            if "session started" in line or time.monotonic() > deadline:
                break
        window = subprocess.run(["xdotool", "search", "--name", "Bullet"], env=env,
                                capture_output=True, text=True).stdout.split()[0]  # fmt: skip
        xdo = ["xdotool"]
        simulated(1.0)
        subprocess.run([*xdo, "keydown", "--window", window, "Right"], env=env, check=True)
        simulated(2.0)
        subprocess.run([*xdo, "keyup", "--window", window, "Right"], env=env, check=True)
        # a second of simulated time after the keyup (a line already written before the keyup
        # was read, or one the GUI wrote before it saw the keyup, says less)
        released_by = simulated(simulated(0.0, or_end=True) + 1.0, or_end=True)
        rest = proc.communicate(timeout=300)[0]
    finally:
        proc.kill()
    assert proc.returncode == 0, rest
    said = [progress.match(line.strip()) for line in lines + rest.splitlines()]
    assert [float(m.group(1)) for m in said if m] == [1.0, 2.0, 3.0, 4.0, 5.0]
    series = play.read_session(out)
    assert len(series["t"]) == 5000
    for key in ("q_m", "q_s", "tau_op", "tau_env", "tau_m", "tau_s", "z_md", "age_s", "target"):
        assert key in series
    target = series["target"]
    assert target[-1, 0] - target[0, 0] > 0.05 and abs(target[-1, 1] - target[0, 1]) < 1e-9
    # the target moves right by the key speed over each input read (every 10 ticks) that saw
    # the key: pressed once the session said t = 1 s, released after it said t = 2 s (about
    # 100 reads), up by the time of released_by
    step = play.KEY_SPEED * 1e-3 * 10
    moves = np.diff(target[:, 0])
    moved = np.flatnonzero(np.abs(moves) > 1e-12)
    np.testing.assert_allclose(moves[moved], step, rtol=1e-9)
    assert moved[0] >= 1000 and moved[-1] < released_by * 1000
    assert 50 <= len(moved) <= (released_by - 1.0) * 100, (len(moved), released_by)
    params = ArmParams()
    tip_m = np.array([forward_kinematics(params, q) for q in series["q_m"]])
    tip_s = np.array([forward_kinematics(params, q) for q in series["q_s"]])
    assert tip_m[-1, 0] - tip_m[0, 0] > 0.03  # the hand pulled the master's tip right
    assert tip_s[-1, 0] - tip_s[0, 0] > 0.02  # and the slave followed through the channel
    assert np.nanmax(np.abs(series["tau_op"])) > 0.01
    assert np.nanmin(series["age_s"][1000:]) == pytest.approx(0.2)  # the slave got 0.2 s old news
    summary = json.loads(out.with_suffix(".json").read_text())
    rescored = play.score(series, "case1.1")
    assert summary["metrics"]["rms_coordination_error"] == pytest.approx(
        rescored["rms_coordination_error"], rel=1e-12
    )
    assert 0.0 < rescored["rms_coordination_error"] < 0.5


def test_the_mouse_maps_onto_the_arms_plane(virtual_display) -> None:
    """A pixel of the GUI maps back to the world point the GUI's camera draws there (the
    mouse sets the target through this map)."""
    script = (
        "import numpy as np\n"
        "from teleop_gym.plants.bullet import TeleopSim\n"
        "sim = TeleopSim(gui=True)\n"
        "w, h, view, proj = sim._viewer.getDebugVisualizerCamera()[:4]\n"
        "V, P = np.array(view).reshape(4, 4).T, np.array(proj).reshape(4, 4).T\n"
        "for point in [(1.0, 0.0), (-1.0, 0.3), (0.5, -0.4)]:\n"
        "    c = P @ V @ np.array([*point, 0.1, 1.0])\n"
        "    x, y = (c[0] / c[3] + 1) / 2 * w, (1 - c[1] / c[3]) / 2 * h\n"
        "    back = sim._pointer_on_plane(x, y, 0.1)\n"
        "    assert np.allclose(back, point, atol=1e-6), (point, back)\n"
        "sim.close()\n"
        "print('mapped')\n"
    )
    env = {**os.environ, "DISPLAY": virtual_display}
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert done.returncode == 0 and "mapped" in done.stdout, done.stderr[-2000:]
