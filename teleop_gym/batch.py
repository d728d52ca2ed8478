# The batched engine: N teleoperators in arrays, stepped by one compiled kernel (kernels/loop.py).
"""Thousands of teleoperators per core with the numbers of the per-env path (design section 15).

:class:`BatchEngine` holds ``N`` environments of the built-in controllers (``predictive_pd``
in ``"measured"`` and ``"max"`` mode, ``pd``, ``wave``, ``delay_free`` and the classics
``pd_damping``, ``tdpa``, ``smith``, ``wave_matched``) on the analytic plant
and steps them with :func:`teleop_gym.kernels.loop.run`, ``prange`` over environments.

It parses nothing and draws nothing itself. Each env is a :class:`~teleop_gym.config.TeleopConfig`;
at reset the engine builds that env's per-env system with
:func:`~teleop_gym.config.build_system` (numpy backend), resets it from the env's generator
exactly as the env and the runner do, and copies what the system holds into the kernel's
arrays (:meth:`BatchEngine._pack`): the plant's parameters, the halves' gains, predictor map
and initial state, the links' delay profiles as drawn, the loss and jitter generators, the
operator's reference and noise as drawn. The loss and jitter variates are the links' own
generators' streams, fed to the kernel in blocks between calls. So an env of the batch is the
per-env path with the same seed and configuration, tick by tick (to rounding: the kernel sums
in its own order; ``tests/test_batch.py`` checks 1e-9 over the paper's scenarios).

What the kernel cannot run is refused (when the engine is built, or at a reset with a new
config) with a ``ValueError`` that says so: a user's
``Controller`` or ``Half`` (it runs on the per-env path, ``gym.make``), faults, and operator
references other than ``Hold``, ``Sinusoid`` and ``MinJerk`` (in a ``Piecewise``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np

from . import checks, metrics
from .channel import (
    BernoulliLoss,
    ConstantDelay,
    GilbertElliottLoss,
    PacketRate,
    RandomSmoothDelay,
    SinusoidalDelay,
    TraceDelay,
    TriangleDelay,
    make_channel,
)
from .control import (
    ENGINE_CONTROLLERS,
    PDDampingHalf,
    PDHalf,
    PredictivePDHalf,
    SmithMasterHalf,
    SmithSlaveHalf,
    TDPAHalf,
    WaveHalf,
    WaveIntegralHalf,
)
from .control.base import history_ticks
from .control.couplings import _loop as _kernel  # kernels.loop, loaded on first use
from .operator import ImpedanceOperator
from .signals import OPERATOR_SPACES, ROLE_KINDS, Tick, Unstable, Unsupported


class EngineConfig(Protocol):
    """What the engine reads of an env's configuration: a
    :class:`teleop_gym.config.TeleopConfig` is the one implementation. The engine does not
    import that module (it builds systems whose compiled tick is this module's), so the
    dependency goes one way: config -> system -> batch, and the engine takes its configs as
    this interface."""

    dt: float
    delay: Any
    controller: Any
    faults: Any
    operator_kwargs: Any
    scenario: Any

    def replace(self, **changes: Any) -> EngineConfig: ...

    def make_operator(self, target: Any = None) -> Any: ...

    def build_system(self, operator: Any = "scripted", copy_controller: bool = True,
                     compiled: bool = True) -> Any: ...  # fmt: skip


__all__ = [
    "BatchEngine",
    "CompiledTick",
    "ENGINE_CONTROLLERS",
    "UNSUPPORTED",
    "Unsupported",
    "batch_series",
    "record_series",
]


UNSUPPORTED = (
    "the batched engine runs the built-in controllers (predictive_pd, pd, wave, delay_free, "
    "pd_damping, tdpa, smith, wave_matched) "
    "with the scenarios' scripted operators, without faults; {what} runs on the per-env path "
    "(gymnasium.make('PredPDTeleop-v0', ...) or teleop_gym.runner.run_config)"
)


_ROW_PROFILES = (ConstantDelay, SinusoidalDelay, RandomSmoothDelay, TriangleDelay, TraceDelay)
_ROW_LOSSES = (BernoulliLoss, GilbertElliottLoss, PacketRate)  # (the kernel's; not subclasses)
_U = 4096  # variates per stream held in the kernel's ring
_BLOCK = 1024  # variates drawn from a generator at a time (channel._BLOCK)
_CHUNK = 1024  # ticks per kernel call of a long run (variates are fed between calls)


class BatchEngine:
    """``N`` teleoperators of the built-in pieces in arrays, stepped by the compiled kernel.

    ``configs``: one :class:`~teleop_gym.config.TeleopConfig` per env (a sequence), or one for
    all with ``num_envs``; ``capacity``: further configs an env may be given at a later
    :meth:`reset` (domain randomisation), so that the arrays are sized for them.
    ``role``/``side``/``space``: where an agent's torque enters, and (the operator) whether it
    is a joint torque or a tip force (:class:`teleop_gym.system.Role`), or None for the
    scripted operator and the halves alone; ``side="both"`` (role ``residual`` or
    ``controller``): two agents, one per half, each by that rule, with actions (N, 4), the
    master's pair then the slave's (:mod:`teleop_gym.multiagent`). ``accumulate``: keep the env's
    per-step reward sums (the vector env). ``stability_bound``: ``|X|`` that ends an env.
    """

    def __init__(
        self,
        configs: EngineConfig | Sequence[EngineConfig],
        num_envs: int | None = None,
        *,
        role: str | None = None,
        side: str = "slave",
        space: str = "joint",
        accumulate: bool = False,
        stability_bound: float = metrics.STABILITY_BOUND,
        capacity: Sequence[EngineConfig] = (),
    ) -> None:
        loop = _kernel()
        if _is_config(configs):
            if num_envs is None:
                num_envs = 1
            configs = [configs] * _count(num_envs)
        else:
            configs = list(configs)
            if num_envs is not None and num_envs != len(configs):
                raise ValueError(f"num_envs={num_envs!r} but {len(configs)} configs were given")
        if not configs or not all(_is_config(c) for c in configs):
            raise ValueError(f"configs must be TeleopConfig objects, actual value: {configs!r}")
        self.configs = configs
        self.n = n = len(configs)
        self.dt = configs[0].dt
        if any(c.dt != self.dt for c in configs):
            raise ValueError("every env of a batch needs the same control tick dt")
        if role not in (None, *_ROLES):
            raise ValueError(f"role must be one of {sorted(_ROLES)} or None, "
                             f"actual value: {role!r}")  # fmt: skip
        if side not in _SIDES:
            raise ValueError(f"side must be one of {list(_SIDES)}, actual value: {side!r}")
        if side == "both" and role not in ("residual", "controller"):
            raise ValueError(
                "side='both' (two agents, one action pair per half) takes role 'residual' or "
                f"'controller', actual value: {role!r}"
            )
        if space not in _SPACES or (space != "joint" and role != "operator"):
            raise ValueError(
                "space must be 'joint', or 'task' for the operator role (a tip force), actual "
                f"value: {space!r} with role {role!r}"
            )
        self.role, self.side, self.space = role, side, space
        self._role, self._side = _role_codes(loop, role, side, space)
        self.action_width = 4 if side == "both" else 2  # N m per env: one pair per agent
        # (once per distinct config: a batch of one config is one object N times)
        sizes = list({id(c): _sizes(c) for c in (*configs, *capacity)}.values())
        self.history = max(s[0] for s in sizes)
        self.buffer = max(s[1] for s in sizes)
        self.trace = max(s[2] for s in sizes)
        self.bound = checks.positive("stability_bound", stability_bound)
        self.noise_terms = max(s[3] for s in sizes)
        L = loop
        z = np.zeros
        i8 = np.int64
        self.F = z((n, L.NF))
        self.I = z((n, L.NI), i8)
        self.PF = z((n, L.NPF))
        self.PI = z((n, L.NPI), i8)
        bands = metrics.stop_bands()
        self.G = np.array([*_limits(), *bands[0], *bands[1], metrics.CONTACT_THRESHOLD])
        self.hist = np.zeros((n, 2, self.history, L.H_W))
        self.rstamp = np.full((n, 2, self.history), -1, i8)
        self.buf = z((n, 2, self.buffer, 2 + L.PAYLOAD))
        self.ub = z((n, 2, 2, _U))
        self.lmat = z((n, 8, 28))
        self.noise = z((n, self.noise_terms, L._op.NOISE_W))
        self.trace_table = z((n, 2, 3, self.trace))
        self.accumulate = bool(accumulate)
        self.acc = z((n, L.N_ACC))
        self._no_rec = z((n, 1, L.N_REC))
        self._streams: list[list[list[Any]]] = [[[None, None], [None, None]] for _ in range(n)]
        self._in_use = np.zeros((n, 2, 2), dtype=bool)  # which of those streams exist
        self.systems: list[Any] = [None] * n
        self._built_for: list[Any] = [None] * n
        self.targets: list[Any] = [None] * n
        self.ready = np.zeros(n, dtype=bool)  # reset and packed: only these may step
        self._param_plants: dict[int, Any] = {}  # an outside plant's config's numpy plant

    # ------------------------------------------------------------------ reset

    def reset(self, env_ids, rngs, targets=None, configs=None) -> None:
        """Reset envs ``env_ids`` from the generators ``rngs`` (one each): the per-env system is
        reset with it (``TeleopSystem.reset``) and copied into the arrays. ``targets``: the task
        target of each (reach, press) or None; ``configs``: a new config for each (or None)."""
        ids = [int(i) for i in env_ids]
        bad = [i for i in ids if not 0 <= i < self.n]
        if bad:
            raise ValueError(f"env ids must lie in [0, {self.n}), actual value(s): {bad}")
        rngs = list(rngs)
        if len(rngs) != len(ids):
            raise ValueError(f"need one generator per env, got {len(rngs)} for {len(ids)} envs")
        targets = [None] * len(ids) if targets is None else list(targets)
        configs = [None] * len(ids) if configs is None else list(configs)
        for config in configs:
            if config is not None and not _is_config(config):
                raise ValueError(f"configs must be TeleopConfig objects, actual value: {config!r}")
            if config is not None and config.dt != self.dt:
                raise ValueError(f"every env of a batch needs dt = {self.dt} s, actual value: "
                                 f"{config.dt!r}")  # fmt: skip
        built: dict[int, Any] | None = None  # the systems by config, once an env needs one
        for e, rng, target, config in zip(ids, rngs, targets, configs, strict=True):
            self.ready[e] = False  # until packed: a failed pack leaves the env unusable
            if config is not None and config is not self.configs[e]:
                history, buffer, trace, noise = _sizes(config)
                if (history > self.history or buffer > self.buffer or trace > self.trace
                        or noise > self.noise_terms):  # fmt: skip
                    raise ValueError(
                        f"env {e}: the config needs (history, buffer, trace, noise) = "
                        f"{(history, buffer, trace, noise)}, the batch holds "
                        f"{(self.history, self.buffer, self.trace, self.noise_terms)}: pass it "
                        "in capacity= when the engine is built"
                    )
                self.configs[e] = config
            current = self.configs[e]
            if self._built_for[e] is not current:
                # one system per distinct config: a system is only read while its env is packed
                # (the rows, and the variate streams the env keeps, are the env's own), so envs
                # of one config reset and pack the same objects in turn, not each its own
                if built is None:
                    pairs = zip(self._built_for, self.systems, strict=True)
                    built = {id(c): s for c, s in pairs if c is not None}
                if id(current) not in built:
                    built[id(current)] = _system(current)
                self.systems[e], self._built_for[e] = built[id(current)], current
            self._reset_one(e, rng, target)
            self.ready[e] = True

    def _reset_one(self, e: int, rng: np.random.Generator, target: Any) -> None:
        config = self.configs[e]
        system = self.systems[e]
        self.targets[e] = target
        system.operator = None if self.role == "operator" else config.make_operator(target)
        sc = config.scenario
        system.reset(rng, sc.q0_master, sc.q0_slave)
        self._pack(e, system, target)

    def _pack(self, e: int, system, target) -> None:
        """Copy the reset per-env ``system`` into row ``e`` of the kernel's arrays."""
        L = _kernel()
        f, st, pf, pi = self.F[e], self.I[e], self.PF[e], self.PI[e]
        f[:] = 0.0
        st[:] = 0
        pf[:] = 0.0
        pi[:] = 0
        plant = system.plant
        if not hasattr(plant, "_geometry"):  # a plant that steps outside (PyBullet): the same
            plant = self._numpy_plant(e)  # world's parameters from the numpy plant of its config
        pf[L.P_THETA_M : L.P_THETA_M + 3] = plant.theta_m
        pf[L.P_THETA_S : L.P_THETA_S + 3] = plant.theta_s
        if not np.array_equal(plant._limits, self.G[L.G_LIMITS : L.G_LIMITS + 4]):
            raise ValueError(f"env {e}: joint stops {plant._limits} differ from the batch's")
        pf[L.P_WALL] = float(plant.wall_enabled)
        pf[L.P_GEOMETRY : L.P_GEOMETRY + 6] = plant._geometry
        pf[L.P_CONTACT : L.P_CONTACT + 3] = plant._contact
        pf[L.P_BOUND] = self.bound
        pf[L.P_MASTER_L : L.P_MASTER_L + 2] = (plant.master_params.l1, plant.master_params.l2)
        if plant is system.plant:
            f[L.F_S : L.F_S + 8] = plant._s
        else:
            system.plant.read_state(f[L.F_S : L.F_WRENCH + 3])
        f[L.F_STATUS_T] = f[L.F_STATUS_V] = math.nan
        master, slave = system.controller.master, system.controller.slave
        _check_halves(master, slave)
        for h, half in enumerate((master, slave)):  # each half's rows (control.couplings)
            hf, hi = half._fr, half._ir
            b, ib = L.F_SIDE + h * L.SIDE_W, L.I_SIDE + h * L.ISIDE_W
            pb = L.P_SIDE + h * L.PSIDE_W
            f[b : b + L.SIDE_W] = hf[b : b + L.SIDE_W]
            st[ib : ib + L.ISIDE_W] = hi[ib : ib + L.ISIDE_W]
            pf[pb : pb + L.PSIDE_W] = half._pf[pb : pb + L.PSIDE_W]
            length = half._hist.shape[1]
            if half._hist_sides and length > self.history:
                raise Unsupported(f"env {e} needs {length} ticks of history, the batch holds "
                                  f"{self.history}: pass its config in capacity=")  # fmt: skip
            for side in half._hist_sides:  # what the reset wrote (copying all the rows
                # touched every page of N histories: make_vec(1024)'s reset 4.8 -> 7.1 s)
                n = half._hist_written(side)
                self.hist[e, side, :n] = half._hist[side, :n]
                self.rstamp[e, side, :length] = half._rstamp[side]
        shared = slice(L.P_KP, L.P_LINK)  # the coupling's parameters, one set for both sides
        if not np.array_equal(master._pf[shared], slave._pf[shared]):
            what = f"halves with different parameters per side ({master!r}, {slave!r})"
            raise Unsupported(UNSUPPORTED.format(what=what))
        pf[shared] = master._pf[shared]
        pi[: L.Q_LINK] = master._pi[: L.Q_LINK]
        self.lmat[e] = master._lmat
        # the operator first: what the kernel cannot run is refused before a link's variates
        # are taken (a system that falls back to its Python objects keeps its streams)
        self._pack_operator(L, e, system.operator)
        for l, link in enumerate((system.forward, system.backward)):
            self._pack_link(L, e, l, link)
        width = slice(L.P_LINK + L.PROF, L.P_LINK + L.PROF + L._cr.PROFILE_W)
        other = slice(width.start + L.PLINK_W, width.stop + L.PLINK_W)
        kind, other_kind = (pi[L.Q_LINK + l * L._cr.QL_W + L._cr.QL_PROF] for l in range(2))
        pi[L.Q_PROF_SAME] = int(kind == other_kind != L._cr.TRACE
                                and np.array_equal(pf[width], pf[other]))  # fmt: skip
        task = _task_code(L, self.configs[e].scenario.name)  # (NONE: not a task's scenario)
        if self.role == "operator" and target is not None:
            pi[L.Q_TASK] = task
        if target is not None:
            flat = np.atleast_1d(np.asarray(target, dtype=float)).ravel()
            if flat.size > 2 or not np.all(np.isfinite(flat)):
                raise ValueError(f"a task target is 1 or 2 finite numbers, actual value: "
                                 f"{target!r}")  # fmt: skip
            pf[L.P_TARGET : L.P_TARGET + flat.size] = flat
        self.acc[e] = 0.0

    def _numpy_plant(self, e: int):
        """The numpy plant of env ``e``'s config (its parameters, for an outside plant)."""
        config = self.configs[e]
        cached = self._param_plants.get(id(config))
        if cached is None or cached[0] is not config:
            from .plants import make_plant

            kwargs = config.replace(backend="numpy", gui=False).plant_kwargs()
            cached = (config, make_plant("numpy", **kwargs))
            self._param_plants = {id(config): cached}
        return cached[1]

    def _pack_link(self, L, e: int, l: int, link) -> None:
        """Link ``l``'s own rows (its profile's and loss model's) into env ``e``'s blocks, and
        what is left of its variates' blocks into the env's rings."""
        if type(link).__name__ != "Link":
            raise Unsupported(UNSUPPORTED.format(what=f"a wrapped link ({type(link).__name__})"))
        profile, loss = link.profile, link.loss
        if type(profile) not in _ROW_PROFILES:
            raise Unsupported(UNSUPPORTED.format(what=f"a delay profile {type(profile).__name__}"))
        if loss is not None and type(loss) not in _ROW_LOSSES:
            raise Unsupported(UNSUPPORTED.format(what=f"a loss model {type(loss).__name__}"))
        C = L._cr
        fb, ib = L.F_LINK + l * L.LINK_W, L.I_LINK + l * L.ILINK_W
        pb, qb = L.P_LINK + l * L.PLINK_W, L.Q_LINK + l * C.QL_W
        pf, pi, st = self.PF[e, pb : pb + C.PL_W], self.PI[e, qb : qb + C.QL_W], self.I[e, ib:]
        link.write_row(self.F[e, fb : fb + C.LF_W], st, pf)
        profile.write_row(pf[C.PL_PROF : C.PL_PROF + C.PROFILE_W], pi, self.trace_table[e, l])
        streams = self._streams[e][l]
        streams[:] = [None, link._jitter if link.jitter else None]
        if loss is not None:
            loss.write_row(pf, pi, st)
            streams[0] = loss._variates
        self._in_use[e, l] = (streams[0] is not None, streams[1] is not None)
        for stream, variates in enumerate(streams):
            if variates is not None:  # what is left of the block the generator drew last
                self._feed(e, l, stream, variates.left())

    def _pack_operator(self, L, e: int, operator) -> None:
        """The operator's own rows into env ``e``'s (``ImpedanceOperator.write_row``)."""
        if operator is None:
            return
        if type(operator) is not ImpedanceOperator:
            raise Unsupported(UNSUPPORTED.format(what=f"an operator {type(operator).__name__}"))
        if operator._refused is not None:
            raise Unsupported(UNSUPPORTED.format(what=operator._refused))
        n = operator.n_noise
        if operator._noise_on and n > self.noise_terms:
            raise Unsupported(f"operator n_noise={n}: the batch holds {self.noise_terms} "
                              "(pass the config in capacity=)")  # fmt: skip
        if len(operator.phases) > L._op.PHASES:
            raise Unsupported(f"{len(operator.phases)} operator phases: the batched engine "
                              f"holds <= {L._op.PHASES}")  # fmt: skip
        operator.write_row(self.PF[e, L.P_OP :], self.PI[e, L.Q_OP :], self.I[e, L.I_OP :],
                           self.noise[e], self.dt)  # fmt: skip

    # ------------------------------------------------------------------ variates

    def _counters(self, name: str) -> np.ndarray:
        """(N, 2 links, 2 streams) view of the variates read or written."""
        L = _kernel()
        start = L.I_LINK + getattr(L, name)
        cols = [start + l * L.ILINK_W + s for l in range(2) for s in range(2)]
        return self.I[:, cols].reshape(self.n, 2, 2)

    def _feed(self, e: int, l: int, stream: int, values: np.ndarray) -> None:
        L = _kernel()
        base = L.I_LINK + l * L.ILINK_W
        w = int(self.I[e, base + L.UWRITE + stream])
        if w + values.size - int(self.I[e, base + L.UREAD + stream]) > _U:
            raise RuntimeError("variate ring overflow")  # a bug: _top_up sizes its blocks
        self.ub[e, l, stream, (w + np.arange(values.size)) % _U] = values
        self.I[e, base + L.UWRITE + stream] = w + values.size

    def _top_up(self, n_ticks: int, active) -> None:
        """Give every stream in use the variates of ``n_ticks`` ticks (at most 2 a tick)."""
        need = 2 * n_ticks + 2
        if need + _BLOCK > _U:
            raise ValueError(f"at most {(_U - _BLOCK - 2) // 2} ticks per kernel call")
        avail = self._counters("UWRITE") - self._counters("UREAD")
        short = self._in_use & (avail < need)
        for e in np.flatnonzero(active & short.any(axis=(1, 2))):
            for l in range(2):
                for st in range(2):
                    uniforms = self._streams[e][l][st]
                    while short[e, l, st] and avail[e, l, st] < need:
                        self._feed(e, l, st, uniforms._rng.random(_BLOCK))
                        avail[e, l, st] += _BLOCK

    # ------------------------------------------------------------------ stepping

    def step(self, n_ticks: int, actions=None, active=None, record: bool = False):
        """Advance the ``active`` envs (default: all) by ``n_ticks`` ticks with the agent's
        ``actions`` (N, 2) N m held over them ((N, 4) for ``side="both"``); returns the
        recorded ticks (N, n, N_REC) if ``record``, else None. Envs that stop keep their
        status (:meth:`reasons`)."""
        loop = _kernel()
        n_ticks = checks.count("n_ticks", n_ticks)
        active = np.ones(self.n, dtype=bool) if active is None else np.asarray(active, bool)
        if active.shape != (self.n,):
            raise ValueError(f"active must have shape ({self.n},), actual shape {active.shape}")
        if (active & ~self.ready).any():
            raise ValueError(f"envs {np.flatnonzero(active & ~self.ready).tolist()} were never "
                             "reset: call reset() for them first")  # fmt: skip
        width = self.action_width
        if actions is None:
            actions = np.zeros((self.n, width))
        actions = np.ascontiguousarray(actions, dtype=float)
        if actions.shape != (self.n, width):
            what = " (N m)" if width == 2 else " (N m: the master's pair, then the slave's)"
            raise ValueError(f"actions must have shape ({self.n}, {width}){what}, actual shape "
                             f"{actions.shape}")  # fmt: skip
        rec = np.full((self.n, n_ticks, loop.N_REC), np.nan) if record else self._no_rec
        done = 0
        while done < n_ticks:  # (the kernel writes each chunk's ticks into rec in place)
            chunk = min(_CHUNK, n_ticks - done)
            self._top_up(chunk, active)
            loop.run(self.F, self.I, self.PF, self.PI, self.G, self.hist, self.rstamp,
                     self.buf, self.ub, self.lmat, self.noise, self.trace_table, chunk,
                     self.dt, actions, self._role, self._side, active, self.accumulate,
                     self.acc, record, rec, done if record else 0)  # fmt: skip
            done += chunk
            self._raise_channel_errors()
        return rec if record else None

    def _raise_channel_errors(self) -> None:
        """A delay outside its declared range or against Assumption 1 is a ``ValueError``, as
        on the per-env path (``Link._advance``), not an env's termination."""
        loop = _kernel()
        for e in np.flatnonzero(self.status >= loop.DELAY_RANGE):
            raise ValueError(f"env {e}: {self.reasons()[e]}")

    def reasons(self) -> list[str | None]:
        """Why each env stopped (the per-env path's words), or None while it runs."""
        loop = _kernel()
        out: list[str | None] = [None] * self.n
        status = self.status
        for e in np.flatnonzero(status != loop.RUNNING):  # (most steps: none)
            code, t, value = status[e], self.F[e, loop.F_STATUS_T], self.F[e, loop.F_STATUS_V]
            if code == loop.UNSTABLE_STATE:
                out[e] = metrics.instability(float(value), float(t), self.bound)
            elif code == loop.UNSTABLE_TORQUE:
                out[e] = f"unstable: non-finite torque at t = {t:.3f} s"
            elif code == loop.DELAY_RANGE:
                out[e] = f"delay at t={t!r} s must be in [0, t_max] s, actual value: {value!r}"
            elif code == loop.DELAY_RATE:
                out[e] = (f"delay profile violates Assumption 1 (|dT/dt| < 1) at t={t!r} s: "
                          f"t - T(t) went back to {value!r} s")  # fmt: skip
            elif code == loop.OVERFLOW:
                out[e] = f"internal error: a link's packet buffer overflowed at t={t!r} s"
            else:
                out[e] = "internal error: the loss or jitter variates ran out"
        return out

    @property
    def t(self) -> np.ndarray:
        """Time of each env's next tick (s)."""
        return self.ticks * self.dt

    @property
    def ticks(self) -> np.ndarray:
        """Ticks each env has played since its reset."""
        return self.I[:, _kernel().I_K]

    @property
    def status(self) -> np.ndarray:
        """Each env's status code (``kernels.loop.RUNNING`` while it runs)."""
        return self.I[:, _kernel().I_STATUS]


class CompiledTick:
    """The tick of one :class:`~teleop_gym.system.TeleopSystem` of built-in pieces on the
    kernel (a batch of one, :func:`teleop_gym.kernels.loop.tick_external`), any plant with
    ``read_state`` (PyBullet or numpy) stepping outside it: so the per-env path, the vector
    env and the benchmarks run one implementation of the halves, the channel and the
    operator, and only the plant's own step is left in Python (design section 15).

    The system resets its Python objects as always (the same random draws) and
    :meth:`pack` copies them into the kernel's row; from then on the kernel runs the tick.
    The loss and jitter variates are the links' own generators' streams. The Python objects
    are not stepped: the halves, the links and the operator read their state from the row
    itself (their ``_bind``) until their next reset.
    """

    def __init__(self, config: EngineConfig) -> None:
        from .kernels.plant import SCRATCH

        self._Tick = _kernel_tick_class(Tick)
        self._plant = self._unchecked = None
        L = _kernel()
        # the bound on |X| is the caller's (the runner's, the env's), as on the Python path
        self.engine = BatchEngine(config, 1, stability_bound=1e300)
        self.rec = np.zeros((1, 1, L.N_REC + L.N_SNAP))
        self.work = np.zeros((L.N_WORK, SCRATCH))
        self._zero = np.zeros(2)
        self._no_role = L.ROLE_NONE
        self._roles: dict[Any, tuple[int, int]] = {}  # a Role's kernel codes
        self._left = 0
        self._active = np.ones(1, dtype=bool)
        self._layout = (0.0, 0, 0)  # dt, the master's and the slave's received widths
        self.record: np.ndarray | None = None  # the last tick's row (kernels.loop.REC_COLUMNS)
        _bind(L)

    def pack(self, system) -> None:
        """Copy the just-reset ``system`` into the kernel's row (raises :class:`Unsupported`
        for what the kernel cannot run)."""
        eng = self.engine
        eng.ready[0] = False
        eng.bound = 1e300  # the bound on |X| is the caller's (account)
        eng._pack(0, system, None)
        eng.ready[0] = True
        L = _kernel()
        ctrl = system.controller
        for half in (ctrl.master, ctrl.slave):  # their state is the row's from now on
            half._bind(eng.F, eng.I)
        for l, link in enumerate((system.forward, system.backward)):  # as the links'
            link._bind(eng.F, eng.I, L.F_LINK + l * L.LINK_W, L.I_LINK + l * L.ILINK_W)
        if system.operator is not None:  # and the operator's
            system.operator._bind(eng.I, L.I_OP)
        sizes = (len(ctrl.master.received_fields), len(ctrl.slave.received_fields))
        self._layout = (eng.dt, *sizes)
        self._left = 0
        self.record = None
        self.acc = np.zeros(L.N_ACC)  # each tick's reward sums (kernels.loop.ACC_*)
        self.unstable: str | None = None  # why the last tick's state crossed the bound
        self._args = self._arrays()
        self._bind_plant(system.plant)

    def account(self, acc: np.ndarray, bound: float, task: str | None, target) -> None:
        """Until the next :meth:`pack`, each tick adds the env's reward sums into ``acc``
        (``kernels.loop.ACC_*``; per tick the force terms are the env's) and a state with
        ``|X| >= bound`` at a tick's start ends the run (:attr:`unstable`); ``task``
        (``"reach"``, ``"press"`` or None) and its ``target``."""
        L = _kernel()
        eng = self.engine
        self.acc = acc
        eng.bound = eng.PF[0, L.P_BOUND] = bound
        eng.PI[0, L.Q_TASK] = _task_code(L, task)
        if task is not None:
            flat = np.atleast_1d(np.asarray(target, dtype=float))
            eng.PF[0, L.P_TARGET : L.P_TARGET + flat.size] = flat

    def _role(self, role) -> tuple[int, int]:
        codes = self._roles[role] = _role_codes(_kernel(), role.kind, role.side, role.space)
        return codes

    def _bind_plant(self, plant) -> None:
        """A plant without a viewer may take the kernel's checked torques as they are."""
        self._plant = plant
        fast = getattr(plant, "step_unchecked", None)
        self._unchecked = fast if getattr(plant, "_viewer", True) is None else None

    def __getstate__(self) -> dict:
        # views of the arrays, bound methods and the Tick class are rebuilt (a copied or
        # unpickled system's compiled tick steps its own arrays and plant)
        state = dict(self.__dict__)
        for name in ("_args", "_tau", "_tau4", "_state", "_Tick", "_unchecked", "_plant"):
            state.pop(name, None)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        L = _kernel()
        _bind(L)
        self._Tick = _kernel_tick_class(Tick)
        self._args = self._arrays()
        self._plant = self._unchecked = None

    def _inputs(self, n: int, torque, role) -> tuple[int, int, np.ndarray]:
        """The links' variates for ``n`` more ticks (topped up for the next ``_CHUNK``), and
        the kernel's codes of ``role`` and the agent's action."""
        if self._left < n:
            self.engine._top_up(_CHUNK, self._active)
            self._left = _CHUNK
        self._left -= n
        if role is None:
            return self._no_role, 0, self._zero
        code, side = self._roles.get(role) or self._role(role)
        if torque.dtype != np.float64 or not torque.flags.c_contiguous:
            torque = np.array(torque, dtype=float)  # (one compiled signature)
        return code, side, torque

    def tick(self, system, torque, role):
        """One tick of ``system`` (:meth:`TeleopSystem.tick`'s contract)."""
        code, side, action = self._inputs(1, torque, role)
        plant = system.plant
        if plant is not self._plant:
            self._bind_plant(plant)
        self.unstable = None
        if not _TICK(*self._args, action, code, side, self.acc, self.rec, self.work):
            self._stopped()
        if self._unchecked is not None:
            self._unchecked(self._tau4.tolist())
        else:
            tau = self._tau
            plant.step(tau[0], tau[1])
        plant.read_state(self._state)
        r = self.rec[0, 0].copy()
        self.record = r
        return self._Tick(system.k, r, self._layout)

    def can_advance(self, plant) -> bool:
        """Whether :meth:`advance` may step ``plant``: the numpy plant, whose state the kernel
        steps in its row exactly as the plant would (its parameters are the row's)."""
        from .plants.analytic import AnalyticPlant

        return type(plant) is AnalyticPlant and plant is self._plant

    def advance(self, system, n: int, torque, role):
        """``n`` ticks of ``system`` in one kernel call (the batched engine's tick: its numpy
        plant stepped in the row, then written back into the plant), each tick's reward sums
        added to the accumulators and its start's ``|X|`` checked as :meth:`account` set
        them up. Returns the ticks played, and None,
        None while the run goes on, or the last played tick's :class:`Tick` and the reason a
        tick ended the run (that tick is played, as on the per-tick path; a non-finite
        torque's is not); a channel error is a ``ValueError``, as per tick."""
        L = _kernel()
        eng = self.engine
        code, side, action = self._inputs(n, torque, role)
        F, I, PF = eng.F, eng.I, eng.PF
        k0 = int(I[0, L.I_K])
        rec = np.empty((1, n, L.N_REC + L.N_SNAP))  # each tick's record: the last one's Tick
        L._run_env(F, I, PF, eng.PI, eng.G, eng.hist, eng.rstamp, eng.buf, eng.ub, eng.lmat,
                   eng.noise, eng.trace_table, n, eng.dt,
                   np.array(action, dtype=float).reshape(1, -1), code, side, True,
                   self.acc.reshape(1, -1), True, rec, 0, 0)  # fmt: skip
        plant = self._plant
        plant._s[:] = F[0, L.F_S : L.F_S + 8]
        plant._wrench[:] = F[0, L.F_WRENCH : L.F_WRENCH + 3]
        played = int(I[0, L.I_K]) - k0
        status = int(I[0, L.I_STATUS])
        if status == L.RUNNING:
            return played, None, None
        # the run ends in this block: the Tick of its last played tick, for the caller's info
        # (the snapshot is the row now; after a non-finite torque, the row of that tick, whose
        # packets were already received)
        tick = None
        if played:
            r = rec[0, played - 1]
            r[L.N_REC + L.SNAP_REF : L.N_REC + L.SNAP_REF + 4] = F[0, L.F_TAU_REF : L.F_TAU_REF + 4]
            for l in range(2):
                r[L.N_REC + L.SNAP_STAMP + l] = I[0, L.I_LINK + l * L.ILINK_W + L.HELD_STAMP]
                at, held = L.N_REC + L.SNAP_HELD + l * L.PAYLOAD, L.F_LINK + l * L.LINK_W + L.HELD
                r[at : at + L.PAYLOAD] = F[0, held : held + L.PAYLOAD]
            self.record = r[: L.N_REC].copy()
            tick = self._Tick(k0 + played - 1, r.copy(), self._layout)
        status, reason = self._status()
        if status not in (L.UNSTABLE_STATE, L.UNSTABLE_TORQUE):
            raise ValueError(reason)
        return played, tick, reason

    def _arrays(self) -> tuple:
        """The kernel's arrays (and views of the row the tick reads) as the tick passes them."""
        L = _kernel()
        eng = self.engine
        F, I = eng.F, eng.I
        self._tau = (self.work[L.W_TAU, 0:2], self.work[L.W_TAU, 2:4])
        self._tau4 = self.work[L.W_TAU, 0:4]
        self._state = F[0, L.F_S : L.F_WRENCH + 3]
        return (F, I, eng.PF, eng.PI, eng.G, eng.hist, eng.rstamp, eng.buf, eng.ub, eng.lmat,
                eng.noise, eng.trace_table, eng.dt)  # fmt: skip

    def _status(self) -> tuple[int, str]:
        """The status that stopped the row and why (the per-env path's words); the row runs
        again (the caller ends the run)."""
        L = _kernel()
        I = self.engine.I  # noqa: E741
        status, reason = int(I[0, L.I_STATUS]), self.engine.reasons()[0]
        I[0, L.I_STATUS] = L.RUNNING
        return status, reason

    def _stopped(self) -> None:
        """Raise what stopped the tick, as the Python objects would; a state past the bound
        of :meth:`account` (or non-finite) is the caller's to end: :attr:`unstable`."""
        L = _kernel()
        status, reason = self._status()
        if status == L.UNSTABLE_TORQUE:
            raise Unstable(reason)
        if status != L.UNSTABLE_STATE:
            raise ValueError(reason)
        self.unstable = reason

    def measured(self):
        """``(q_m, dq_m, q_s, dq_s, tau_env)`` now, from the kernel's row."""
        L = _kernel()
        eng = self.engine
        x = eng.F[0, L.F_S : L.F_S + 8].copy()
        tau_env = np.empty((1, 2))
        L.tau_env_rows(eng.F, eng.PF, tau_env)
        return x[0:2], x[2:4], x[4:6], x[6:8], tau_env[0]


_TICK = _SideView = _Packet = None  # bound on first use (numba loads then)
_KERNEL_TICKS: dict[type, type] = {}


def _kernel_tick_class(tick_type: type) -> type:
    """A :class:`teleop_gym.system.Tick` read from the compiled tick's record row: the same
    fields, each made when it is first read (most ticks of a run read a few), from one copy
    of the row (so a Tick kept stays what it was)."""
    if tick_type in _KERNEL_TICKS:
        return _KERNEL_TICKS[tick_type]
    L = _kernel()
    n = L.N_REC
    ref, stamp, held = n + L.SNAP_REF, n + L.SNAP_STAMP, n + L.SNAP_HELD
    col = {name: i for i, name in enumerate(L.REC_COLUMNS)}

    def pair(at: int):
        return property(lambda self: self._r[at : at + 2])

    names = [f.name for f in dataclasses.fields(tick_type)]

    class KernelTick(tick_type):
        __slots__ = ("_r", "_layout", "_packets")

        def __init__(self, k: int, r: np.ndarray, layout: tuple) -> None:
            self.k = k
            self.t = float(r[0])
            self._r = r
            self._layout = layout
            self._packets = None

        def __reduce__(self):  # copied or pickled: the plain Tick of the same fields
            return (tick_type, tuple(getattr(self, name) for name in names))

        q_m, dq_m, q_s, dq_s, tau_op, tau_env, tau_m, tau_s = [
            pair(col[name + "1"]) for name in REC_PAIRS
        ]
        tau_m_ref, tau_s_ref = pair(ref), pair(ref + 2)

        def _packet(self, link: int):
            if self._packets is None:
                self._packets = [_NONE, _NONE]
            packet = self._packets[link]
            if packet is _NONE:
                r, (dt, size_m, size_s) = self._r, self._layout
                s = int(r[stamp + link])
                packet = None
                if s >= 0:
                    at = held + link * L.PAYLOAD
                    payload = r[at : at + (size_s if link == 0 else size_m)]
                    payload.flags.writeable = False
                    packet = _Packet(s, s * dt, payload)
                self._packets[link] = packet
            return packet

        packet_m = property(lambda self: self._packet(1))  # the master receives on link 1
        packet_s = property(lambda self: self._packet(0))
        view_m = property(lambda self: _SideView(self.k, self.t, self.q_m, self.dq_m,
                                                 self.tau_op))  # fmt: skip
        view_s = property(lambda self: _SideView(self.k, self.t, self.q_s, self.dq_s,
                                                 self.tau_env))  # fmt: skip

    KernelTick.__name__ = KernelTick.__qualname__ = "KernelTick"
    _KERNEL_TICKS[tick_type] = KernelTick
    return KernelTick


_NONE = object()  # a packet not yet read
# the Tick fields that are pairs of the record's columns (<name>1, <name>2): the runner's
# series of two columns
REC_PAIRS = ("q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env", "tau_m", "tau_s")


def _bind(L) -> None:
    """The names the compiled tick calls, bound once (no import or lookup per tick)."""
    global _TICK, _SideView, _Packet
    from .channel import Packet
    from .control.base import SideView

    _TICK, _SideView, _Packet = L.tick_external, SideView, Packet


_ROLES, _SPACES = ROLE_KINDS, OPERATOR_SPACES
_SIDES = ("master", "slave", "both")  # both: two agents, the engine's (N, 4) actions


def _role_codes(L, role: str | None, side: str, space: str = "joint") -> tuple[int, int]:
    """The kernel's codes of an agent's role and side (``kernels.loop.ROLE_*``; side 0 the
    master, 1 the slave, 2 both; the operator acts on the master, in joint or task
    ``space``)."""
    code = {None: L.ROLE_NONE, "residual": L.ROLE_RESIDUAL, "operator": L.ROLE_OPERATOR,
            "controller": L.ROLE_CONTROLLER}[role]  # fmt: skip
    if space == "task":
        code = L.ROLE_OPERATOR_TASK
    if side == "both":
        return code, L.SIDE_BOTH
    return code, 1 if (side == "slave" and role != "operator") else 0


def _task_code(L, task: str | None) -> int:
    """The kernel's code of a task name (``"reach"``, ``"press"``; None: no task)."""
    return {"reach": L.TASK_REACH, "press": L.TASK_PRESS}.get(task, L.TASK_NONE)


def batch_series(engine: BatchEngine, n_ticks: int) -> list[dict[str, np.ndarray]]:
    """Run every env of ``engine``, just reset, for ``n_ticks`` and return the runner's series
    of each (``runner._record``'s names and NaN rules), for
    :func:`teleop_gym.runner.summarize_series`."""
    if (engine.ticks != 0).any():
        raise ValueError("batch_series records from the start of an episode: reset every env")
    loop = _kernel()
    rec = engine.step(n_ticks, record=True)
    out = []
    for e in range(engine.n):
        r = rec[e]
        if engine.status[e] != loop.RUNNING:  # the runner's rule: NaN from the first tick not
            r[int(engine.ticks[e]) :] = np.nan  # played (the tick that crossed |X|'s bound
            # was played and is kept)
        out.append(record_series(r, engine.PI[e, loop.Q_KIND] == loop.PREDICTIVE))
    return out


def record_series(r: np.ndarray, predictive: bool) -> dict[str, np.ndarray]:
    """The runner's series (``runner._record``'s names) of recorded ticks ``r`` (n, >=
    ``N_REC``: ``kernels.loop.REC_COLUMNS``), ``zhat`` with them if ``predictive``."""
    col = {name: i for i, name in enumerate(_kernel().REC_COLUMNS)}
    series = {name: r[:, [col[name + "1"], col[name + "2"]]] for name in REC_PAIRS}  # copies
    series["t"] = r[:, col["t"]].copy()
    series["z_md"] = r[:, col["z_md1"] : col["z_md4"] + 1].copy()
    series["z_sd"] = r[:, col["z_sd1"] : col["z_sd4"] + 1].copy()
    for name in ("age_m", "age_s", "delay_forward", "delay_backward"):
        series[name] = r[:, col[name]].copy()
    if predictive:
        series["zhat"] = r[:, col["zhat1"] : col["zhat8"] + 1].copy()
    return series


# ---------------------------------------------------------------------- helpers


def _is_config(value: Any) -> bool:
    """A :class:`teleop_gym.config.TeleopConfig` (by its interface: config imports this
    module's users, so this module does not import config)."""
    return any(c.__name__ == "TeleopConfig" and c.__module__ == "teleop_gym.config"
               for c in type(value).__mro__)  # fmt: skip


def _count(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"num_envs must be an int >= 1, actual value: {n!r}")
    return int(n)


def _refuse_unsupported(config: EngineConfig) -> None:
    """The engine's refusals that a config alone decides: faults, a controller not by name."""
    if config.faults:
        raise Unsupported(UNSUPPORTED.format(what=f"a config with faults ({config.faults!r})"))
    spec = config.controller
    if not isinstance(spec, str):
        raise Unsupported(UNSUPPORTED.format(what=f"the controller {spec!r}"))


def _system(config: EngineConfig):
    """The per-env system the engine copies an env from (numpy plant, no faults)."""
    _refuse_unsupported(config)
    # (on the Python objects: the engine packs them itself; a compiled system would take the
    # links' variates first)
    return config.replace(backend="numpy", gui=False).build_system(operator=None, compiled=False)


# the halves the engine runs (exact types: a subclass may act otherwise)
_HALVES = (PDDampingHalf, PDHalf, PredictivePDHalf, SmithMasterHalf, SmithSlaveHalf, TDPAHalf,
           WaveHalf, WaveIntegralHalf)  # fmt: skip


def _check_halves(master, slave) -> None:
    """Refuse halves the engine cannot run: not built-in ones, or of two kinds."""
    if not (type(master) in _HALVES and type(slave) in _HALVES and master.kind == slave.kind):
        raise Unsupported(UNSUPPORTED.format(what=f"the halves {master!r}, {slave!r}"))


def _limits() -> list[float]:
    from .arm import JOINT_LIMITS

    return [*JOINT_LIMITS[0], *JOINT_LIMITS[1]]


def _sizes(config: EngineConfig) -> tuple[int, int, int, int]:
    """History ticks, link buffer, trace length and operator noise terms ``config`` needs
    (from its channel alone: a whole system is built only at reset)."""
    _refuse_unsupported(config)
    channel = make_channel(copy.deepcopy(config.delay), dt=config.dt)
    history = history_ticks(channel.t_max, config.dt)
    if config.controller not in ("predictive_pd", "delay_free", "smith"):
        history = 1
    links = (channel.forward, channel.backward)
    buffer = max(link.max_buffer for link in links) + 1
    trace = max((len(link.profile._times) for link in links if type(link.profile) is TraceDelay),
                default=1)  # fmt: skip
    noise = int(config.operator_kwargs.get("n_noise", 16))
    return history, buffer, trace, noise
