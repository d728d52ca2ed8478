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
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import checks, metrics
from .channel import (
    BernoulliLoss,
    ConstantDelay,
    GilbertElliottLoss,
    RandomSmoothDelay,
    SinusoidalDelay,
    TraceDelay,
    TriangleDelay,
    make_channel,
)
from .config import TeleopConfig, build_system
from .control import (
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
from .operator import Hold, ImpedanceOperator, MinJerk, Piecewise, Sinusoid

__all__ = ["BatchEngine", "ENGINE_CONTROLLERS", "UNSUPPORTED", "batch_series"]

# the controllers the kernel runs (kernels.loop's kinds): every built-in one
ENGINE_CONTROLLERS = ("predictive_pd", "pd", "wave", "delay_free", "pd_damping", "tdpa", "smith",
                      "wave_matched")  # fmt: skip

UNSUPPORTED = (
    "the batched engine runs the built-in controllers (predictive_pd, pd, wave, delay_free, "
    "pd_damping, tdpa, smith, wave_matched) "
    "with the scenarios' scripted operators, without faults; {what} runs on the per-env path "
    "(gymnasium.make('PredPDTeleop-v0', ...) or teleop_gym.runner.run_config)"
)
_U = 4096  # variates per stream held in the kernel's ring
_BLOCK = 1024  # variates drawn from a generator at a time (channel._BLOCK)
_CHUNK = 1024  # ticks per kernel call of a long run (variates are fed between calls)


def _kernel():
    from .kernels import loop

    return loop


class BatchEngine:
    """``N`` teleoperators of the built-in pieces in arrays, stepped by the compiled kernel.

    ``configs``: one :class:`~teleop_gym.config.TeleopConfig` per env (a sequence), or one for
    all with ``num_envs``; ``capacity``: further configs an env may be given at a later
    :meth:`reset` (domain randomisation), so that the arrays are sized for them.
    ``role``/``side``: where an agent's torque enters (:class:`teleop_gym.system.Role`), or
    None for the scripted operator and the halves alone. ``accumulate``: keep the env's
    per-step reward sums (the vector env). ``stability_bound``: ``|X|`` that ends an env.
    """

    def __init__(
        self,
        configs: TeleopConfig | Sequence[TeleopConfig],
        num_envs: int | None = None,
        *,
        role: str | None = None,
        side: str = "slave",
        accumulate: bool = False,
        stability_bound: float = metrics.STABILITY_BOUND,
        capacity: Sequence[TeleopConfig] = (),
    ) -> None:
        loop = _kernel()
        if isinstance(configs, TeleopConfig):
            if num_envs is None:
                num_envs = 1
            configs = [configs] * _count(num_envs)
        else:
            configs = list(configs)
            if num_envs is not None and num_envs != len(configs):
                raise ValueError(f"num_envs={num_envs!r} but {len(configs)} configs were given")
        if not configs or not all(isinstance(c, TeleopConfig) for c in configs):
            raise ValueError(f"configs must be TeleopConfig objects, actual value: {configs!r}")
        self.configs = configs
        self.n = n = len(configs)
        self.dt = configs[0].dt
        if any(c.dt != self.dt for c in configs):
            raise ValueError("every env of a batch needs the same control tick dt")
        roles = {None: loop.ROLE_NONE, "residual": loop.ROLE_RESIDUAL,
                 "operator": loop.ROLE_OPERATOR, "controller": loop.ROLE_CONTROLLER}  # fmt: skip
        if role not in roles:
            raise ValueError(f"role must be one of {sorted(r for r in roles if r)} or None, "
                             f"actual value: {role!r}")  # fmt: skip
        if side not in ("master", "slave"):
            raise ValueError(f"side must be 'master' or 'slave', actual value: {side!r}")
        self.role, self.side = role, side
        self._role = roles[role]
        self._side = 1 if (side == "slave" and role != "operator") else 0
        sizes = [_sizes(c) for c in (*configs, *capacity)]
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
        self.noise = z((n, self.noise_terms, 4))
        self.trace_table = z((n, 2, 3, self.trace))
        self.accumulate = bool(accumulate)
        self.acc = z((n, L.N_ACC))
        self._no_rec = z((n, 1, L.N_REC))
        self._streams: list[list[list[Any]]] = [[[None, None], [None, None]] for _ in range(n)]
        self.systems: list[Any] = [None] * n
        self._built_for: list[Any] = [None] * n
        self.targets: list[Any] = [None] * n
        self.ready = np.zeros(n, dtype=bool)  # reset and packed: only these may step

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
            if config is not None and not isinstance(config, TeleopConfig):
                raise ValueError(f"configs must be TeleopConfig objects, actual value: {config!r}")
            if config is not None and config.dt != self.dt:
                raise ValueError(f"every env of a batch needs dt = {self.dt} s, actual value: "
                                 f"{config.dt!r}")  # fmt: skip
        for e, rng, target, config in zip(ids, rngs, targets, configs, strict=True):
            self.ready[e] = False  # until packed: a failed pack leaves the env unusable
            if config is not None:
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
            self._reset_one(e, rng, target)
            self.ready[e] = True

    def _reset_one(self, e: int, rng: np.random.Generator, target: Any) -> None:
        config = self.configs[e]
        if self._built_for[e] is not config:
            self.systems[e] = _system(config)
            self._built_for[e] = config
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
        pf[L.P_THETA_M : L.P_THETA_M + 3] = plant.theta_m
        pf[L.P_THETA_S : L.P_THETA_S + 3] = plant.theta_s
        if not np.array_equal(plant._limits, self.G[L.G_LIMITS : L.G_LIMITS + 4]):
            raise ValueError(f"env {e}: joint stops {plant._limits} differ from the batch's")
        pf[L.P_WALL] = float(plant.wall_enabled)
        pf[L.P_GEOMETRY : L.P_GEOMETRY + 6] = plant._geometry
        pf[L.P_CONTACT : L.P_CONTACT + 3] = plant._contact
        pf[L.P_BOUND] = self.bound
        f[L.F_S : L.F_S + 8] = plant._s
        f[L.F_STATUS_T] = f[L.F_STATUS_V] = math.nan
        master, slave = system.controller.master, system.controller.slave
        kind = _kind(L, master, slave)
        pi[L.Q_KIND] = kind
        for h, half in enumerate((master, slave)):
            layer = half.layer
            b, pb = L.F_SIDE + h * L.SIDE_W, L.P_SIDE + h * L.PSIDE_W
            pf[pb + L.MINV : pb + L.MINV + 4] = layer._Minv
            pf[pb + L.BBAR : pb + L.BBAR + 4] = layer._Bbar
            pf[pb + L.GAIN : pb + L.GAIN + 4] = layer._K
            pf[pb + L.GAM : pb + L.GAM + 9] = layer._Gam
            pf[pb + L.LAM : pb + L.LAM + 4] = layer._Lam
            pf[pb + L.PHIG : pb + L.PHIG + 24] = layer._PhiG.ravel()
            pf[pb + L.SIGN] = layer.sign
            f[b + L.ZD : b + L.ZD + 4] = layer._zd
            f[b + L.TH : b + L.TH + 3] = layer._th
            f[b + L.AGE] = math.nan
            ib = L.I_SIDE + h * L.ISIDE_W
            st[ib + L.OWN_NEWEST] = st[ib + L.REC_NEWEST] = -1
            if kind == L.PREDICTIVE:
                f[b + L.ZHAT : b + L.ZHAT + 8] = half.zhat
                f[b + L.INIT_OWN : b + L.INIT_OWN + 6] = half.own.initial
                f[b + L.INIT_ZHAT : b + L.INIT_ZHAT + 8] = half.zhat_hist.initial
                f[b + L.INIT_REC : b + L.INIT_REC + 6] = half.received.initial
                self.rstamp[e, h] = -1
            elif kind in (L.PD, L.TDPA):
                f[b + L.REM : b + L.REM + 4] = half.remote_z
                if kind == L.TDPA:
                    f[b + L.T_EIN], f[b + L.T_EOUT] = half.energy_in, half.energy_out
                    f[b + L.T_ERX], f[b + L.T_DISS] = half.remote_energy_in, half.dissipated
                    f[b + L.T_MINW] = half.min_observer
            elif kind == L.PD_DAMPING:
                f[b + L.REM : b + L.REM + 2] = half.remote_q
            elif kind == L.SMITH:
                if h == 0:
                    f[b + L.S_ZM : b + L.S_ZM + 4] = half.zm
                    f[b + L.S_ZHAT : b + L.S_ZHAT + 4] = half.zhat
                    f[b + L.INIT_OWN : b + L.INIT_OWN + 4] = half.own.initial
                else:
                    f[b + L.REM : b + L.REM + 4] = half.remote_z
            elif kind == L.WAVE_INT:
                f[b + L.REM : b + L.REM + 2] = half.wave_in
                f[b + L.W_SENT : b + L.W_SENT + 2] = half.sent_integral
                f[b + L.W_SENT_E] = half.sent_energy
                f[b + L.W_RX : b + L.W_RX + 2] = half.rx_integral
                f[b + L.W_RX_E] = half.rx_energy
                f[b + L.W_APPLIED : b + L.W_APPLIED + 2] = half.applied_integral
                f[b + L.W_TAKEN] = half.taken_energy
                f[b + L.ENERGY] = half.energy_in
            else:
                f[b + L.REM + 2 : b + L.REM + 4] = half.remote_q
        pf[L.P_KP : L.P_KP + 4] = master._Kp
        pf[L.P_KD : L.P_KD + 4] = master._Kd
        pi[L.Q_HLEN] = 1
        pi[L.Q_MEASURED] = 1
        if kind == L.PREDICTIVE:
            self.lmat[e] = master.L
            pi[L.Q_MEASURED] = int(master.measured)
            pi[L.Q_KMAX] = master.k_max
            pi[L.Q_HLEN] = master.own.length
            if master.own.length > self.history:
                raise ValueError(
                    f"env {e} needs {master.own.length} ticks of history, the batch holds "
                    f"{self.history}: pass its config in capacity="
                )
        elif kind == L.PD_DAMPING:
            if not np.array_equal(master.damping, slave.damping):
                raise ValueError(UNSUPPORTED.format(
                    what=f"pd_damping with different damping per side ({master.damping}, "
                    f"{slave.damping})"))  # fmt: skip
            pf[L.P_DAMP : L.P_DAMP + 2] = master.damping
        elif kind == L.SMITH:
            length = master.own.length
            if length > self.history:
                raise ValueError(
                    f"env {e} needs {length} ticks of history, the batch holds "
                    f"{self.history}: pass its config in capacity="
                )
            pi[L.Q_HLEN] = length
            pi[L.Q_KMAX] = master.delay_ticks
            self.lmat[e] = 0.0
            self.lmat[e, :4, :4] = master.A
            self.lmat[e, :4, 4:8] = master.B
            self.lmat[e, :4, 8:10] = master.G
            self.hist[e, 0, 0, L.H_ZHAT : L.H_ZHAT + 4] = master.model.get(0)
            self.hist[e, 1, :length, :16] = master._powers[:length].reshape(length, 16)
        elif kind == L.WAVE_INT:
            if not np.array_equal(master.b, slave.b):
                what = f"wave_matched with a different b per side ({master.b}, {slave.b})"
                raise ValueError(UNSUPPORTED.format(what=what))
            pf[L.P_WB : L.P_WB + 2] = master.b
            pf[L.P_WSQRT2B : L.P_WSQRT2B + 2] = master.sqrt2b
        elif kind == L.WAVE:
            pf[L.P_WB : L.P_WB + 2] = master.b
            pf[L.P_WSQRT2B : L.P_WSQRT2B + 2] = master.sqrt2b
            pf[L.P_WKW : L.P_WKW + 2] = master.K_w
            pf[L.P_WSCALE] = master.scale
        for l, link in enumerate((system.forward, system.backward)):
            self._pack_link(L, e, l, link)
        self._pack_operator(L, e, system.operator)
        task = {"reach": L.TASK_REACH, "press": L.TASK_PRESS}.get(
            system_task(self.configs[e]), L.TASK_NONE
        )
        if self.role == "operator" and target is not None:
            pi[L.Q_TASK] = task
        if target is not None:
            flat = np.atleast_1d(np.asarray(target, dtype=float)).ravel()
            if flat.size > 2 or not np.all(np.isfinite(flat)):
                raise ValueError(f"a task target is 1 or 2 finite numbers, actual value: "
                                 f"{target!r}")  # fmt: skip
            pf[L.P_TARGET : L.P_TARGET + flat.size] = flat
        self.acc[e] = 0.0

    def _pack_link(self, L, e: int, l: int, link) -> None:
        f, st, pf, pi = self.F[e], self.I[e], self.PF[e], self.PI[e]
        if type(link).__name__ != "Link":
            raise ValueError(UNSUPPORTED.format(what=f"a wrapped link ({type(link).__name__})"))
        profile = link.profile
        pb = L.P_LINK + l * L.PLINK_W
        p = pf[pb + L.PROF : pb + L.PROF + L.PROFILE_WIDTH]
        if type(profile) is ConstantDelay:
            pi[L.Q_PROF + l] = L.CONSTANT
            p[0] = profile.delay
        elif type(profile) is SinusoidalDelay:
            pi[L.Q_PROF + l] = L.SINUSOID
            p[:4] = (profile.mean, profile.amplitude, profile.omega, profile.phase)
        elif type(profile) is RandomSmoothDelay:
            pi[L.Q_PROF + l] = L.SMOOTH
            terms = profile._terms
            if 4 + 3 * len(terms) > L.PROFILE_WIDTH:
                raise ValueError(
                    f"a smooth random delay of {len(terms)} terms: the batched engine holds at "
                    f"most {(L.PROFILE_WIDTH - 4) // 3}"
                )
            p[:4] = (profile._centre, profile.t_min, profile.t_max, len(terms))
            for i, term in enumerate(terms):
                p[4 + 3 * i : 7 + 3 * i] = term
        elif type(profile) is TriangleDelay:
            pi[L.Q_PROF + l] = L.TRIANGLE
            p[:4] = (profile.t_min, profile._range, profile.rate_max, profile.phase)
        elif type(profile) is TraceDelay:
            pi[L.Q_PROF + l] = L.TRACE
            n = len(profile._times)
            pi[L.Q_TRACE_N + l] = n
            table = self.trace_table[e, l]
            table[:] = 0.0
            table[0, :n] = profile._times
            table[1, :n] = profile._delays
            table[2, : n - 1] = profile._slopes
        else:
            raise ValueError(UNSUPPORTED.format(what=f"a delay profile {type(profile).__name__}"))
        pf[pb + L.BOUND] = link._profile_bound
        pf[pb + L.JITTER] = link.jitter
        fb = L.F_LINK + l * L.LINK_W
        f[fb + L.HORIZON] = -math.inf
        f[fb + L.DELAY] = math.nan
        ib = L.I_LINK + l * L.ILINK_W
        st[ib + L.HELD_STAMP] = -1
        loss = link.loss
        streams = self._streams[e][l]
        streams[0] = streams[1] = None
        if loss is None:
            pi[L.Q_LOSS + l] = L.NO_LOSS
        elif type(loss) is BernoulliLoss:
            pi[L.Q_LOSS + l] = L.BERNOULLI
            pf[pb + L.LOSS] = loss.p
            streams[0] = loss._u
        elif type(loss) is GilbertElliottLoss:
            pi[L.Q_LOSS + l] = L.GILBERT
            pf[pb + L.LOSS : pb + L.LOSS + 4] = (loss.p_gb, loss.p_bg, loss.loss_good,
                                                 loss.loss_bad)  # fmt: skip
            st[ib + L.BAD] = int(loss._bad)
            streams[0] = loss._u
        else:
            raise ValueError(UNSUPPORTED.format(what=f"a loss model {type(loss).__name__}"))
        if link.jitter:
            streams[1] = link._jitter_u
        for stream, uniforms in enumerate(streams):
            if uniforms is not None:  # what is left of the block the generator drew last
                self._feed(e, l, stream, np.fromiter(uniforms._it, dtype=float))

    def _pack_operator(self, L, e: int, operator) -> None:
        pf, pi = self.PF[e], self.PI[e]
        pi[L.Q_N_PH] = 1
        pi[L.Q_N_SEG] = 1
        if operator is None:
            return
        if type(operator) is not ImpedanceOperator:
            raise ValueError(UNSUPPORTED.format(what=f"an operator {type(operator).__name__}"))
        pi[L.Q_OP_ON] = 1
        pi[L.Q_OP_SPACE] = 0 if operator.space == "joint" else 1
        pf[L.P_OP_K : L.P_OP_K + 4] = operator._K
        pf[L.P_OP_B : L.P_OP_B + 4] = operator._B
        pf[L.P_OP_TMAX : L.P_OP_TMAX + 2] = operator._tau_max
        pf[L.P_OP_L : L.P_OP_L + 2] = (operator.params.l1, operator.params.l2)
        if operator._noise_on:
            n = operator._noise_omega.shape[0]
            if n > self.noise_terms:
                raise ValueError(f"operator n_noise={n}: the batch holds {self.noise_terms} "
                                 "(pass the config in capacity=)")  # fmt: skip
            pi[L.Q_NOISE_ON] = 1
            pi[L.Q_NOISE_N] = n
            self.noise[e, :n, 0:2] = operator._noise_omega
            self.noise[e, :n, 2:4] = operator._noise_phase
            pf[L.P_OP_NGAIN : L.P_OP_NGAIN + 2] = operator._noise_gain
        phases = operator.phases
        if len(phases) > L.PHASES:
            raise ValueError(f"{len(phases)} operator phases: the batched engine holds "
                             f"<= {L.PHASES}")  # fmt: skip
        pi[L.Q_N_PH] = len(phases)
        for i, phase in enumerate(phases):
            pf[L.P_PH_START + i] = phase.t_start
            pi[L.Q_PH_RELEASE + i] = phase.kind == "release"
        ref = operator.reference_fn
        segments = [(0.0, ref)]
        if type(ref) is Piecewise:
            segments = list(zip(ref.starts, ref.references, strict=True))
        if len(segments) > L.SEGMENTS:
            raise ValueError(f"{len(segments)} reference segments: the batched engine holds "
                             f"<= {L.SEGMENTS}")  # fmt: skip
        pi[L.Q_N_SEG] = len(segments)
        for i, (start, seg) in enumerate(segments):
            pf[L.P_SEG_START + i] = start
            p = pf[L.P_SEG + 8 * i : L.P_SEG + 8 * i + 8]
            if type(seg) is Hold and seg.value.shape == (2,):
                pi[L.Q_SEG_KIND + i] = L.HOLD
                p[:2] = seg.value
            elif type(seg) is Sinusoid and seg._scalars is not None:
                pi[L.Q_SEG_KIND + i] = L.SINE_REF
                (c1, a1, w1, p1, _), (c2, a2, w2, p2, _) = seg._scalars
                p[:] = (c1, c2, a1, a2, w1, w2, p1, p2)
            elif type(seg) is MinJerk and seg.start.shape == (2,):
                pi[L.Q_SEG_KIND + i] = L.MINJERK
                p[:6] = (*seg.start, *seg.goal, seg.t0, seg.duration)
            else:
                raise ValueError(UNSUPPORTED.format(
                    what=f"an operator reference {type(seg).__name__}"))  # fmt: skip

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
        for e in np.flatnonzero(active & (avail < need).any(axis=(1, 2))):
            for l in range(2):
                for st in range(2):
                    uniforms = self._streams[e][l][st]
                    while uniforms is not None and avail[e, l, st] < need:
                        self._feed(e, l, st, uniforms._rng.random(_BLOCK))
                        avail[e, l, st] += _BLOCK

    # ------------------------------------------------------------------ stepping

    def step(self, n_ticks: int, actions=None, active=None, record: bool = False):
        """Advance the ``active`` envs (default: all) by ``n_ticks`` ticks with the agent's
        ``actions`` (N, 2) N m held over them; returns the recorded ticks (N, n, N_REC) if
        ``record``, else None. Envs that stop keep their status (:meth:`reasons`)."""
        loop = _kernel()
        n_ticks = checks.count("n_ticks", n_ticks)
        active = np.ones(self.n, dtype=bool) if active is None else np.asarray(active, bool)
        if active.shape != (self.n,):
            raise ValueError(f"active must have shape ({self.n},), actual shape {active.shape}")
        if (active & ~self.ready).any():
            raise ValueError(f"envs {np.flatnonzero(active & ~self.ready).tolist()} were never "
                             "reset: call reset() for them first")  # fmt: skip
        if actions is None:
            actions = np.zeros((self.n, 2))
        actions = np.ascontiguousarray(actions, dtype=float)
        if actions.shape != (self.n, 2):
            raise ValueError(f"actions must have shape ({self.n}, 2) (N m), actual shape "
                             f"{actions.shape}")  # fmt: skip
        rec = np.full((self.n, n_ticks, loop.N_REC), np.nan) if record else self._no_rec
        done = 0
        while done < n_ticks:
            chunk = min(_CHUNK, n_ticks - done)
            self._top_up(chunk, active)
            part = np.ascontiguousarray(rec[:, done : done + chunk]) if record else self._no_rec
            loop.run(self.F, self.I, self.PF, self.PI, self.G, self.hist, self.rstamp,
                     self.buf, self.ub, self.lmat, self.noise, self.trace_table, chunk,
                     self.dt, actions, self._role, self._side, active, self.accumulate,
                     self.acc, record, part)  # fmt: skip
            if record:
                rec[:, done : done + chunk] = part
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
        out: list[str | None] = []
        for code, t, value in zip(self.status, self.F[:, loop.F_STATUS_T],
                                  self.F[:, loop.F_STATUS_V], strict=True):  # fmt: skip
            if code == loop.RUNNING:
                out.append(None)
            elif code == loop.UNSTABLE_STATE:
                out.append(metrics.instability(float(value), float(t), self.bound))
            elif code == loop.UNSTABLE_TORQUE:
                out.append(f"unstable: non-finite torque at t = {t:.3f} s")
            elif code == loop.DELAY_RANGE:
                out.append(f"delay at t={t!r} s must be in [0, t_max] s, actual value: {value!r}")
            elif code == loop.DELAY_RATE:
                out.append(f"delay profile violates Assumption 1 (|dT/dt| < 1) at t={t!r} s: "
                           f"t - T(t) went back to {value!r} s")  # fmt: skip
            elif code == loop.OVERFLOW:
                out.append(f"internal error: a link's packet buffer overflowed at t={t!r} s")
            else:
                out.append("internal error: the loss or jitter variates ran out")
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


def system_task(config: TeleopConfig) -> str | None:
    return config.scenario.name if config.scenario.name in ("reach", "press") else None


def batch_series(engine: BatchEngine, n_ticks: int) -> list[dict[str, np.ndarray]]:
    """Run every env of ``engine``, just reset, for ``n_ticks`` and return the runner's series
    of each (``runner._record``'s names and NaN rules), for
    :func:`teleop_gym.runner.summarize_series`."""
    if (engine.ticks != 0).any():
        raise ValueError("batch_series records from the start of an episode: reset every env")
    loop = _kernel()
    rec = engine.step(n_ticks, record=True)
    col = {name: i for i, name in enumerate(loop.REC_COLUMNS)}
    out = []
    for e in range(engine.n):
        r = rec[e]
        code = int(engine.status[e])
        played = int(engine.ticks[e])
        if code != loop.RUNNING:  # the runner's rule: NaN from the first tick not played
            r[played:] = np.nan  # (the tick that crossed |X|'s bound was played and is kept)
        series = {"t": r[:, col["t"]].copy()}
        for name in ("q_m", "dq_m", "q_s", "dq_s", "tau_op", "tau_env", "tau_m", "tau_s"):
            series[name] = r[:, [col[name + "1"], col[name + "2"]]].copy()
        series["z_md"] = r[:, col["z_md1"] : col["z_md4"] + 1].copy()
        series["z_sd"] = r[:, col["z_sd1"] : col["z_sd4"] + 1].copy()
        if engine.PI[e, loop.Q_KIND] == loop.PREDICTIVE:
            series["zhat"] = r[:, col["zhat1"] : col["zhat8"] + 1].copy()
        for name in ("age_m", "age_s", "delay_forward", "delay_backward"):
            series[name] = r[:, col[name]].copy()
        out.append(series)
    return out


# ---------------------------------------------------------------------- helpers


def _count(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"num_envs must be an int >= 1, actual value: {n!r}")
    return int(n)


def _refuse_unsupported(config: TeleopConfig) -> None:
    """The engine's refusals that a config alone decides: faults, a controller not by name."""
    if config.faults:
        raise ValueError(UNSUPPORTED.format(what=f"a config with faults ({config.faults!r})"))
    spec = config.controller
    if not isinstance(spec, str):
        raise ValueError(UNSUPPORTED.format(what=f"the controller {spec!r}"))


def _system(config: TeleopConfig):
    """The per-env system the engine copies an env from (numpy plant, no faults)."""
    _refuse_unsupported(config)
    return build_system(config.replace(backend="numpy", gui=False), operator=None)


def _kind(loop, master, slave) -> int:
    for cls, kind in ((PredictivePDHalf, loop.PREDICTIVE), (PDHalf, loop.PD),
                      (WaveHalf, loop.WAVE), (PDDampingHalf, loop.PD_DAMPING),
                      (TDPAHalf, loop.TDPA), (WaveIntegralHalf, loop.WAVE_INT)):  # fmt: skip
        if type(master) is cls and type(slave) is cls:
            return kind
    if type(master) is SmithMasterHalf and type(slave) is SmithSlaveHalf:
        return loop.SMITH
    raise ValueError(UNSUPPORTED.format(what=f"the halves {master!r}, {slave!r}"))


def _limits() -> list[float]:
    from .arm import JOINT_LIMITS

    return [*JOINT_LIMITS[0], *JOINT_LIMITS[1]]


def _sizes(config: TeleopConfig) -> tuple[int, int, int, int]:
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
