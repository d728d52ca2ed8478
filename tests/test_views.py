# The overlays, checked from their pixels: the ghost is the received packet, arrows scale.
"""teleop_gym.views: what a frame shows is what the halves received, drawn to scale."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import teleop_gym  # noqa: F401
from teleop_gym import views
from teleop_gym.arm import forward_kinematics
from teleop_gym.config import TeleopConfig, build_system
from teleop_gym.plants import top_view_extent

pytest.importorskip("matplotlib")

W, H = 960, 540


def _run(scenario: str, backend: str, delay, seconds: float):
    config = TeleopConfig.make(scenario, backend=backend, delay=delay)
    system = build_system(config)
    sc = config.scenario
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    tick = None
    for _ in range(round(seconds / system.dt)):
        tick = system.tick()
    return system, tick


def _ghost_mask(image: np.ndarray) -> np.ndarray:
    r, g, b = (image[:, :, i].astype(int) for i in range(3))
    return (r > 170) & (b > 170) & (g < 150) & (np.abs(r - b) < 45)


@pytest.mark.parametrize("backend", ["numpy", "pybullet"])
def test_the_ghost_is_drawn_from_the_received_packet_not_the_true_state(backend) -> None:
    """Case 1.1 with a 0.5 s delay, mid-motion (t = 8 s): the slave side's ghost sits where
    the newest packet the slave received puts the master, far from where it really is."""
    system, tick = _run("case1.1", backend, 0.5, 8.0)
    plant = system.plant
    overlay = views.overlay_of(system, tick)
    received = np.asarray(tick.packet_s.payload[:2])  # predictive PD packets: [q_d, dq_d, tau]
    np.testing.assert_array_equal(overlay.slave.ghost, received)
    true_q_md = system.controller.master.layer.z_d[:2]  # where the master's q_d really is now
    base = np.asarray(plant.slave_base[:2])
    gap = np.linalg.norm(forward_kinematics(plant.master_params, received)
                         - forward_kinematics(plant.master_params, true_q_md))  # fmt: skip
    assert gap > 0.05, gap  # the delay is visible: more than 5 cm between the two poses

    image = views.render_frame(system, tick, W, H)
    extent = top_view_extent(plant.master_base, plant.slave_base, W, H)
    mask = _ghost_mask(image)
    mask[:, : W // 2] = False  # the slave's half of the view
    assert mask.sum() > 200
    rows, cols = np.nonzero(mask)

    def near(q) -> int:  # ghost pixels within the tip marker's radius of the tip of pose q
        tip = views.world_to_pixel(extent, W, H, base + forward_kinematics(plant.master_params, q))
        return int(np.sum(np.hypot(cols - tip[0], rows - tip[1]) < 6.0))

    at_received, at_true = near(received), near(true_q_md)
    assert at_received > 80, (at_received, at_true)  # the tip marker is where the packet says
    assert at_true < at_received / 4, (at_received, at_true)
    plain = plant.render_rgb(W, H)
    assert not _ghost_mask(plain).any()  # the plain view has no ghost
    np.testing.assert_array_equal(views.render_frame(system, tick, W, H, overlays=False), plain)
    system.close()


def _arrow_length_px(image: np.ndarray, tip_px, direction) -> float:
    r, g, b = (image[:, :, i].astype(int) for i in range(3))
    red = (r > 190) & (g < 90) & (b < 90)
    rows, cols = np.nonzero(red)
    rel = np.stack([cols - tip_px[0], rows - tip_px[1]], axis=1)
    d = np.array([direction[0], -direction[1]])  # image rows grow downwards
    along = rel @ d
    near = (np.abs(rel @ np.array([-d[1], d[0]])) < 8) & (along > -4)
    return float(along[near].max())


def test_the_contact_force_arrow_scales_with_the_force() -> None:
    """Case 1.2 in the push phase: the red arrow at the slave tip is FORCE_SCALE m per N of the
    wall's force long, and twice as long at twice the scale."""
    system, tick = _run("case1.2", "numpy", None, 9.0)
    plant = system.plant
    overlay = views.overlay_of(system, tick)
    force = overlay.slave.force
    np.testing.assert_array_equal(force, plant.contact_force()[:2])
    magnitude = float(np.linalg.norm(force))
    assert magnitude > 1.0
    extent = top_view_extent(plant.master_base, plant.slave_base, W, H)
    px_per_m = W / (extent[1] - extent[0])
    tip_px = views.world_to_pixel(extent, W, H, overlay.slave.tip)
    lengths = []
    for scale in (views.FORCE_SCALE, 2 * views.FORCE_SCALE):
        image = views.render_frame(system, tick, W, H, force_scale=scale)
        measured = _arrow_length_px(image, tip_px, force / magnitude)
        expected = scale * magnitude * px_per_m
        assert abs(measured - expected) < 0.15 * expected + 3, (measured, expected)
        lengths.append(measured)
    assert 1.7 < lengths[1] / lengths[0] < 2.3
    system.close()


def test_overlay_text_fields_and_gui_items() -> None:
    system, tick = _run("case1.1", "numpy", {"forward": 0.2, "backward": 0.1}, 0.5)
    overlay = views.overlay_of(system, tick)
    assert overlay.slave.delay == pytest.approx(0.2) and overlay.master.delay == pytest.approx(0.1)
    assert overlay.t == pytest.approx(0.5)  # the state shown: after the last tick
    assert overlay.slave.packet_age == pytest.approx(0.2 + system.dt)
    assert overlay.slave.sent == 500 and overlay.slave.lost == 0
    assert overlay.phase and overlay.controller == "predictive_pd"
    lines, texts = views.gui_items(overlay, z=0.15)  # free motion: the reflected force only
    assert len(lines) == 1 and lines[0][2] == views.REFLECTED_RGB
    assert all(len(p) == 3 and p[2] == 0.15 for line in lines for p in line[:2])
    assert any(t[0].startswith("SLAVE: delay 0.20 s") for t in texts)
    assert any(t[0].startswith("MASTER: delay 0.10 s") for t in texts)


def test_env_renders_overlays_unless_switched_off() -> None:
    kwargs = {"scenario": "case1.1", "backend": "numpy", "render_mode": "rgb_array",
              "delay": 0.3, "duration": 2.0}  # fmt: skip
    with_overlays = gym.make("PredPDTeleop-v0", **kwargs)
    without = gym.make("PredPDTeleop-v0", render_overlays=False, **kwargs)
    for env in (with_overlays, without):
        env.reset(seed=0)
        for _ in range(50):
            env.step(np.zeros(2))
    assert _ghost_mask(with_overlays.render()).sum() > 200
    assert not _ghost_mask(without.render()).any()
    with pytest.raises(ValueError, match="render_overlays"):
        gym.make("PredPDTeleop-v0", render_overlays="yes", **kwargs)
    with_overlays.close()
    without.close()


def test_a_plant_without_a_top_view_is_refused_with_a_reason() -> None:
    system, tick = _run("case1.1", "numpy", 0.1, 0.01)
    del system.plant.master_params
    with pytest.raises(ValueError, match="overlays need the plant's master_params"):
        views.overlay_of(system, tick)


def test_losses_shown_include_the_channel_faults() -> None:
    """An outage drops packets in the fault wrapper, not in the link: the overlay counts them."""
    config = TeleopConfig.make(
        "case1.1",
        backend="numpy",
        delay=0.1,
        faults=[{"type": "outage", "t_start": 0.1, "duration": 0.2}],
    )
    system = build_system(config)  # fmt: skip
    sc = config.scenario
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    for _ in range(500):
        tick = system.tick()
    overlay = views.overlay_of(system, tick)
    assert overlay.slave.lost == system.forward.n_lost > 100
    assert overlay.master.lost == system.backward.n_lost > 100


def test_without_matplotlib_the_env_renders_plain_frames(monkeypatch) -> None:
    env = gym.make("PredPDTeleop-v0", backend="pybullet", render_mode="rgb_array", duration=1.0)
    env.reset(seed=0)
    env.step(np.zeros(2))
    monkeypatch.setattr(views, "can_draw", lambda: False)
    with pytest.warns(UserWarning, match="render_overlays needs matplotlib"):
        frame = env.render()
    np.testing.assert_array_equal(frame, env.unwrapped.system.plant.render_rgb())
    env.close()
