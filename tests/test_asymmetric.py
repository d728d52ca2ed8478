"""End to end: each direction of an asymmetric channel delays by its own profile.

Through :class:`TeleopSystem` the slave must receive the master's packets with the forward
delay and the master the slave's packets with the backward delay, to one tick. The checker
is itself tested on a system whose links are deliberately swapped (the master's packets sent
on the backward link), which it must reject.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from teleop_gym.channel import make_channel
from teleop_gym.control import Controller, Half, make_controller
from teleop_gym.plants.analytic import AnalyticPlant
from teleop_gym.system import TeleopSystem

Q0 = np.array([-0.4, 1.6])
DT = 1e-3


class Tagged(Half):
    """A half whose packets say who sent them and when: ``[side code, tick]``.

    It records what it gets through ``act`` (the newest packet) and ``deliver`` (every
    arrival, called just before ``act``) and applies no torque: only the channel is tested.
    """

    packet_fields = ("side", "tick")
    CODE = {"master": 0.0, "slave": 1.0}

    def reset(self, handshake):
        self.acted = []  # (tick, packet or None)
        self.delivered = []  # (tick, stamp, sender code, payload tick)

    def emit(self, view):
        return np.array([self.CODE[self.side], float(view.tick)])

    def deliver(self, packets):
        k = self._tick + 1  # deliver comes before act in the same tick
        self.delivered.extend((k, p.stamp, p.payload[0], p.payload[1]) for p in packets)

    def act(self, view, packet):
        self._tick = view.tick
        self.acted.append((view.tick, packet))
        return np.zeros(2)

    _tick = -1


def tagged_system(delay, seconds: float, swap: bool = False) -> TeleopSystem:
    ctrl = Controller(Tagged("master"), Tagged("slave"), name="tagged")
    system = TeleopSystem(AnalyticPlant(wall=False), delay, ctrl)
    if swap:  # the deliberate bug: each side's packets travel on the other side's link
        system.forward, system.backward = system.backward, system.forward
    system.reset(np.random.default_rng(0), Q0, Q0)
    for _ in range(int(round(seconds / DT))):
        system.tick()
    return system


def check_each_direction_delays_by_its_own_profile(system: TeleopSystem) -> int:
    """Assert packet ages and senders at both sides; returns the number of ticks checked."""
    channel = system.channel
    checked = 0
    for half, profile, sender, direction in (
        (system.controller.slave, channel.forward.profile, 0.0, "forward"),  # master -> slave
        (system.controller.master, channel.backward.profile, 1.0, "backward"),  # slave -> master
    ):
        for k, packet in half.acted:
            delay = profile(k * DT)  # the delay of a packet received at tick k
            if k * DT - delay < -1e-9:  # nothing can have arrived yet
                assert packet is None, f"{half.side} got a packet at tick {k} before T"
                continue
            assert packet is not None, f"{half.side} got nothing at tick {k}"
            assert packet.payload[0] == sender, f"{half.side} got its own side's packet"
            assert packet.payload[1] == packet.stamp
            age = k - packet.stamp
            # the newest arrived packet: sent at or before k - T/dt, the next one after it
            assert delay / DT - 1e-6 <= age < delay / DT + 1 + 1e-6, (
                f"{half.side} at tick {k}: packet age {age} ticks, the {direction} delay is "
                f"{delay / DT:.3f} ticks"
            )
            checked += 1
        # every arrival reached the hook once, in stamp order, from the other side
        stamps = [stamp for _, stamp, _, _ in half.delivered]
        assert stamps == list(range(len(stamps))) and len(stamps) > 0
        assert all(code == sender and tick == stamp for _, stamp, code, tick in half.delivered)
        # a packet arriving at tick k was sent in (k - 1 - T(k - 1)/dt, k - T(k)/dt]
        for k, stamp, _, _ in half.delivered:
            late = (k - stamp) - profile(k * DT) / DT
            assert -1e-6 <= late < 1 + profile.rate_max + 1e-6, f"{direction} at tick {k}"
    return checked


ASYMMETRIC = {
    "const_0.05/const_0.2": {"forward": 0.05, "backward": 0.2},
    "const_0.2/const_0.05": {"forward": 0.2, "backward": 0.05},
    "case1/const_0.05": {"forward": "case1", "backward": 0.05},
    "const_0.1/case2": {"forward": 0.1, "backward": "case2"},
    "triangle/const_0.3": {
        "forward": {"type": "triangle", "t_min": 0.02, "t_max": 0.4, "rate_max": 0.9},
        "backward": 0.3,
    },
}


@pytest.mark.parametrize("name", list(ASYMMETRIC))
def test_each_direction_delays_by_its_own_profile(name):
    system = tagged_system(ASYMMETRIC[name], 6.0)
    assert not system.channel.symmetric
    assert check_each_direction_delays_by_its_own_profile(system) > 2 * 5000


def test_constant_delays_give_exact_ages():
    system = tagged_system({"forward": 0.05, "backward": 0.2}, 1.0)
    ages_s = {k - p.stamp for k, p in system.controller.slave.acted if p is not None}
    ages_m = {k - p.stamp for k, p in system.controller.master.acted if p is not None}
    assert ages_s == {50} and ages_m == {200}
    first_s = next(k for k, p in system.controller.slave.acted if p is not None)
    first_m = next(k for k, p in system.controller.master.acted if p is not None)
    assert (first_s, first_m) == (50, 200)


@pytest.mark.parametrize("name", ["const_0.05/const_0.2", "case1/const_0.05"])
def test_the_check_catches_links_swapped(name):
    """Master's packets on the backward link (and the slave's on the forward one): caught."""
    system = tagged_system(ASYMMETRIC[name], 3.0, swap=True)
    with pytest.raises(AssertionError):
        check_each_direction_delays_by_its_own_profile(system)


def test_predictive_pd_over_an_asymmetric_channel_sees_each_delay():
    """The reference controller: ages at each side follow that side's incoming direction."""
    channel = make_channel({"forward": "case1", "backward": 0.05})
    ctrl = make_controller("predictive_pd", compensation="auto")
    system = TeleopSystem(AnalyticPlant(wall=False), channel, ctrl)
    assert ctrl.master.compensation == "max"  # auto, asymmetric
    system.reset(np.random.default_rng(0), Q0, Q0)
    for _ in range(4000):
        tick = system.tick()
        k = tick.k
        if tick.packet_s is not None:
            assert 0 <= (k - tick.packet_s.stamp) - channel.forward.delay(k) / DT < 1 + 1e-6
        if tick.packet_m is not None:
            assert k - tick.packet_m.stamp == 50
        np.testing.assert_allclose(ctrl.master.zhat, ctrl.slave.zhat, atol=1e-12, rtol=0)
    # max mode feeds both copies the inputs of t - T* (T* = 0.35 s, on the tick grid)
    assert ctrl.master.last_age == ctrl.slave.last_age == pytest.approx(0.35)
    assert math.isclose(system.handshake.t_max, 0.35)
