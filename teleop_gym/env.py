# The Gymnasium environment: composes plant, channel, controller and operator; one agent step.
"""``PredPDTeleop-v0``: delayed bilateral teleoperation of two planar 2-link arms."""

from __future__ import annotations

import copy
import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from . import metrics
from .arm import JOINT_LIMITS, ArmParams, forward_kinematics
from .channel import make_channel
from .control import (
    OBS_BOUND,
    Controller,
    Gains,
    bounded_observation,
    make_controller,
    side_observation,
)
from .faults import make_faults
from .scenarios import Scenario, get_scenario
from .system import BACKENDS, TeleopSystem, make_plant

__all__ = ["ROLES", "PredPDTeleopEnv"]

ROLES = ("residual", "operator", "controller")
SIDES = ("master", "slave")
CONTROL_DT = 1e-3  # s, the control tick
MAX_DELAY_BOUND = 60.0  # s, largest declared T*: the halves keep T* / 1 ms ticks of history
DEFAULT_WEIGHTS = {
    "coordination": 1.0,
    "force": 0.5,
    "task": 1.0,
    "action": 0.01,
    "delay_free": 0.0,
}


class PredPDTeleopEnv(gym.Env, EzPickle):
    """Delayed bilateral teleoperation with the predictive PD controller of the paper.

    ## Description
    Two identical planar, horizontal 2-link arms (master, slave) simulated in PyBullet at
    1 kHz, a rubber-covered wall on the slave side, and a delay channel between the two
    controller halves (DESIGN.md section 1). A scripted human operator drives the master
    (except in the ``operator`` role). The reference controller is the paper's predictive
    PD with adaptive impedance control; ``"pd"``, ``"wave"`` and ``"delay_free"`` are the
    baselines. Each agent step runs ``agent_dt / 1 ms`` control ticks.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``, scaled per joint:

    | role | action means | scale (default) | unit |
    |---|---|---|---|
    | `residual` | torque added to the chosen side's controller output | `max_residual` (1.0, 0.5) | N m |
    | `operator` | the operator's torque `tau_op` on the master | `max_tau_op` (5.0, 2.5) | N m |
    | `controller` | the chosen side's whole joint torque (replaces its half) | `max_torque` (10, 5) | N m |

    ## Observation Space
    A flat ``Box(-1e4, 1e4, (n,), float32)``; :attr:`obs_layout` names every entry.
    ``residual`` / ``controller`` (the chosen side's view only): ``q (2), dq (2), tau_ext (2)``
    (measured ``tau_op`` at the master, ``tau_env`` at the slave), the newest received packet
    (its payload, layout of the controller's ``packet_fields``), its age (s), and the side's
    controller state (``state_fields``: desired trajectory, predictions, parameter estimates).
    ``operator``: master ``q, dq``, the newest slave packet as shown at the master and its
    age, the task target (2; reach: slave tip ``(x, y)`` m; press: ``(force N, 0)``) and the
    master tip position (2, m).

    ## Rewards
    ``reward = sum(info["reward_terms"].values())``, each term averaged over the ticks of
    the step: ``coordination = -w |q_m - q_s|`` (rad), ``force = -w |tau_op - tau_env|``
    while in contact (N m), ``task`` (operator role: ``-w |x_tip - target|`` in m for
    reach, ``-w |F - target| / target`` for press), ``action = -w |a|^2``, and
    ``delay_free = -w (|q_m - q_m^free|^2 + |q_s - q_s^free|^2)^(1/2)`` (rad, objective 4).
    The last is off by default: with a weight > 0 the env runs a twin of the system at
    ``T = 0`` with the same controller, operator and seed (twice the cost per step); only
    the reward sees the twin. Weights: ``reward_weights`` (defaults ``{"coordination": 1,
    "force": 0.5, "task": 1, "action": 0.01, "delay_free": 0}``).

    ## Starting State
    Both arms at the scenario's ``q0`` at rest; all halves, channel and operator reset from
    ``reset(seed=...)``. ``reset(options={"target": ...})`` sets the task target.

    ## Episode End
    Truncation at the scenario's duration (also ``max_episode_steps`` at registration).
    Termination when the state is non-finite or ``|X| >= stability_bound`` (eq 31), with
    ``info["termination_reason"]``; the observation is then the last finite one.

    ## Arguments
    | name | type | default | meaning |
    |---|---|---|---|
    | `scenario` | str or Scenario | `"case1.1"` | one of `SCENARIOS` (paper cases, `reach`, `press`) |
    | `delay` | spec | scenario's (`"case1"`) | anything `teleop_gym.channel.make_channel` takes, s |
    | `controller` | str, Controller or callable | `"predictive_pd"` | `predictive_pd`, `pd`, `wave`, `delay_free`, a Controller, or a factory returning one |
    | `role` | str | `"residual"` | `residual`, `operator`, `controller` |
    | `side` | str | `"slave"` | side the agent acts on (residual, controller roles) |
    | `gains` | dict or Gains | eq (40) | overrides of the controller gains |
    | `theta_hat` | 3 floats or dict | nominal theta | the controllers' initial parameter estimate, kg m^2 |
    | `compensation` | str | `"auto"` | predictive PD delay compensation: `auto` (`measured` on a symmetric channel without loss or jitter, else `max`), `measured` or `max` |
    | `master_params`, `slave_params` | ArmParams or dict | URDF arm | the true plants |
    | `wall` | bool or None | scenario's | whether the wall exists |
    | `wall_distance` | float | scenario's (0.45) | wall face from the slave base, m |
    | `wall_stiffness`, `wall_damping` | float | 5000, 50 | contact stiffness N/m, damping N s/m |
    | `backend` | str | `"pybullet"` | `pybullet` or `numpy` (the analytic twin) |
    | `agent_dt` | float | 0.01 | agent step, s, a multiple of the 1 ms tick |
    | `duration` | float or None | scenario's | episode length, s |
    | `max_residual`, `max_tau_op`, `max_torque` | 2 floats | see above | action scales, N m |
    | `reward_weights` | dict | see Rewards | |
    | `operator_noise` | float | 0.0 | std of the scripted operator's torque noise, N m |
    | `stability_bound` | float | 100 | `|X|` bound for termination |
    | `faults` | list of dicts or Faults | None | `teleop_gym.faults.make_faults` spec: delay spikes, outages, loss bursts, sensor noise, plant mismatch |
    | `render_mode` | str or None | None | `rgb_array` (headless) or `human` (PyBullet GUI, needs a display) |

    ## Version History
    * v0: initial release.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 30}

    def __init__(
        self,
        scenario: str | Scenario = "case1.1",
        delay: Any = None,
        controller: Any = "predictive_pd",
        role: str = "residual",
        side: str = "slave",
        gains: Any = None,
        theta_hat: Any = None,
        compensation: str = "auto",
        master_params: Any = None,
        slave_params: Any = None,
        wall: bool | None = None,
        wall_distance: float | None = None,
        wall_stiffness: float = 5000.0,
        wall_damping: float = 50.0,
        backend: str = "pybullet",
        agent_dt: float = 0.01,
        duration: float | None = None,
        max_residual=(1.0, 0.5),
        max_tau_op=(5.0, 2.5),
        max_torque=(10.0, 5.0),
        reward_weights: dict | None = None,
        operator_noise: float = 0.0,
        stability_bound: float = metrics.STABILITY_BOUND,
        render_mode: str | None = None,
        faults: Any = None,
    ) -> None:
        EzPickle.__init__(**_locals_for_pickle(locals()))
        self.scenario = get_scenario(scenario)
        if role not in ROLES:
            raise ValueError(f"role must be one of {ROLES}, got {role!r}")
        if side not in SIDES:
            raise ValueError(f"side must be one of {SIDES}, got {side!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, "
                f"got {render_mode!r}"
            )
        self.role, self.side, self.backend, self.render_mode = role, side, backend, render_mode
        self.n_sub = _ticks_per_step(agent_dt)
        self.agent_dt = self.n_sub * CONTROL_DT
        self.duration = (
            self.scenario.duration if duration is None else _positive("duration", duration)
        )
        self.n_steps = int(math.ceil(self.duration / self.agent_dt - 1e-9))
        self.delay_spec = self.scenario.delay if delay is None else delay
        t_max = make_channel(copy.deepcopy(self.delay_spec)).t_max  # a bad spec fails at make
        if t_max > MAX_DELAY_BOUND:
            raise ValueError(
                f"delay bound T* must be <= {MAX_DELAY_BOUND} s (each half keeps T* / 1 ms "
                f"ticks of history), actual value: {t_max!r}"
            )
        self.faults = make_faults(faults)
        self.gains = _gains(gains)
        self.theta_hat = theta_hat
        self.compensation = compensation
        self.controller_spec = controller
        self.master_params = _params("master_params", master_params)
        self.slave_params = _params("slave_params", slave_params)
        if wall is not None and not isinstance(wall, (bool, np.bool_)):
            raise ValueError(f"wall must be True, False or None, got {wall!r}")
        self.wall = self.scenario.contact if wall is None else bool(wall)
        self.wall_distance = (
            self.scenario.wall_x
            if wall_distance is None
            else _finite("wall_distance", wall_distance)
        )
        self.wall_stiffness = _positive("wall_stiffness", wall_stiffness)
        self.wall_damping = _nonnegative("wall_damping", wall_damping)
        self.scales = {
            "residual": _scale("max_residual", max_residual),
            "operator": _scale("max_tau_op", max_tau_op),
            "controller": _scale("max_torque", max_torque),
        }[role]
        self.weights = dict(DEFAULT_WEIGHTS)
        if reward_weights is not None:
            if not isinstance(reward_weights, Mapping):
                raise ValueError(f"reward_weights must be a dict or None, got {reward_weights!r}")
            unknown = sorted(set(reward_weights) - set(DEFAULT_WEIGHTS))
            if unknown:
                raise ValueError(
                    f"unknown reward weight(s) {unknown}, expected some of {list(DEFAULT_WEIGHTS)}"
                )
            for key, value in reward_weights.items():
                self.weights[key] = _nonnegative(f"reward_weights[{key!r}]", value)
        if self.weights["delay_free"] > 0 and role == "operator":
            raise ValueError(
                "reward_weights['delay_free'] needs the scripted operator (the twin runs the "
                "same operator at T = 0); it is not available in the 'operator' role"
            )
        self.operator_noise = _nonnegative("operator_noise", operator_noise)
        self.stability_bound = _positive("stability_bound", stability_bound)
        self.target = self.scenario.target

        self.system = self._build_system()
        # the delay-free twin (objective 4): same controller, operator and seed at T = 0;
        # only the reward sees it, never the observation
        self.twin = self._build_system(delay=0.0) if self.weights["delay_free"] > 0 else None
        self._controller_layout()
        n = len(self.obs_layout)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._last_obs = np.zeros(n, dtype=np.float32)
        self._ready = False
        self._lemma2: dict | None = None  # Lemma 2 at the channel's declared bounds, at reset

    # ------------------------------------------------------------------------ building

    def _build_system(self, delay: Any = None) -> TeleopSystem:
        # Copies: one spec object (Channel, Controller) may serve several envs, e.g. a vector env.
        channel = make_channel(copy.deepcopy(self.delay_spec if delay is None else delay))
        rate = max(channel.forward.profile.rate_max, channel.backward.profile.rate_max)
        spec = self.controller_spec
        if isinstance(spec, Controller):
            spec = copy.deepcopy(spec)
        elif callable(spec) and not isinstance(spec, str):
            spec = spec()
            if not isinstance(spec, Controller):
                raise ValueError(f"controller factory must return a Controller, got {spec!r}")
        ctrl = make_controller(
            spec,
            gains=self.gains,
            theta_hat=self.theta_hat,
            compensation=self.compensation,
            rate_max=rate,
        )
        plant_kwargs = self.faults.plant_kwargs(
            dict(
                master_params=self.master_params,
                slave_params=self.slave_params,
                wall=self.wall,
                wall_distance=self.wall_distance,
                wall_stiffness=self.wall_stiffness,
                wall_damping=self.wall_damping,
            )
        )
        if self.render_mode == "human" and self.backend == "pybullet":
            plant_kwargs["gui"] = True
        plant = make_plant(self.backend, **plant_kwargs)
        return TeleopSystem(plant, channel, ctrl, operator=None, faults=self.faults)

    def _controller_layout(self) -> None:
        ctrl = self.system.controller
        if self.role == "operator":
            half = ctrl.master
            self.obs_layout = (
                ["q_m1", "q_m2", "dq_m1", "dq_m2"]
                + [f"rx_{f}" for f in half.packet_fields]
                + ["rx_age", "target1", "target2", "x_m1", "x_m2"]
            )
        else:
            half = ctrl.half(self.side)
            self.obs_layout = (
                ["q1", "q2", "dq1", "dq2", "tau_ext1", "tau_ext2"]
                + [f"rx_{f}" for f in half.packet_fields]
                + ["rx_age"]
                + list(half.state_fields)
            )

    def _make_operator(self):
        params = self.master_params if self.master_params is not None else ArmParams()
        return self.scenario.make_operator(
            params, target=self.target, noise_std=self.operator_noise
        )

    # ------------------------------------------------------------------------ gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = sorted(set(options) - {"target"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}, expected some of ['target']")
        sc = self.scenario
        if "target" in options:
            self.target = self._check_target(options["target"])
        elif sc.target_sampler is not None:
            self.target = sc.sample_target(self.np_random)
        operator = self._make_operator()
        self.system.operator = operator
        system_rng = self.np_random.spawn(1)[0]
        if self.twin is not None:
            self.twin.operator = self._make_operator()
            self.twin.reset(copy.deepcopy(system_rng), sc.q0_master, sc.q0_slave)
        self.system.reset(system_rng, sc.q0_master, sc.q0_slave)
        if self._lemma2 is None:  # one cvxpy solve per process and bounds (cached)
            from .stability import channel_certificate

            gains = getattr(self.system.controller.master, "gains", None)
            self._lemma2 = channel_certificate(self.system.channel, gains)
        self._sum_coord_sq = 0.0
        self._n_ticks = 0
        self._stop_ticks = [0, 0]  # ticks with a joint of the master / slave on a stop
        self._ready = True
        obs = self._observe(None)
        return obs, self._info(None, {}, None)

    def step(self, action):
        if not self._ready:
            raise RuntimeError("call reset() before step(), and again after an episode ends")
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"action must be 2 numbers in [-1, 1], got {action!r}") from None
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got shape {a.shape}: {action!r}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {action!r}")
        if np.any(np.abs(a) > 1.0 + 1e-6):
            raise ValueError(f"action must lie in [-1, 1], got {action!r}")
        torque = a * self.scales
        tick_fn = self._tick_fn(self.system)
        sums = [0.0, 0.0, 0.0, 0.0]  # coordination (rad), force (N m), task, delay-free (rad)
        reason = None
        n = 0
        for _ in range(self.n_sub):
            tick = tick_fn(torque)
            if self.twin is not None:
                free = self.twin.tick()
                sums[3] += math.sqrt(
                    float(np.sum((tick.q_s - free.q_s) ** 2 + (tick.q_m - free.q_m) ** 2))
                )
            n += 1
            reason = self._accumulate(tick, sums)
            if reason is not None:
                break
        if reason is None:
            reason = self._check_state(tick.t + CONTROL_DT)
        w = self.weights
        terms = {
            "coordination": -w["coordination"] * sums[0] / n,
            "force": -w["force"] * sums[1] / n,
            "task": -w["task"] * sums[2] / n,
            "delay_free": -w["delay_free"] * sums[3] / n,
            "action": -w["action"] * float(a @ a),
        }
        reward = float(sum(terms.values()))
        terminated = reason is not None
        truncated = not terminated and self.system.k >= self.n_steps * self.n_sub
        if terminated or truncated:
            self._ready = False
        obs = self._observe(tick) if not terminated else self._last_obs.copy()
        return obs, reward, terminated, truncated, self._info(tick, terms, reason)

    def _tick_fn(self, system: TeleopSystem):
        """The system call for this role: the agent's torque goes where the role says."""
        keyword = {
            ("operator", "master"): "tau_op",
            ("operator", "slave"): "tau_op",
            ("residual", "master"): "residual_master",
            ("residual", "slave"): "residual_slave",
            ("controller", "master"): "tau_master",
            ("controller", "slave"): "tau_slave",
        }[self.role, self.side]
        return lambda torque: system.tick(**{keyword: torque})

    def _accumulate(self, tick, sums: list) -> str | None:
        """Add this tick's reward terms; a reason string when the state is unstable."""
        qm1, qm2 = tick.q_m.tolist()
        qs1, qs2 = tick.q_s.tolist()
        vm1, vm2 = tick.dq_m.tolist()
        vs1, vs2 = tick.dq_s.tolist()
        e1, e2 = qm1 - qs1, qm2 - qs2
        e_sq = e1 * e1 + e2 * e2
        norm_sq = e_sq + vm1 * vm1 + vm2 * vm2 + vs1 * vs1 + vs2 * vs2  # |X|^2, eq (31)
        if not math.isfinite(norm_sq):
            return f"unstable: non-finite state at t = {tick.t:.3f} s"
        if norm_sq >= self.stability_bound**2:
            return (
                f"unstable: |X| = {math.sqrt(norm_sq):.3g} >= {self.stability_bound} "
                f"at t = {tick.t:.3f} s"
            )
        (lo1, hi1), (lo2, hi2) = _STOP_BANDS
        if not (lo1 < qm1 < hi1 and lo2 < qm2 < hi2):
            self._stop_ticks[0] += 1
        if not (lo1 < qs1 < hi1 and lo2 < qs2 < hi2):
            self._stop_ticks[1] += 1
        coord = math.sqrt(e_sq)
        self._sum_coord_sq += e_sq
        self._n_ticks += 1
        sums[0] += coord
        if self.wall:
            f1, f2 = tick.tau_env.tolist()
            if max(abs(f1), abs(f2)) > metrics.CONTACT_THRESHOLD:
                o1, o2 = tick.tau_op.tolist()
                sums[1] += math.hypot(o1 - f1, o2 - f2)
        if self.role == "operator" and self.target is not None:
            sums[2] += self._task_error(tick)
        return None

    def _check_target(self, target):
        """A reach target is a tip position (m) the slave can reach; a press target a force (N)."""
        name = self.scenario.name
        if name == "press":
            if not (isinstance(target, (int, float, np.number)) and 0 < float(target) < 1e3):
                raise ValueError(f"press target must be a force in (0, 1000) N, got {target!r}")
            return float(target)
        if name == "reach":
            try:
                x = np.asarray(target, dtype=float)
            except (TypeError, ValueError):
                x = np.full(0, np.nan)
            params = self.slave_params or ArmParams()
            reach = (abs(params.l1 - params.l2), params.l1 + params.l2)
            if x.shape != (2,) or not np.all(np.isfinite(x)):
                raise ValueError(f"reach target must be a tip position (x, y) in m, got {target!r}")
            if not reach[0] < float(np.linalg.norm(x)) < reach[1]:
                raise ValueError(
                    f"reach target {target!r} is out of the arm's reach: its distance from the "
                    f"base must lie in ({reach[0]:.3g}, {reach[1]:.3g}) m"
                )
            return x
        raise ValueError(
            f"scenario {name!r} has no target; reset option 'target' is for reach/press"
        )

    def _task_error(self, tick) -> float:
        if self.scenario.name == "press":
            force = float(np.linalg.norm(self.system.plant.contact_force()))
            return abs(force - float(self.target)) / float(self.target)
        x = forward_kinematics(self.slave_params or ArmParams(), tick.q_s)
        return float(np.linalg.norm(x - np.asarray(self.target, dtype=float)))

    def _check_state(self, t: float) -> str | None:
        """The plant state after the step's last tick must be finite and within the bound."""
        (q_m, dq_m, q_s, dq_s, _), _ = self.system.sense()  # read once, reused by _observe
        x = np.concatenate([dq_m, dq_s, q_m - q_s])
        if not np.all(np.isfinite(x)):
            return f"unstable: non-finite state at t = {t:.3f} s"
        norm = float(np.linalg.norm(x))
        if norm >= self.stability_bound:
            return f"unstable: |X| = {norm:.3g} >= {self.stability_bound} at t = {t:.3f} s"
        return None

    # ------------------------------------------------------------------------ views

    def _observe(self, tick) -> np.ndarray:
        """The agent's view at the start of the next tick: measured signals only (with sensor
        faults, what the halves will measure), the newest packet, the half's own state."""
        system = self.system
        ctrl = system.controller
        true, measured = system.sense()
        if measured is not None:
            true = tuple(measured[k] for k in ("q_m", "dq_m", "q_s", "dq_s", "tau_env"))
        q_m, dq_m, q_s, dq_s, tau_env = true
        if self.role == "operator":
            half = ctrl.master
            packet = None if tick is None else tick.packet_m
            target = self._target_vector()
            x_m = forward_kinematics(self.master_params or ArmParams(), q_m)
            parts = [q_m, dq_m, *self._packet_part(half, packet, system), target, x_m]
            obs = np.concatenate(parts)
            obs = bounded_observation(obs)
        elif self.side == "master":
            # tau_op of the next tick does not exist yet: the one measured in the last tick
            tau_op = np.zeros(2) if tick is None else tick.view_m.tau_ext
            packet = None if tick is None else tick.packet_m
            obs = side_observation(q_m, dq_m, tau_op, packet, system.t, ctrl.master)
        else:
            packet = None if tick is None else tick.packet_s
            obs = side_observation(q_s, dq_s, tau_env, packet, system.t, ctrl.slave)
        self._last_obs = obs
        return obs

    def _packet_part(self, half, packet, system):
        if packet is None:
            return np.zeros(half.packet_size), np.array([-1.0])  # age -1: nothing received yet
        return np.asarray(packet.payload, dtype=float), np.array([system.t - packet.time])

    def _target_vector(self) -> np.ndarray:
        if self.target is None:
            return np.zeros(2)
        target = np.atleast_1d(np.asarray(self.target, dtype=float))
        return np.concatenate([target, np.zeros(2 - target.size)])[:2]

    def _info(self, tick, terms, reason) -> dict:
        system = self.system
        k = system.k
        info: dict[str, Any] = {
            "t": system.t,
            "phase": system.operator.phase(system.t) if system.operator is not None else "",
            "reward_terms": dict(terms),
            "delay_forward": system.channel.forward.delay(k),
            "delay_backward": system.channel.backward.delay(k),
            "rms_coordination_error": math.sqrt(self._sum_coord_sq / self._n_ticks)
            if self._n_ticks
            else 0.0,
            # whether the declared delay bounds (T*, T+) lie where Lemma 2 certifies predictive
            # PD's prediction error (None: the solvers failed; "lemma2" holds the reason)
            "lemma2_certified": self._lemma2["certified"] if self._lemma2 else None,
            # time (s) with a joint within metrics.STOP_TOLERANCE of a stop (or past it)
            "time_on_stop": {
                "master": self._stop_ticks[0] * CONTROL_DT,
                "slave": self._stop_ticks[1] * CONTROL_DT,
            },
        }
        if tick is not None:
            info["coordination_error"] = float(np.linalg.norm(tick.q_m - tick.q_s))
            info["tau_m_ref"] = tick.tau_m_ref.copy()
            info["tau_s_ref"] = tick.tau_s_ref.copy()
            info["tau_op"] = tick.tau_op.copy()
            info["tau_env"] = tick.tau_env.copy()
            info["packet_age_master"] = (
                system.t - tick.packet_m.time if tick.packet_m is not None else -1.0
            )
            info["packet_age_slave"] = (
                system.t - tick.packet_s.time if tick.packet_s is not None else -1.0
            )
        if tick is None and self._lemma2 is not None:
            info["lemma2"] = dict(self._lemma2)  # at reset: bounds, gamma and the reason
        if system.faults:
            info["fault_counts"] = system.faults.counts()
        if reason is not None:
            info["termination_reason"] = reason
        return info

    # ------------------------------------------------------------------------ render, close

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        plant = self.system.plant
        if self.backend == "pybullet":
            if self.render_mode == "human":
                return None  # the PyBullet GUI window shows the world live
            targets = None
            if self.target is not None and self.scenario.name == "reach":
                targets = [plant.slave_base + np.append(np.asarray(self.target, float), 0.0)]
            return plant.render_rgb(targets=targets)
        return _render_numpy(self.system, self.target if self.scenario.name == "reach" else None)

    def close(self) -> None:
        for name in ("system", "twin"):
            if getattr(self, name, None) is not None:
                getattr(self, name).close()
                setattr(self, name, None)
        super().close()


# ---------------------------------------------------------------------------- helpers

# joint angles strictly inside these bands are off the stops (metrics.time_on_stop's rule)
_STOP_BANDS = tuple(
    (lo + metrics.STOP_TOLERANCE, hi - metrics.STOP_TOLERANCE) for lo, hi in JOINT_LIMITS
)


def _locals_for_pickle(values: dict) -> dict:
    values = dict(values)
    values.pop("__class__", None)
    return values


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _ticks_per_step(agent_dt: float) -> int:
    if not (_is_number(agent_dt) and math.isfinite(agent_dt) and agent_dt > 0):
        raise ValueError(f"agent_dt must be a positive number of seconds, got {agent_dt!r}")
    n = round(agent_dt / CONTROL_DT)
    if n < 1 or abs(n * CONTROL_DT - agent_dt) > 1e-9:
        raise ValueError(
            f"agent_dt must be a multiple of the {CONTROL_DT} s control tick, got {agent_dt!r}"
        )
    return int(n)


def _finite(name: str, value) -> float:
    if not (_is_number(value) and math.isfinite(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return float(value)


def _positive(name: str, value) -> float:
    value = _finite(name, value)
    if value <= 0:
        raise ValueError(f"{name} must be > 0, got {value!r}")
    return value


def _nonnegative(name: str, value) -> float:
    value = _finite(name, value)
    if value < 0:
        raise ValueError(f"{name} must be >= 0, got {value!r}")
    return value


def _scale(name: str, value) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be 2 positive torques (N m), got {value!r}")
    return arr


def _gains(gains) -> Gains:
    if gains is None:
        return Gains()
    if isinstance(gains, Gains):
        return gains
    if isinstance(gains, dict):
        fields = {f.name for f in dataclasses.fields(Gains)}
        unknown = sorted(set(gains) - fields)
        if unknown:
            raise ValueError(f"unknown gain(s) {unknown}, expected some of {sorted(fields)}")
        return Gains(**gains)
    raise ValueError(f"gains must be a Gains, a dict or None, got {gains!r}")


def _params(name: str, value) -> ArmParams | None:
    if value is None or isinstance(value, ArmParams):
        return value
    if isinstance(value, dict):
        fields = {f.name for f in dataclasses.fields(ArmParams)}
        unknown = sorted(set(value) - fields)
        if unknown:
            raise ValueError(
                f"unknown {name} field(s) {unknown}, expected some of {sorted(fields)}"
            )
        return ArmParams(**value)
    raise ValueError(f"{name} must be an ArmParams, a dict of its fields or None, got {value!r}")


def _render_numpy(system: TeleopSystem, target) -> np.ndarray:
    """Top view of both arms and the wall drawn with matplotlib (numpy backend)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    plant = system.plant
    fig = Figure(figsize=(6.4, 3.6), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    q_m, _, q_s, _ = plant.state()
    for q, params, base, colour in (
        (q_m, plant.master_params, -1.0, "tab:blue"),
        (q_s, plant.slave_params, 1.0, "tab:orange"),
    ):
        elbow = np.array([params.l1 * math.cos(q[0]), params.l1 * math.sin(q[0])])
        tip = forward_kinematics(params, q)
        pts = np.array([[0.0, 0.0], elbow, tip]) + [base, 0.0]
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=colour, lw=3)
    if plant.wall_enabled:
        x = 1.0 + plant.wall_distance
        ax.fill_between([x, x + 0.04], -0.4, 0.4, color="0.2")
    if target is not None:
        ax.plot(1.0 + target[0], target[1], "r*", ms=12)
    ax.set_xlim(-1.7, 1.7)
    ax.set_ylim(-0.7, 0.7)
    ax.set_aspect("equal")
    ax.set_title(f"t = {system.t:.2f} s (master left, slave right)")
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
