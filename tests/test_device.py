# A device at the master: the protocol, the UDP bridge, a second process as the device, a dead peer.
"""teleop_gym.device: the packets byte by byte, bad values refused by name, the DeviceOperator's
law, the UDP bridge against a raw socket (hold-newest, strangers, a read that never waits, the
watchdog), a 5 s loopback session at wall-clock pace with the reference peer in a second
process (0.1 s delay, case 1.2's wall), a peer killed mid-session, and a missing peer."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from teleop_gym import device, play
from teleop_gym.arm import ArmParams, forward_kinematics, jacobian, tip_force

PARAMS = ArmParams()
KP = np.array([6.0, 2.0])  # N m/rad, the PD coupling of eq (40): the static offset in contact
SESSION = dict(scenario="case1.2", delay=0.1, seconds=5.0)


def _raw() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    return sock


def _hand(seq: int, value=(0.0, 0.0), rate=(0.0, 0.0), stamp: float = 0.0) -> bytes:
    return device.encode_hand(device.HandSample(seq, stamp, np.array(value), np.array(rate)))


def _peer(address, *extra: str) -> subprocess.Popen:
    host, port = address
    command = [
        sys.executable,
        "-u",
        "-m",
        "teleop_gym.device",
        "peer",
        "--connect",
        f"{host}:{port}",
        # the session's once-per-process warm-up (compiled code, the Lemma 2 solve on the
        # tests' empty certificate store) runs before it reads the hellos: 10 s on the loaded
        # 2-core machine, the reference peer's default connect timeout
        "--connect-timeout",
        "120",
        *extra,
    ]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


# ---------------------------------------------------------------- the packets


def test_the_packets_are_laid_out_as_documented() -> None:
    """Little-endian, no padding; the offsets of docs/device.md."""
    assert device.PACKET_SIZES == {
        "hello": 16,
        "welcome": 32,
        "hand": 48,
        "feedback": 80,
        "bye": 16,
    }
    hello = device.encode_hello(7, "force")
    assert hello[:4] == b"TG\x01\x01" and hello[4:8] == (7).to_bytes(4, "little")
    assert hello[8:12] == (1).to_bytes(4, "little")  # mode: 0 position, 1 force
    welcome = device.encode_welcome(1, "position", 1e-3, 0.5)
    assert welcome[3] == 2 and np.frombuffer(welcome[16:32], "<f8").tolist() == [1e-3, 0.5]
    hand = _hand(3, (0.25, -0.5), (1.5, 2.0), stamp=0.125)
    assert hand[3] == 3 and hand[4:8] == (3).to_bytes(4, "little")
    assert np.frombuffer(hand[8:48], "<f8").tolist() == [0.125, 0.25, -0.5, 1.5, 2.0]
    fb = device.Feedback(
        12,
        0.012,
        np.array([1.0, -2.0]),
        np.array([0.3, 0.1]),
        np.array([0.01, 0.02]),
        11,
        device.FLAG_HELD,
    )
    data = device.encode_feedback(40, fb)
    assert data[3] == 4 and int.from_bytes(data[8:12], "little") == 12
    assert int.from_bytes(data[12:16], "little") == 11  # ack
    assert np.frombuffer(data[16:72], "<f8").tolist() == [0.012, 1, -2, 0.3, 0.1, 0.01, 0.02]
    assert int.from_bytes(data[72:76], "little") == device.FLAG_HELD
    seq, back = device.decode(data)
    assert seq == 40 and back.k == 12 and back.ack == 11 and back.flags == device.FLAG_HELD
    np.testing.assert_array_equal(back.force, fb.force)  # float64 on the wire: exact
    assert device.decode(hello) == device.Hello(7, "force")
    assert device.decode(welcome) == device.Welcome(1, "position", 1e-3, 0.5)
    assert device.decode(device.encode_bye(9, 1)) == device.Bye(9, 1)
    sample = device.decode(hand)
    assert sample.seq == 3 and sample.stamp == 0.125 and sample.rate.tolist() == [1.5, 2.0]


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"TG\x01\x03" + bytes(10), "a hand packet of 14 bytes from 127.0.0.1:5, expected 48"),
        (b"XY" + bytes(46), "not a teleop_gym device packet: expected at least 8 bytes"),
        (b"TG", "a 2-byte datagram"),
        (b"TG\x02\x03" + bytes(44), "protocol version 2 from 127.0.0.1:5, expected 1"),
        (b"TG\x01\x09" + bytes(44), "packet kind 9"),
        (b"TG\x01\x01" + bytes(4) + (5).to_bytes(4, "little") + bytes(4), "mode code 5"),
    ],
)
def test_a_bad_packet_is_refused_naming_what_is_wrong(data: bytes, message: str) -> None:
    with pytest.raises(device.DeviceProtocolError, match=message):
        device.decode(data, ("127.0.0.1", 5))


def test_bad_values_are_refused_naming_the_value_and_what_was_expected() -> None:
    cases = [
        (lambda: device.UDPDevice("127.0.0.1"), "listen must be 'HOST:PORT'.*'127.0.0.1'"),
        (
            lambda: device.UDPDevice("127.0.0.1:http"),
            r"listen port must be an integer in \[0, 65535\], actual value: 'http'",
        ),
        (lambda: device.UDPDevice("127.0.0.1:70000"), "listen port .* actual value: '70000'"),
        (lambda: device.UDPDevice("300.1.1.1:9870"), "host '300.1.1.1' is not an IPv4 address"),
        (lambda: device.UDPDevice(":9870"), "listen host must be a host name"),
        (
            lambda: device.UDPDevice("127.0.0.1:0", mode="velocity"),
            r"mode must be one of \['position', 'force'\], actual value: 'velocity'",
        ),
        (lambda: device.UDPDevice("127.0.0.1:0", timeout_s=0), "timeout_s must be > 0 s"),
        (
            lambda: device.DeviceLink("127.0.0.1:0"),
            r"connect port must be an integer in \[1, 65535\], actual value: '0'",
        ),
        (lambda: device.DeviceOperator(object()), "must implement the Device protocol"),
        (lambda: device.DeviceOperator(device.LocalDevice(), scale=-1.0), "scale must be > 0"),
        (lambda: device.VirtualHand(move=(0.1,)), r"move must be 2 finite numbers \(m\)"),
        (lambda: device.run_session(device.LocalDevice(), realtime=0.0), "realtime must be > 0"),
        (lambda: device.encode_hello(0, "torque"), "mode must be one of"),
    ]
    for make, message in cases:
        with pytest.raises(ValueError, match=message):
            make()
    with device.UDPDevice("127.0.0.1:0") as taken:
        port = taken.address[1]
        with pytest.raises(device.DeviceError, match=f"cannot listen on 127.0.0.1:{port}: "):
            device.UDPDevice(f"127.0.0.1:{port}")


# ---------------------------------------------------------------- the operator


class _Scripted:
    """A device that reads what the test sets and keeps what it is written."""

    def __init__(self, mode: str) -> None:
        self.mode = mode
        self.sample = device.HandSample(0, 0.0, np.zeros(2), np.zeros(2))
        self.written: list = []

    def start(self) -> None:
        pass

    def read(self, t: float) -> device.HandSample:
        return self.sample

    def write(self, t: float, feedback: device.Feedback) -> None:
        self.written.append(feedback)

    def close(self) -> None:
        pass


def test_the_device_operator_is_the_humans_spring_at_the_devices_target() -> None:
    """Position mode: the HumanOperator's law at ``x_0 + scale (p - p_0)`` (its damper on the
    relative velocity), the reaction written back; force mode: the device's force, limited."""
    q, dq = np.array([-0.4, 1.6]), np.array([0.3, -0.2])
    x, J = forward_kinematics(PARAMS, q), jacobian(PARAMS, q)
    hand = _Scripted("position")
    hand.sample = device.HandSample(0, 0.0, np.array([0.5, 0.5]), np.zeros(2))
    op = device.DeviceOperator(hand, PARAMS, K=100.0, D=5.0, max_force=10.0, scale=2.0)
    assert isinstance(hand, device.Device)
    op.reset(np.random.default_rng(0))
    np.testing.assert_allclose(op.torque(0.0, q, np.zeros(2)), 0.0, atol=1e-15)  # no pull
    hand.sample = device.HandSample(1, 0.001, np.array([0.52, 0.5]), np.zeros(2))  # 2 cm
    person = play.HumanOperator(PARAMS, K=100.0, D=5.0, max_force=10.0)
    person.target = x + np.array([0.04, 0.0])  # scale 2: 4 cm at the master
    np.testing.assert_allclose(op.torque(0.001, q, dq), person.torque(0.0, q, dq), rtol=1e-12)
    hand.sample = device.HandSample(2, 0.002, np.array([0.52, 0.5]), np.array([0.1, 0.0]))
    force = 100.0 * np.array([0.04, 0.0]) + 5.0 * (np.array([0.2, 0.0]) - J @ dq)
    np.testing.assert_allclose(op.torque(0.002, q, dq), J.T @ force, rtol=1e-12)
    fb = hand.written[-1]
    assert (fb.k, fb.t, fb.ack, fb.flags) == (2, 0.002, 2, 0)
    np.testing.assert_allclose(fb.force, -force, rtol=1e-12)  # the reaction on the hand
    np.testing.assert_allclose(fb.x, x)
    np.testing.assert_allclose(fb.dx, J @ dq)
    op.torque(0.003, q, dq)  # no new sample: held
    assert hand.written[-1].flags == device.FLAG_HELD
    series = op.series()
    assert series["hand_seq"].tolist() == [0, 1, 2, 2] and series["hand_held"].tolist() == [
        0,
        0,
        0,
        1,
    ]
    push = _Scripted("force")
    op = device.DeviceOperator(push, PARAMS, max_force=10.0)
    op.reset(np.random.default_rng(0))
    push.sample = device.HandSample(0, 0.0, np.array([3.0, -4.0]), np.zeros(2))
    np.testing.assert_allclose(op.torque(0.0, q, dq), J.T @ np.array([3.0, -4.0]))
    push.sample = device.HandSample(1, 0.0, np.array([30.0, -40.0]), np.zeros(2))  # 50 N
    np.testing.assert_allclose(op.torque(0.001, q, dq), J.T @ np.array([6.0, -8.0]))
    assert push.written[-1].flags == device.FLAG_LIMITED
    np.testing.assert_allclose(push.written[-1].force, [-6.0, 8.0])
    assert np.isnan(op.series()["hand_x"]).all()  # no target in force mode


def test_a_local_hand_in_force_mode_pushes_with_the_force_it_reads() -> None:
    """The reference peer's hand in this process (no network), in force mode: the master gets
    ``J_m^T F`` of the force read, the device is written ``-F``, the slave moves to the wall."""
    force = device.LocalDevice(device.VirtualHand("force"))
    short = device.run_session(force, realtime=1e6, scenario="case1.2", delay=0.1, seconds=2.0)
    f = short.series
    pushed = -f["f_hand"]  # the hand's force on the master tip
    np.testing.assert_allclose(
        f["tau_op"],
        [jacobian(PARAMS, q).T @ p for q, p in zip(f["q_m"], pushed, strict=True)],
        atol=1e-12,
    )
    np.testing.assert_array_equal(pushed[1:], f["hand"][1:])  # within max_force: as read
    tip = forward_kinematics(PARAMS, f["q_s"][-1]) - forward_kinematics(PARAMS, f["q_s"][0])
    assert tip[0] > 0.03  # towards the wall


class _Slow(device.LocalDevice):
    """The local hand, its writes slowed down (a loaded machine), lost at read ``lost_at``."""

    def __init__(self, slow: float, lost_at: int | None = None) -> None:
        super().__init__()
        self.slow, self.lost_at, self.reads = slow, lost_at, 0

    def read(self, t: float) -> device.HandSample:
        self.reads += 1
        if self.reads - 1 == self.lost_at:
            raise device.DevicePeerLost(f"lost at t = {t:.3f} s", None, 1.0, 0.5, t)
        return super().read(t)

    def write(self, t: float, feedback: device.Feedback) -> None:
        time.sleep(self.slow)
        super().write(t, feedback)


def test_a_session_behind_the_wall_clock_runs_every_tick_and_only_a_loss_cuts_it() -> None:
    """A session that cannot keep up (each tick 2 ms of wall time at 1 ms per tick) is late,
    not short: every tick runs, reads and writes the device once, and it ends "time up"; a
    device lost at tick 120 ends it at that tick, recorded up to it, the hand let go there."""
    slow = _Slow(2e-3)
    late = device.run_session(slow, scenario="case1.2", delay=0.1, seconds=0.3)
    assert late.ended == "time up" and len(late.series["t"]) == 300 == slow.reads
    assert late.series["hand_seq"].tolist() == list(range(300))  # a new sample every tick
    assert late.timing["late_ticks"] > 100 and late.timing["wall_s"] > 0.5
    lost = _Slow(0.0, lost_at=120)
    with pytest.raises(device.DevicePeerLost, match="lost at t = 0.120 s") as err:
        device.run_session(lost, realtime=1e6, scenario="case1.2", delay=0.1, seconds=0.3)
    cut = err.value.session
    assert cut.ended == "device lost: lost at t = 0.120 s" and len(cut.series["t"]) == 121
    assert cut.series["hand_seq"][-1] == -1 and np.all(cut.series["tau_op"][-1] == 0.0)
    assert cut.series["hand_seq"][:-1].tolist() == list(range(120)) and lost.reads == 121


# ---------------------------------------------------------------- the UDP bridge


def test_the_bridge_holds_the_newest_ignores_strangers_never_waits_and_watches() -> None:
    dev = device.UDPDevice("127.0.0.1:0", timeout_s=0.3, connect_timeout_s=2.0)
    peer, stranger = _raw(), _raw()
    peer.sendto(device.encode_hello(0, "position"), dev.address)
    peer.sendto(_hand(0, (0.1, 0.2)), dev.address)
    dev.start()
    assert device.decode(peer.recvfrom(512)[0]) == device.Welcome(0, "position", 1e-3, 0.3)
    assert dev.read(0.0).value.tolist() == [0.1, 0.2]
    peer.sendto(_hand(2, (0.3, 0.4)), dev.address)
    peer.sendto(_hand(1, (9.0, 9.0)), dev.address)  # late: older than the newest
    stranger.sendto(_hand(5, (7.0, 7.0)), dev.address)
    time.sleep(0.02)
    assert dev.read(0.001).seq == 2 and dev.counts["stale"] == 1 and dev.counts["strangers"] == 1
    started = time.perf_counter()
    for k in range(100):  # nothing new: the newest is held, at once
        assert dev.read(0.002 + k * 1e-3).seq == 2
    assert time.perf_counter() - started < 0.05 and not dev._sock.getblocking()
    fb = device.Feedback(3, 0.003, np.array([1.0, 2.0]), np.zeros(2), np.zeros(2), 2)
    dev.write(0.003, fb)
    assert device.decode(peer.recvfrom(512)[0])[1].force.tolist() == [1.0, 2.0]
    peer.sendto(b"TG\x01\x03" + bytes(10), dev.address)
    time.sleep(0.02)
    where = f"127.0.0.1:{peer.getsockname()[1]}"
    with pytest.raises(device.DeviceProtocolError, match=f"14 bytes from {where}, expected 48"):
        dev.read(0.004)
    peer.sendto(device.encode_hello(1, "position"), dev.address)  # a straggler: ignored
    for _ in range(7):  # a peer that restarted counts from 0 again: stale, not alive
        peer.sendto(_hand(0), dev.address)
        time.sleep(0.05)
    with pytest.raises(
        device.DevicePeerLost,
        match=f"peer {where} went silent: no new hand packet for 0\\.[3-9]\\d\\d s "
        r"\(timeout_s = 0\.3 s\) at t = 0\.005 s of the session; the newest was seq 2 "
        r"\(9 stale ones",
    ) as lost:
        dev.read(0.005)
    assert lost.value.address == peer.getsockname() and lost.value.silence_s > 0.3
    assert isinstance(lost.value, TimeoutError)
    dev.close()
    assert isinstance(device.decode(peer.recvfrom(512)[0]), device.Bye)
    peer.sendto(device.encode_bye(3), dev.address)  # nobody listens any more: no error


def test_a_missing_or_wrong_peer_is_refused_within_the_timeout() -> None:
    dev = device.UDPDevice("127.0.0.1:0", connect_timeout_s=0.3)
    host, port = dev.address
    started = time.monotonic()
    with pytest.raises(
        device.DevicePeerMissing,
        match=f"no device peer said hello to "
        rf"{host}:{port} within connect_timeout_s = 0\.3 s",
    ):
        dev.start()
    assert 0.3 <= time.monotonic() - started < 0.6
    dev.close()
    dev, peer = device.UDPDevice("127.0.0.1:0", connect_timeout_s=0.3), _raw()
    peer.sendto(device.encode_hello(0, "position"), dev.address)
    with pytest.raises(device.DevicePeerMissing, match="said hello .* but sent no hand packet"):
        dev.start()
    dev.close()
    dev = device.UDPDevice("127.0.0.1:0", mode="position", connect_timeout_s=0.3)
    peer.sendto(device.encode_hello(0, "force"), dev.address)
    with pytest.raises(
        device.DeviceProtocolError,
        match="asked for mode 'force', this session "
        f"on 127.0.0.1:{dev.address[1]} expects mode 'position'",
    ):
        dev.start()
    dev.close()
    # the driver's end: no session at the address, then a session that goes silent
    silent = _raw()
    address = f"127.0.0.1:{silent.getsockname()[1]}"
    link = device.DeviceLink(address, connect_timeout_s=0.3)
    with pytest.raises(
        device.DevicePeerMissing,
        match=f"no teleop_gym session welcomed this "
        rf"device at {address} within connect_timeout_s = 0\.3 s",
    ):
        link.connect()
    link.close()
    welcome = device.encode_welcome(0, "position", 1e-3, 1.0)
    fb = device.Feedback(0, 0.0, np.zeros(2), np.zeros(2), np.zeros(2), 0)
    link = device.DeviceLink(address, timeout_s=0.2, connect_timeout_s=0.3)
    silent.sendto(welcome, ("127.0.0.1", link._sock.getsockname()[1]))  # waits for connect()
    link.connect()
    with pytest.raises(
        device.DevicePeerMissing,
        match=f"the session at {address} welcomed "
        r"this device but sent no feedback within connect_timeout_s = 0\.3 s",
    ):
        while True:
            link.poll(0.05)
    link.close()
    link = device.DeviceLink(address, timeout_s=0.2, connect_timeout_s=2.0)
    for data in (welcome, device.encode_feedback(0, fb)):
        silent.sendto(data, ("127.0.0.1", link._sock.getsockname()[1]))
    link.connect()
    assert [p[1].k for p in link.poll(0.05)] == [0]  # the first tick's feedback
    started = time.monotonic()
    with pytest.raises(device.DevicePeerLost, match=f"the session at {address} went silent"):
        while True:
            link.poll(0.05)
    assert 0.15 <= time.monotonic() - started < 0.5
    link.close()


def test_the_command_line_says_what_is_missing(tmp_path: Path, capsys) -> None:
    out = tmp_path / "s.csv"
    code = device.main(
        [
            "session",
            "--listen",
            "127.0.0.1:0",
            "--connect-timeout",
            "0.3",
            "--seconds",
            "1",
            "--out",
            str(out),
        ]
    )
    err = capsys.readouterr()
    assert code == 1 and "listening on 127.0.0.1:" in err.out and not out.exists()
    assert "teleop_gym.device: no device peer said hello to 127.0.0.1:" in err.err
    assert "python -m teleop_gym.device peer --connect 127.0.0.1:" in err.err
    with pytest.raises(SystemExit) as exit_:
        device.main(["session", "--listen", "localhost"])
    assert exit_.value.code == 2 and "listen must be 'HOST:PORT'" in capsys.readouterr().err
    for move, shown in (("0.1,0.2,0.3", "[0.1, 0.2, 0.3]"), ("a,b", "'a,b'"), ("nan,0", "[nan")):
        with pytest.raises(SystemExit) as exit_:
            device.main(["peer", "--move", move])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert f"--move must be 2 finite numbers (m), actual value: {shown}" in err


# ---------------------------------------------------------------- a second process as the device


def test_a_5s_loopback_session_with_the_device_in_a_second_process(tmp_path) -> None:
    """Case 1.2's world, 0.1 s each way, 5 s at wall-clock pace; the reference peer (a virtual
    hand) in another process. The slave follows the master into the wall; every feedback the
    master sent reached the peer as sent (the force in contact included), and every hand
    sample the master used is one the peer sent; scored like the GUI's session."""
    dev = device.UDPDevice("127.0.0.1:0", timeout_s=2.0, connect_timeout_s=120.0)
    record = tmp_path / "peer.csv"
    peer = _peer(dev.address, "--record", str(record))
    try:
        session = device.run_session(dev, out=tmp_path / "session.csv", **SESSION)
        out, err = peer.communicate(timeout=30)
    finally:
        peer.kill()
    assert peer.returncode == 0, err
    assert "peer done (bye): 5001 hand packets sent, 5000 feedback packets received" in out
    s = session.series
    n = len(s["t"])
    assert n == 5000 and session.ended == "time up"
    # wall-clock pace, and the device never held a tick (a read or write that waited would
    # take a tick's 1 ms or the watchdog's 2 s)
    assert session.timing["wall_s"] >= 4.99
    assert session.timing["device_us_median"] < 1000.0
    # the slave follows: before contact within 0.15 rad (measured 0.117 rad peak), its tip on
    # the master tip's path of 0.1 s before within 3 cm (2.2 cm); in contact the arms rest
    # apart by the coupling's static offset Kp^-1 tau_env, to 0.05 rad (0.024 rad)
    e = np.linalg.norm(s["q_m"] - s["q_s"], axis=1)
    contact = np.abs(s["tau_env"]).max(axis=1) > 1e-3
    first = int(np.argmax(contact))
    assert 1800 < first < 2600 and contact[-1000:].all()
    assert e[:first].max() < 0.15 and session.metrics["rms_coordination_error"] < 0.15
    tip_m = np.array([forward_kinematics(PARAMS, q) for q in s["q_m"]])
    tip_s = np.array([forward_kinematics(PARAMS, q) for q in s["q_s"]])
    assert np.linalg.norm(tip_s[100:first] - tip_m[: first - 100], axis=1).max() < 0.03
    offset = s["q_m"] - s["q_s"] - s["tau_env"] / KP
    assert np.linalg.norm(offset[-1000:], axis=1).max() < 0.05
    # what the peer received is what the master sent, and J_m^T (-force) is the logged tau_op
    got = play.read_session(record)
    assert got["k"][0] == -1 and got["seq"].tolist() == list(range(len(got["seq"])))
    rows = got["k"] >= 0
    k = got["k"][rows].astype(int)
    assert len(k) == 5000 and len(set(k.tolist())) == 5000
    np.testing.assert_array_equal(got["f_hand"][rows], s["f_hand"][k])
    np.testing.assert_array_equal(got["x_m"][rows], tip_m[k])
    np.testing.assert_allclose(
        s["tau_op"],
        [jacobian(PARAMS, q).T @ -f for q, f in zip(s["q_m"], s["f_hand"], strict=True)],
        atol=1e-12,
    )
    felt = np.linalg.norm(got["f_hand"][rows][-1000:], axis=1)  # the last second, in contact
    wall = np.linalg.norm(
        [
            tip_force(PARAMS, q, tau)
            for q, tau in zip(s["q_s"][-1000:], s["tau_env"][-1000:], strict=True)
        ],
        axis=1,
    )
    assert felt.min() > 1.0 and abs(felt.mean() / wall.mean() - 1) < 0.25  # 2.97 N vs 2.60 N
    # every sample used is one the peer sent; until the first one that came late (held), the
    # session is the local hand's, bit for bit
    used = s["hand_seq"].astype(int)
    np.testing.assert_array_equal(s["hand"], got["hand"][used])
    late = np.flatnonzero(used != np.arange(n))
    upto = int(late[0]) if late.size else n
    local = device.run_session(
        device.LocalDevice(),
        realtime=1e6,
        scenario="case1.2",
        delay=0.1,
        seconds=max(upto, 1) * 1e-3,
    ).series
    for name in ("q_m", "q_s", "tau_op", "f_hand", "hand"):
        np.testing.assert_array_equal(s[name][:upto], local[name][:upto])
    # recorded and scored like the GUI's session
    summary = json.loads((tmp_path / "session.json").read_text())
    again = play.score(play.read_session(tmp_path / "session.csv"), "case1.2")
    assert summary["ended"] == "time up" and summary["device"] == json.loads(
        json.dumps(session.device)
    )
    # the session read every hand packet the peer sent up to the newest it used, each once,
    # in order (none lost, none stale, no strangers); the peer's answers to the last feedbacks
    # (at least the last one's) came after the session's last read: 5000 of the 5001 read on
    # an idle machine, a few less under load (4993 seen, the peer answering ticks late)
    counts = session.device
    assert counts["stale"] == 0 and counts["strangers"] == 0
    assert counts["received"] == used[-1] + 1 <= 5000
    assert summary["metrics"]["rms_coordination_error"] == pytest.approx(
        again["rms_coordination_error"], rel=1e-12
    )


def test_a_peer_killed_mid_session_ends_it_with_a_named_error_within_the_timeout(tmp_path):
    # 1 s, not 0.5: a peer that a loaded host (load 8 on 2 cores) starved of CPU for 0.5 s
    # went silent before it was killed, which is the feature working but not this test
    TIMEOUT = 1.0
    dev = device.UDPDevice("127.0.0.1:0", timeout_s=TIMEOUT)
    peer = _peer(dev.address)
    killed: list[float] = []

    def kill_after_a_second() -> None:
        peer.stdout.readline()  # "connected to ...": the session starts
        time.sleep(1.0)
        before = time.monotonic()
        peer.kill()
        killed.extend((before, time.monotonic()))

    threading.Thread(target=kill_after_a_second, daemon=True).start()
    try:
        with pytest.raises(device.DevicePeerLost) as lost:
            device.run_session(dev, out=tmp_path / "lost.csv", **SESSION)
        raised = time.monotonic()
    finally:
        peer.kill()
        peer.wait(10)
    err = lost.value
    host, port = dev.peer
    assert f"the device peer {host}:{port} went silent: no new hand packet for" in str(err)
    assert f"(timeout_s = {TIMEOUT:g} s)" in str(err) and err.silence_s > TIMEOUT
    # lost TIMEOUT after the peer's last hand packet: from just before the kill up to 50 ms
    # less (under load the peer's last packet may precede the kill, and the clock read after it
    # come late: 0.493 s of a 0.5 s timeout measured once from just after it), within 0.25 s
    # more from just after
    assert len(killed) == 2, "the session ended before the peer was killed"
    before, after = killed
    assert TIMEOUT - 0.05 <= err.detected_at - before and err.detected_at - after < TIMEOUT + 0.25
    assert raised - after < TIMEOUT + 1.5
    s = err.session.series
    assert 0.3 < s["t"][-1] < 2.5 + TIMEOUT  # killed about 1 s in (wall), lost TIMEOUT later
    assert s["hand_seq"][-1] == -1 and np.all(s["tau_op"][-1] == 0.0)  # the hand let go
    assert np.all(s["hand_seq"][:-1] >= 0)
    summary = json.loads((tmp_path / "lost.json").read_text())
    assert summary["ended"].startswith("device lost: the device peer")
    assert len(play.read_session(tmp_path / "lost.csv")["t"]) == len(s["t"])
