# The Gymnasium environment: composes plant, channel, controller and operator; one agent step.
"""``PredPDTeleop-v0``: delayed bilateral teleoperation of two planar 2-link arms."""

from __future__ import annotations

import copy
import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import EzPickle

from . import checks, defaults, metrics, terms, views
from .arm import ArmParams, forward_kinematics
from .batch import _kernel
from .config import MAX_DELAY_BOUND, TeleopConfig, build_system, delay_free_twin
from .control import OBS_BOUND, bounded_observation, side_observation
from .scenarios import Scenario
from .system import OPERATOR_SPACES, ROLE_KINDS, Role, Unstable
from .tasks import TASKS

__all__ = ["MAX_DELAY_BOUND", "ROLES", "PredPDTeleopEnv"]

ROLES = ROLE_KINDS
SIDES = ("master", "slave")
CONTROL_DT = defaults.DT  # s, the control tick
DEFAULT_WEIGHTS = {
    "coordination": 1.0,
    "force": 0.5,
    "task": 1.0,
    "action": 0.01,
    "delay_free": 0.0,
    "approach": 0.0,
}


class PredPDTeleopEnv(gym.Env, EzPickle):
    """Delayed bilateral teleoperation with the predictive PD controller of the paper.

    ## Description
    Two identical planar, horizontal 2-link arms (master, slave) simulated in PyBullet at
    1 kHz, a rubber-covered wall on the slave side, and a delay channel between the two
    controller halves (docs/design.md section 1). A scripted human operator drives the master
    (except in the ``operator`` role). The reference controller is the paper's predictive
    PD with adaptive impedance control; ``"pd"``, ``"wave"`` and ``"delay_free"`` are the
    baselines. Each agent step runs ``agent_dt / 1 ms`` control ticks.

    ## Action Space
    ``Box(-1, 1, (2,), float32)``, scaled per joint:

    | role | action means | scale (default) | unit |
    |---|---|---|---|
    | `residual` | torque added to the chosen side's controller output | `max_residual` (1.0, 0.5) | N m |
    | `operator` | the operator's torque `tau_op` on the master | `max_tau_op` (5.0, 2.5) | N m |
    | `operator`, `operator_space="task"` | the operator's hand force `F` on the master tip (base frame), `tau_op = J_m(q_m)^T F` at every tick | `max_force_op` (5.0, 5.0) | N |
    | `controller` | the chosen side's whole joint torque (replaces its half) | `max_torque` (10, 5) | N m |

    ## Observation Space
    A flat ``Box(-1e4, 1e4, (n,), float32)``; :attr:`obs_layout` names every entry.
    ``residual`` / ``controller`` (the chosen side's view only): ``q (2), dq (2), tau_ext (2)``
    (measured ``tau_op`` at the master, ``tau_env`` at the slave), the newest received packet
    (its payload, layout of the controller's ``packet_fields``), its age (s), and the side's
    controller state (``state_fields``: desired trajectory, predictions, parameter estimates).
    ``operator``: master ``q, dq``, the newest slave packet as shown at the master and its
    age, the task target (2; reach: slave tip ``(x, y)`` m; press: ``(force N, 0)``) and the
    master tip position (2, m); with ``operator_space="task"``, where the slave's packet
    carries ``q_d`` and ``tau_ext`` (predictive PD), also ``rx_force`` (2, N): the slave tip's
    push on the environment as its newest packet reports it, ``arm.tip_force(master,
    rx_q_d, rx_tau_ext)``, in the units of the press target.

    ## Rewards
    ``reward = sum(info["reward_terms"].values())``, each term averaged over the ticks of
    the step: ``coordination = -w |q_m - q_s|`` (rad), ``force = -w |tau_op - tau_env|``
    while in contact (N m), ``task`` (operator role: ``-w |x_tip - target|`` in m for
    reach, ``-w |F - target| / target`` for press), ``action = -w |a|^2``, and
    ``delay_free = -w (|q_m - q_m^free|^2 + |q_s - q_s^free|^2)^(1/2)`` (rad, objective 4)
    and ``approach`` (press: ``-w`` times the gap in m between the slave tip and the wall
    face, 0 once they touch; a shaping term: before contact the force error is 1 wherever
    the tip is). The last two are off by default: with a ``delay_free`` weight > 0 the env
    runs a twin of the system at ``T = 0`` with the same controller, operator and seed
    (twice the cost per step); only the reward sees the twin. Weights: ``reward_weights``
    (defaults ``{"coordination": 1, "force": 0.5, "task": 1, "action": 0.01,
    "delay_free": 0, "approach": 0}``). ``info["task_error"]`` is the step's task error
    before its weight (m or relative; 0 without a task), which reward wrappers can reshape.

    ## Starting State
    Both arms at the scenario's ``q0`` at rest; all halves, channel and operator reset from
    ``reset(seed=...)``. ``reset(options={"target": ...})`` sets the task target.

    ## Episode End
    Truncation at the scenario's duration, rounded up to whole agent steps (also
    ``max_episode_steps`` at registration).
    Termination when the state is non-finite or ``|X| >= stability_bound`` (eq 31), with
    ``info["termination_reason"]``; the observation is then the last finite one.

    ## Arguments
    | name | type | default | meaning |
    |---|---|---|---|
    | `scenario` | str or Scenario | `"case1.1"` | one of `SCENARIOS` (paper cases, `reach`, `press`) |
    | `delay` | spec | scenario's (`"case1"`) | anything `teleop_gym.channel.make_channel` takes, s |
    | `controller` | str, Controller or callable | `"predictive_pd"` | `predictive_pd`, `pd`, `wave`, `delay_free`, the classics `pd_damping`, `tdpa`, `smith`, `wave_matched` (design section 16), a Controller, or a factory returning one |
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
    | `operator_space` | str | `"joint"` | the operator role's action: `joint` torques or a `task`-space tip force |
    | `max_force_op` | 2 floats | (5.0, 5.0) | action scale of a `task`-space operator, N |
    | `reward_weights` | dict | see Rewards | |
    | `operator_noise` | float | 0.0 | std of the scripted operator's torque noise, N m |
    | `stability_bound` | float | 100 | `|X|` bound for termination |
    | `faults` | list of dicts or Faults | None | `teleop_gym.faults.make_faults` spec: delay spikes, outages, loss bursts, sensor noise, plant mismatch |
    | `render_mode` | str or None | None | `rgb_array` (headless) or `human` (PyBullet GUI, needs a display) |
    | `render_overlays` | bool | True | draw the overlays of `teleop_gym.views` (side labels, each side's ghost of the remote arm as last received, contact and reflected force arrows, delays, packet ages, loss, phase) in both render modes |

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
        wall_stiffness: float = defaults.WALL_STIFFNESS,
        wall_damping: float = defaults.WALL_DAMPING,
        backend: str = "pybullet",
        agent_dt: float = 0.01,
        duration: float | None = None,
        max_residual=(1.0, 0.5),
        max_tau_op=(5.0, 2.5),
        max_torque=(10.0, 5.0),
        operator_space: str = "joint",
        max_force_op=(5.0, 5.0),
        reward_weights: dict | None = None,
        operator_noise: float = 0.0,
        stability_bound: float = metrics.STABILITY_BOUND,
        render_mode: str | None = None,
        faults: Any = None,
        render_overlays: bool = True,
    ) -> None:
        EzPickle.__init__(**_locals_for_pickle(locals()))
        checks.choice("role", role, ROLES)
        checks.choice("side", side, SIDES)
        if render_mode is not None:
            checks.choice("render_mode", render_mode, self.metadata["render_modes"])
        if render_mode == "human" and backend != "pybullet":
            raise ValueError(
                "render_mode 'human' opens PyBullet's GUI: it needs backend='pybullet'; use "
                f"'rgb_array' with the {backend!r} backend, actual value: {render_mode!r}"
            )
        # the composition root parses every knob of the teleoperator once
        self.config = TeleopConfig.make(
            scenario,
            delay=delay,
            controller=controller,
            gains=gains,
            theta_hat=theta_hat,
            compensation=compensation,
            master_params=master_params,
            slave_params=slave_params,
            wall=wall,
            wall_distance=wall_distance,
            wall_stiffness=wall_stiffness,
            wall_damping=wall_damping,
            faults=faults,
            backend=backend,
            operator_noise=operator_noise,
            duration=duration,
            gui=render_mode == "human" and backend == "pybullet",
        )
        self.scenario = self.config.scenario
        self.role, self.side, self.backend, self.render_mode = role, side, backend, render_mode
        self.render_overlays = checks.boolean("render_overlays", render_overlays)
        self._last_tick = None  # the newest tick, for the overlays of render()
        self._next_text = 0.0  # sim time of the next GUI text update (human mode)
        self._warned_overlays = False
        space = checks.choice("operator_space", operator_space, OPERATOR_SPACES)
        if space != "joint" and role != "operator":
            raise ValueError(
                f"operator_space {space!r} is for the 'operator' role (its action a hand force "
                f"on the master tip); role {role!r} acts with joint torques"
            )
        self.agent = Role(role, "master" if role == "operator" else side, space)
        self.task = TASKS.get(self.scenario.name)
        self.n_sub = _ticks_per_step(agent_dt)
        self.agent_dt = self.n_sub * CONTROL_DT
        self.duration = self.config.duration
        self.n_steps = int(math.ceil(self.duration / self.agent_dt - 1e-9))
        self.wall = self.config.wall
        self.scales = {
            "residual": checks.positive_vector("max_residual", max_residual, 2, "N m"),
            "operator": (
                checks.positive_vector("max_tau_op", max_tau_op, 2, "N m")
                if space == "joint"
                else checks.positive_vector("max_force_op", max_force_op, 2, "N")
            ),
            "controller": checks.positive_vector("max_torque", max_torque, 2, "N m"),
        }[role]
        self.weights = dict(DEFAULT_WEIGHTS)
        if reward_weights is not None:
            checks.keys("reward_weights", reward_weights, DEFAULT_WEIGHTS)
            for key, value in reward_weights.items():
                self.weights[key] = checks.nonnegative(f"reward_weights[{key!r}]", value)
        if self.weights["delay_free"] > 0 and role == "operator":
            raise ValueError(
                "reward_weights['delay_free'] needs the scripted operator (the twin runs the "
                "same operator at T = 0); it is not available in the 'operator' role"
            )
        self.stability_bound = checks.positive("stability_bound", stability_bound)
        self.target = self.scenario.target

        self.system = build_system(self.config, operator=None)
        # the delay-free twin (objective 4): same controller, operator and seed at T = 0;
        # only the reward sees it, never the observation
        self.twin = (
            build_system(delay_free_twin(self.config), operator=None)
            if self.weights["delay_free"] > 0
            else None
        )
        self._rx_force = self._force_columns()  # fixed by the controller: found once
        self.obs_layout = self._layout()
        n = len(self.obs_layout)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._last_obs = np.zeros(n, dtype=np.float32)
        self._ready = False
        self._lemma2: dict | None = None  # Lemma 2 at the channel's declared bounds, at reset

    @property
    def operator_noise(self) -> float:
        """Std of the scripted operator's torque noise (N m)."""
        return float(self.config.operator_kwargs.get("noise_std", 0.0))

    @property
    def master_params(self) -> ArmParams:
        return self.config.master_params or ArmParams()

    @property
    def slave_params(self) -> ArmParams:
        return self.config.slave_params or ArmParams()

    def _layout(self) -> list[str]:
        """Names of the observation entries for this role."""
        ctrl = self.system.controller
        if self.role == "operator":
            return terms.operator_layout(ctrl.master, self._rx_force is not None)
        return terms.side_layout(ctrl.half(self.side))

    def _force_columns(self) -> tuple[list[int], list[int]] | None:
        """Where ``q_d1, q_d2`` and ``tau_ext1, tau_ext2`` lie in the master's received
        payload, for a task-space operator's ``rx_force``; None where the operator acts in
        joint space or the slave's packet lacks either (docs/design.md section 1.5)."""
        fields = self.system.controller.master.received_fields
        needed = ("q_d1", "q_d2", "tau_ext1", "tau_ext2")
        if self.agent.space != "task" or not set(needed) <= set(fields):
            return None
        return [fields.index(f) for f in needed[:2]], [fields.index(f) for f in needed[2:]]

    # ------------------------------------------------------------------------ gym API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        checks.keys("reset option", options, ["target"])
        sc = self.scenario
        if "target" in options:
            if self.task is None:
                raise ValueError(
                    f"reset option 'target' is for the reach and press tasks; scenario "
                    f"{sc.name!r} has none, actual value: {options['target']!r}"
                )
            self.target = self.task.check_target(options["target"], self.slave_params)
        elif sc.target_sampler is not None:
            self.target = sc.sample_target(self.np_random)
        self.system.operator = self.config.make_operator(self.target)
        system_rng = self.np_random.spawn(1)[0]
        if self.twin is not None:
            self.twin.operator = self.config.make_operator(self.target)
            self.twin.reset(copy.deepcopy(system_rng), sc.q0_master, sc.q0_slave)
        system = self.system
        system.reset(system_rng, sc.q0_master, sc.q0_slave)
        if self._lemma2 is None:  # one cvxpy solve per process and bounds (cached)
            from .stability import channel_certificate

            gains = getattr(self.system.controller.master, "gains", None)
            self._lemma2 = channel_certificate(self.system.channel, gains)
        # the episode's counts and the step's reward sums (kernels.loop.ACC_*): a compiled
        # system's ticks add to them in the kernel, any other's in _accumulate
        self._acc = np.zeros(_kernel().N_ACC)
        task = self.task.name if self.role == "operator" and self.target is not None else None
        self._compiled = system.account(self._acc, self.stability_bound, task, self.target)
        self._press = task == "press"
        self._last_tick = None
        self._next_text = 0.0
        self._ready = True
        obs = self._observe(None)
        return obs, self._info(None, {}, None)

    def step(self, action):
        if not self._ready:
            raise RuntimeError("call reset() before step(), and again after an episode ends")
        a = _action(action)
        torque = a * self.scales
        system, agent = self.system, self.agent
        L = _kernel()
        acc = self._acc  # this step's sums from 0, the episode's counts running on
        acc[L.ACC_COORD] = acc[L.ACC_FORCE] = acc[L.ACC_TASK] = acc[L.ACC_APPROACH] = 0.0
        acc[L.ACC_N] = 0.0
        free_sum = 0.0  # the delay-free term (rad), of the twin's ticks
        reason = tick = None
        played = 0
        compiled = self._compiled
        press = self._press
        if self.n_sub > 1 and self.twin is None and not press and system.can_advance:
            # all ticks but the last in one kernel call (the last tick's Tick is what the
            # observation and the info read)
            played, tick, reason = system.advance(self.n_sub - 1, torque, agent)
        for _ in range(self.n_sub - played if reason is None else 0):
            try:
                tick = system.tick(torque, agent)
            except Unstable as err:
                reason = str(err)
                break
            if self.twin is not None:
                free = self.twin.tick()
                free_sum += math.sqrt(
                    float(np.sum((tick.q_s - free.q_s) ** 2 + (tick.q_m - free.q_m) ** 2))
                )
            reason = compiled.unstable if compiled else self._accumulate(tick, acc, L)
            if reason is not None:
                break
            if compiled and (self.wall or press):
                self._force_terms(tick, acc, L, press)
        if tick is not None:
            self._last_tick = tick
        if reason is None:
            (q_m, dq_m, q_s, dq_s, _), _ = system.sense()  # read once, reused by _observe
            reason = metrics.instability(
                metrics.state_norm_sq(q_m, dq_m, q_s, dq_s), tick.t + CONTROL_DT,
                self.stability_bound,
            )  # fmt: skip
        got = acc.tolist()
        n = max(int(got[L.ACC_N]), 1)
        step_terms = terms.reward_terms(got[L.ACC_COORD], got[L.ACC_FORCE], got[L.ACC_TASK],
                                        free_sum, got[L.ACC_APPROACH], n, self.weights,
                                        float(a @ a))  # fmt: skip
        reward = float(sum(step_terms.values()))
        terminated = reason is not None
        truncated = not terminated and system.k >= self.n_steps * self.n_sub
        if terminated or truncated:
            self._ready = False
        obs = self._observe(tick) if not terminated else self._last_obs.copy()
        info = self._info(tick, step_terms, reason)
        info["task_error"] = got[L.ACC_TASK] / n  # the task's error, mean over the step
        return obs, reward, terminated, truncated, info

    def _accumulate(self, tick, acc: np.ndarray, L) -> str | None:
        """Add this tick's reward terms into ``acc`` (``kernels.loop.ACC_*``), or say why the
        state is unstable: for a system that is not compiled (a user's half, faults, a plant
        without ``read_state``), which has no row for the kernel's ``_account`` to read."""
        qm1, qm2 = tick.q_m.tolist()
        qs1, qs2 = tick.q_s.tolist()
        acc[L.ACC_N] += 1.0
        vm1, vm2 = tick.dq_m.tolist()
        vs1, vs2 = tick.dq_s.tolist()
        e1, e2 = qm1 - qs1, qm2 - qs2
        e_sq = e1 * e1 + e2 * e2
        norm_sq = e_sq + vm1 * vm1 + vm2 * vm2 + vs1 * vs1 + vs2 * vs2  # |X|^2, eq (31)
        reason = metrics.instability(norm_sq, tick.t, self.stability_bound)
        if reason is not None:
            return reason
        (lo1, hi1), (lo2, hi2) = _STOP_BANDS
        acc[L.ACC_STOP_M] += not (lo1 < qm1 < hi1 and lo2 < qm2 < hi2)
        acc[L.ACC_STOP_S] += not (lo1 < qs1 < hi1 and lo2 < qs2 < hi2)
        acc[L.ACC_COORD] += math.sqrt(e_sq)
        acc[L.ACC_COORD_SQ] += e_sq
        acc[L.ACC_TICKS] += 1.0
        self._force_terms(tick, acc, L, self._press)
        if self.role == "operator" and self.target is not None:
            plant, params = self.system.plant, self.slave_params
            if not self._press:
                acc[L.ACC_TASK] += self.task.error(self.target, tick.q_s, plant, params)
            acc[L.ACC_APPROACH] += self.task.approach(tick.q_s, plant, params)
        return None

    def _force_terms(self, tick, acc: np.ndarray, L, press: bool) -> None:
        """The terms a compiled tick leaves to the env (``kernels.loop._account``'s ``stepped``):
        the force error in contact (CPython's ``math.hypot``: libm's differs in the last bit)
        and the press task's error (the plant's own contact force after its step)."""
        if self.wall:
            f1, f2 = tick.tau_env.tolist()
            if max(abs(f1), abs(f2)) > metrics.CONTACT_THRESHOLD:
                o1, o2 = tick.tau_op.tolist()
                acc[L.ACC_FORCE] += math.hypot(o1 - f1, o2 - f2)
        if press:
            acc[L.ACC_TASK] += self.task.error(self.target, tick.q_s, self.system.plant,
                                               self.slave_params)  # fmt: skip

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
            target = self.task.vector(self.target) if self.task else np.zeros(2)
            x_m = forward_kinematics(self.master_params, q_m)
            rx, age = terms.packet_row(packet, len(half.received_fields), system.t)
            obs = terms.operator_view(q_m[None], dq_m[None], rx, age, target[None], x_m[None],
                                      self.master_params, self._rx_force)  # fmt: skip
            obs = bounded_observation(obs[0])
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

    def _info(self, tick, terms, reason) -> dict:
        L = _kernel()
        system, acc = self.system, self._acc
        k = system.k
        ticks = acc[L.ACC_TICKS]
        info: dict[str, Any] = {
            "t": system.t,
            "phase": system.operator.phase(system.t) if system.operator is not None else "",
            "reward_terms": dict(terms),
            "delay_forward": system.channel.forward.delay(k),
            "delay_backward": system.channel.backward.delay(k),
            "rms_coordination_error": math.sqrt(acc[L.ACC_COORD_SQ] / ticks) if ticks else 0.0,
            # whether the declared delay bounds (T*, T+) lie where Lemma 2 certifies predictive
            # PD's prediction error (None: the solvers failed; "lemma2" holds the reason)
            "lemma2_certified": self._lemma2["certified"] if self._lemma2 else None,
            # time (s) with a joint within metrics.STOP_TOLERANCE of a stop (or past it)
            "time_on_stop": {
                "master": float(acc[L.ACC_STOP_M]) * CONTROL_DT,
                "slave": float(acc[L.ACC_STOP_S]) * CONTROL_DT,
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
        tick = self._last_tick if self.render_overlays else None
        if self.render_mode == "human" and self.backend == "pybullet":
            # the PyBullet GUI window shows the world live; the overlays as debug items
            if tick is not None:
                overlay = views.overlay_of(self.system, tick)
                plant.show_ghosts(overlay.master.ghost, overlay.slave.ghost)
                if tick.t >= self._next_text:  # debug items are slow: twice a second
                    plant.debug_draw(*views.gui_items(overlay, float(plant.slave_base[2]) + 0.05))
                    self._next_text = tick.t + 0.5
            return None
        targets = None
        if self.task is not None and self.target is not None:
            targets = self.task.render_targets(self.target, plant)
        if tick is not None and not views.can_draw():
            if not self._warned_overlays:
                gym.logger.warn("render_overlays needs matplotlib (pip install "
                                "'teleop_gym[render]'): frames without overlays")  # fmt: skip
                self._warned_overlays = True
            tick = None
        return views.render_frame(self.system, tick, targets=targets, overlays=tick is not None)

    def close(self) -> None:
        for name in ("system", "twin"):
            if getattr(self, name, None) is not None:
                getattr(self, name).close()
                setattr(self, name, None)
        super().close()


# ---------------------------------------------------------------------------- helpers

# joint angles strictly inside these bands are off the stops (metrics.time_on_stop's rule)
_STOP_BANDS = metrics.stop_bands()


def _locals_for_pickle(values: dict) -> dict:
    values = dict(values)
    values.pop("__class__", None)
    return values


def _action(action) -> np.ndarray:
    """The agent's action: 2 finite numbers in [-1, 1]."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"action must be 2 numbers in [-1, 1], actual value: {action!r}") from None
    if a.shape != (2,):
        raise ValueError(f"action must have shape (2,), actual shape {a.shape}: {action!r}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, actual value: {action!r}")
    if np.any(np.abs(a) > 1.0 + 1e-6):
        raise ValueError(f"action must lie in [-1, 1], actual value: {action!r}")
    return a


def _ticks_per_step(agent_dt: float) -> int:
    agent_dt = checks.positive("agent_dt", agent_dt, "s")
    n = round(agent_dt / CONTROL_DT)
    if n < 1 or abs(n * CONTROL_DT - agent_dt) > 1e-9:
        raise ValueError(
            f"agent_dt must be a multiple of the {CONTROL_DT} s control tick, "
            f"actual value: {agent_dt!r}"
        )
    return int(n)
