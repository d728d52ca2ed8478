# Two agents, two policies: independent PPO on the master and the slave, against predictive PD.
"""Issue 34's example: master and slave as two learners of one delayed teleoperator.

    python -m baselines.two_agents --smoke        # CI size: one case, one seed, 1 s episodes
    python -m baselines.two_agents                # the full run: cases 1.1 and 1.2, seeds 0-2
    python -m baselines.two_agents --engine       # train on the batched engine instead

Each agent of :func:`teleop_gym.multiagent.parallel_vector_env` (``action="residual"``: a
torque added to its predictive PD half, at most ``max_residual`` = (1.0, 0.5) N m) has its own
policy, value function, observation normaliser and optimiser: independent PPO (IPPO), written
out in the manner of CleanRL's ``ppo_continuous_action.py``. Each learner sees only its own
side's observation (its measurements, the newest packet it received, its half's state) and
its own reward (the shared coordination and force terms plus its own action cost); neither
sees the other's observation, action or parameters, during training or at execution.

``--engine`` trains on :func:`teleop_gym.multiagent.engine_parallel_vector_env` instead: the
same envs on the batched engine (equal to the per-env path step by step to 1e-9, the float32
observations to their rounding, not bit for bit, so a training run's numbers differ from the
per-env run's after the first rounding), many times faster per agent step (docs/multiagent.md);
``--num-envs`` sets the envs per rollout (``--n-steps`` and ``--minibatches`` the rest of its
batch). The shipped ``two_agents.*`` results were made on the per-env path (the default);
``two_agents_engine.*`` is the larger budget on the engine, from ``--engine --num-envs 64
--minibatches 32 --timesteps 524288 --name two_agents_engine --plot``.

After training, each pair of policies runs at 1 kHz inside the controller
(:func:`teleop_gym.multiagent.agent_controller`) through :func:`teleop_gym.runner.run_config`,
the runner of the benchmark, on held-out evaluation seeds, beside predictive PD alone on the
same seeds: same scenario, same delay (the paper's case 1, ``0.25 + 0.1 sin t`` s), same
operator noise (0.02 N m, the benchmark's seeds >= 1), on the analytic plant the policies
were trained on. The change is paired (the pair of policies minus predictive PD, same
evaluation seed), averaged over evaluation seeds per training seed, and reported with a 95 %
Student's t interval over the training seeds: ``wins`` when the whole interval lies below 0,
``loses`` when above, else ``tie``.

The full mode writes ``baselines/results/two_agents.csv`` (every evaluation episode),
``two_agents.json`` (the command, settings, timings, versions and the summary),
``two_agents_curves.csv`` (training returns), ``two_agents.md`` (the table) and the table
between the ``two-agents-table`` markers of ``docs/multiagent.md``. ``--name NAME`` writes
``NAME.csv``, ``NAME.json``, ``NAME_curves.csv``, ``NAME.md`` and the table between the
page's ``NAME`` markers instead (``two_agents_engine``: ``two-agents-engine-table``);
``--plot`` also draws ``NAME_curves.png``. ``--out DIR`` writes elsewhere and leaves the page
alone.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import multiprocessing
import platform
import shlex
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .common import RESULTS

PAGE = Path(__file__).resolve().parent.parent / "docs" / "multiagent.md"
NAME = "two_agents"  # the shipped per-env run's results name


def markers(name: str = NAME) -> tuple[str, str]:
    """The page's markers of results ``name``: ``two-agents-table`` for the shipped run,
    ``two-agents-engine-table`` for ``two_agents_engine``."""
    tag = name.replace("_", "-")
    return (f"<!-- {tag}-table:start -->", f"<!-- {tag}-table:end -->")


MARKERS = markers()
AGENTS = ("master", "slave")
METRICS = (
    "rms_coordination_error",
    "final_coordination_error",
    "static_force_reflection_error",
    "rms_force_error_contact",
)
LABELS = {
    "rms_coordination_error": "RMS coordination error (rad)",
    "final_coordination_error": "final coordination error (rad)",
    "static_force_reflection_error": "static force reflection error (1)",
    "rms_force_error_contact": "RMS force error in contact (N m)",
}
# the metrics of each case (case 1.1 has no contact)
CASE_METRICS = {
    "case1.1": ("rms_coordination_error", "final_coordination_error"),
    "case1.2": METRICS,
}


@dataclass
class Settings:
    """One run's knobs; ``--smoke`` and the full mode differ only here."""

    cases: tuple[str, ...] = ("case1.1", "case1.2")
    seeds: tuple[int, ...] = (0, 1, 2)
    timesteps: int = 40_960  # agent steps per agent and training seed (20 PPO iterations)
    # 2 envs x 1024 steps: 2048 transitions per agent and update. The envs of a vector run
    # their protocols in step (same length, same start), so a batch covers n_steps of the
    # 35-42 s protocol: 1024 steps (10.2 s) rather than 8 x 256 (2.6 s, one phase)
    num_envs: int = 2
    n_steps: int = 1024
    epochs: int = 10
    minibatches: int = 4
    learning_rate: float = 3e-4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -1.0  # exploration noise 0.37 of the unit action at the start
    hidden: int = 64
    operator_noise: float = 0.02  # N m, the scripted operator's torque noise
    duration: float | None = None  # s; None: the scenario's (35 s, 42 s)
    eval_seeds: tuple[int, ...] = (1000, 1001, 1002)
    eval_duration: float | None = None
    workers: int = 2
    progress: bool = True  # one line per PPO iteration on stderr
    engine: bool = False  # train on engine_parallel_vector_env (the batched engine)
    env_kwargs: dict[str, Any] = field(default_factory=lambda: {"backend": "numpy"})


SMOKE = Settings(
    cases=("case1.1",),
    seeds=(0,),
    timesteps=256,
    num_envs=2,
    n_steps=64,
    epochs=2,
    minibatches=2,
    duration=1.0,
    eval_seeds=(1000,),
    eval_duration=1.0,
    workers=1,
    progress=False,
)


# ---------------------------------------------------------------------------- PPO (CleanRL)


class RunningMeanStd:
    """Running mean and variance of a stream of batches (Chan et al.), as Gymnasium's."""

    def __init__(self, shape: tuple[int, ...]) -> None:
        self.mean = np.zeros(shape)
        self.var = np.ones(shape)
        self.count = 1e-4

    def update(self, x: np.ndarray) -> None:
        mean, var, n = x.mean(axis=0), x.var(axis=0), x.shape[0]
        delta, total = mean - self.mean, self.count + n
        self.mean = self.mean + delta * n / total
        m2 = self.var * self.count + var * n + delta**2 * self.count * n / total
        self.var, self.count = m2 / total, total


def _make_learner(obs_size: int, s: Settings):
    """One agent's actor-critic (CleanRL's ``Agent``): separate 2-layer tanh MLPs, a
    state-independent log standard deviation; the last actor layer starts near 0, so the pair
    of policies starts as predictive PD with exploration noise."""
    import torch
    from torch import nn

    def layer(i: int, o: int, std: float = math.sqrt(2)) -> nn.Linear:
        lin = nn.Linear(i, o)
        nn.init.orthogonal_(lin.weight, std)
        nn.init.constant_(lin.bias, 0.0)
        return lin

    class Learner(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            h = s.hidden
            self.critic = nn.Sequential(
                layer(obs_size, h), nn.Tanh(), layer(h, h), nn.Tanh(), layer(h, 1, 1.0)
            )
            self.actor = nn.Sequential(
                layer(obs_size, h), nn.Tanh(), layer(h, h), nn.Tanh(), layer(h, 2, 0.01)
            )
            self.log_std = nn.Parameter(torch.full((1, 2), s.log_std_init))

        def value(self, x):
            return self.critic(x).squeeze(-1)

        def act(self, x, action=None):
            mean = self.actor(x)
            dist = torch.distributions.Normal(mean, self.log_std.expand_as(mean).exp())
            if action is None:
                action = dist.sample()
            return action, dist.log_prob(action).sum(-1), dist.entropy().sum(-1), self.value(x)

    return Learner()


class Agent:
    """One independent learner: its network, optimiser, observation and reward normalisers."""

    def __init__(self, name: str, obs_size: int, s: Settings, num_envs: int) -> None:
        import torch

        self.name, self.s = name, s
        self.net = _make_learner(obs_size, s)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=s.learning_rate, eps=1e-5)
        self.obs_rms = RunningMeanStd((obs_size,))
        self.ret_rms = RunningMeanStd(())
        self.returns = np.zeros(num_envs)  # discounted returns, for the reward scale

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + 1e-8), -10, 10)

    def scale_rewards(self, reward: np.ndarray, ended: np.ndarray) -> np.ndarray:
        """Gymnasium's ``NormalizeReward``: rewards over the std of the discounted return."""
        self.returns = self.returns * self.s.gamma * (1 - ended) + reward
        self.ret_rms.update(self.returns)
        return reward / math.sqrt(self.ret_rms.var + 1e-8)

    def policy(self):
        """The deterministic policy ``obs -> action`` (the mean, clipped), normaliser frozen."""
        import torch

        mean, std = self.obs_rms.mean.copy(), np.sqrt(self.obs_rms.var + 1e-8)
        actor = self.net.actor

        def act(obs: np.ndarray) -> np.ndarray:
            x = np.clip((np.asarray(obs, dtype=np.float64) - mean) / std, -10, 10)
            with torch.no_grad():
                a = actor(torch.as_tensor(x, dtype=torch.float32)[None])[0].numpy()
            return np.clip(a.astype(np.float64), -1.0, 1.0)

        return act

    def update(self, buf: dict[str, Any], progress: float) -> dict[str, float]:
        """PPO's clipped update over one rollout (invalid autoreset steps masked out)."""
        import torch

        s = self.s
        for group in self.opt.param_groups:  # CleanRL's linear annealing
            group["lr"] = (1.0 - progress) * s.learning_rate
        valid = buf["valid"].reshape(-1)
        keep = np.flatnonzero(valid)
        obs = torch.as_tensor(
            buf["obs"].reshape(-1, buf["obs"].shape[-1])[keep], dtype=torch.float32
        )
        act = torch.as_tensor(buf["actions"].reshape(-1, 2)[keep], dtype=torch.float32)
        old_logp = torch.as_tensor(buf["logp"].reshape(-1)[keep], dtype=torch.float32)
        adv = torch.as_tensor(buf["advantages"].reshape(-1)[keep], dtype=torch.float32)
        ret = torch.as_tensor(buf["returns"].reshape(-1)[keep], dtype=torch.float32)
        n = len(keep)
        size = max(1, n // s.minibatches)
        gen = torch.Generator().manual_seed(int(buf["seed"]))
        stats = {"policy_loss": 0.0, "value_loss": 0.0, "approx_kl": 0.0}
        for _ in range(s.epochs):
            order = torch.randperm(n, generator=gen)
            for start in range(0, n, size):
                idx = order[start : start + size]
                _, logp, _, value = self.net.act(obs[idx], act[idx])
                ratio = (logp - old_logp[idx]).exp()
                a = adv[idx]
                a = (a - a.mean()) / (a.std() + 1e-8) if len(idx) > 1 else a
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - s.clip, 1 + s.clip)).mean()
                v_loss = 0.5 * ((value - ret[idx]) ** 2).mean()
                loss = pg + s.vf_coef * v_loss
                self.opt.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.net.parameters(), s.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    stats["approx_kl"] = float(((ratio - 1) - (logp - old_logp[idx])).mean())
                stats["policy_loss"], stats["value_loss"] = (
                    float(pg.detach()),
                    float(v_loss.detach()),
                )
        return stats


def train(case: str, seed: int, s: Settings) -> tuple[dict[str, Agent], list[dict], float]:
    """Independent PPO of both agents on ``case``; returns the learners, the learning curve
    (one row per iteration) and the training time (s)."""
    import torch

    from teleop_gym.multiagent import engine_parallel_vector_env, parallel_vector_env

    torch.manual_seed(seed)
    torch.set_num_threads(1)
    if s.engine:  # one job per process: the engine's prange on one thread, as torch's
        import numba

        numba.set_num_threads(1)
    rng = np.random.default_rng(seed)
    kwargs = dict(s.env_kwargs, scenario=case, operator_noise=s.operator_noise)
    if s.duration is not None:
        kwargs["duration"] = s.duration
    make = engine_parallel_vector_env if s.engine else parallel_vector_env
    venv = make(s.num_envs, **kwargs)
    n, T = s.num_envs, s.n_steps
    sizes = {a: venv.observation_space(a).shape[0] for a in AGENTS}
    agents = {a: Agent(a, sizes[a], s, n) for a in AGENTS}
    start = time.perf_counter()
    obs, _ = venv.reset(seed=10_000 * seed)  # training seeds; evaluation uses s.eval_seeds
    prev_done = np.zeros(n, dtype=bool)  # the env resets at the next step (NEXT_STEP)
    iterations = max(1, s.timesteps // (n * T))
    curve = []
    for it in range(iterations):
        bufs = {
            a: {
                k: np.zeros((T, n, *shape))
                for k, shape in (
                    ("obs", (sizes[a],)),
                    ("actions", (2,)),
                    ("logp", ()),
                    ("values", ()),
                    ("rewards", ()),
                )
            }
            for a in AGENTS
        }
        ended = np.zeros((T, n), dtype=bool)
        valid = np.zeros((T, n), dtype=bool)
        raw_rewards = {a: [] for a in AGENTS}
        for t in range(T):
            actions = {}
            for a, agent in agents.items():
                if not prev_done.all():
                    agent.obs_rms.update(obs[a][~prev_done])
                x = agent.normalize(obs[a])
                with torch.no_grad():
                    act, logp, _, value = agent.net.act(torch.as_tensor(x, dtype=torch.float32))
                b = bufs[a]
                b["obs"][t], b["actions"][t] = x, act.numpy()
                b["logp"][t], b["values"][t] = logp.numpy(), value.numpy()
                actions[a] = np.clip(act.numpy().astype(np.float64), -1.0, 1.0)
            valid[t] = ~prev_done
            obs, rewards, term, trunc, _ = venv.step(actions)
            done = term["master"] | trunc["master"]
            for a, agent in agents.items():
                r = agent.scale_rewards(rewards[a], done | prev_done)
                boot = trunc[a] & ~term[a]
                if boot.any():  # a time limit is no terminal state: bootstrap its value
                    with torch.no_grad():
                        x = torch.as_tensor(agent.normalize(obs[a][boot]), dtype=torch.float32)
                        r[boot] += s.gamma * agent.net.value(x).numpy()
                bufs[a]["rewards"][t] = r
                raw_rewards[a].append(rewards[a][~prev_done])
            ended[t] = done | prev_done  # the autoreset step ends its own transition too
            prev_done = done
        for a, agent in agents.items():
            b = bufs[a]
            with torch.no_grad():
                last = agent.net.value(
                    torch.as_tensor(agent.normalize(obs[a]), dtype=torch.float32)
                ).numpy()
            adv = np.zeros((T, n))
            gae = np.zeros(n)
            for t in reversed(range(T)):
                nxt = last if t == T - 1 else b["values"][t + 1]
                live = 1.0 - ended[t]
                delta = b["rewards"][t] + s.gamma * nxt * live - b["values"][t]
                gae = delta + s.gamma * s.gae_lambda * live * gae
                adv[t] = gae
            b.update(
                advantages=adv, returns=adv + b["values"], valid=valid, seed=rng.integers(2**31)
            )
            stats = agent.update(b, it / iterations)
            mean_reward = float(np.concatenate(raw_rewards[a]).mean())
            curve.append(
                {
                    "case": case,
                    "seed": seed,
                    "iteration": it + 1,
                    "timesteps": (it + 1) * n * T,
                    "agent": a,
                    "mean_step_reward": mean_reward,
                    "log_std": float(agent.net.log_std.detach().mean()),
                    **stats,
                }
            )
        if s.progress:
            rewards_now = ", ".join(f"{c['agent']} {c['mean_step_reward']:.4f}" for c in curve[-2:])
            print(
                f"[{case} seed {seed}] iteration {it + 1}/{iterations}, "
                f"{time.perf_counter() - start:.0f} s: mean step reward {rewards_now}",
                file=sys.stderr,
                flush=True,
            )
    venv.close()
    return agents, curve, time.perf_counter() - start


# ---------------------------------------------------------------------------- evaluation


def evaluate(case: str, agents: dict[str, Agent] | None, s: Settings, seed: int) -> dict:
    """One held-out episode of ``case`` through the benchmark's runner: the pair of trained
    policies inside predictive PD's halves (``agents``), or predictive PD alone (None)."""
    from teleop_gym.channel import make_channel
    from teleop_gym.config import TeleopConfig
    from teleop_gym.multiagent import agent_controller
    from teleop_gym.runner import run_config

    kwargs = {k: v for k, v in s.env_kwargs.items() if k in ("backend",)}
    config = TeleopConfig.make(
        case, operator_noise=s.operator_noise, duration=s.eval_duration, **kwargs
    )
    base = config.make_controller(make_channel(config.delay, dt=config.dt))
    if agents is None:
        # the reference's own halves on the same (Python) path as the policies'
        controller = base
    else:
        policies = {a: agents[a].policy() for a in AGENTS}
        controller = agent_controller(
            base, policies, "residual", ticks_per_action=10, name="predictive_pd+ippo"
        )
    result = run_config(config.replace(controller=controller), seed, delay_free_partner=False)
    m = result.metrics
    return {k: float(m[k]) if m.get(k) is not None else math.nan for k in METRICS} | {
        "stable": bool(m["stable"])
    }


def job(case: str, seed: int | None, s: Settings) -> dict:
    """Train one seed on one case and evaluate its pair of policies on the evaluation seeds;
    with ``seed`` None, evaluate predictive PD alone on them (once per case: it learns nothing)."""
    agents, curve, train_s = (None, [], 0.0) if seed is None else train(case, seed, s)
    start = time.perf_counter()
    name = "predictive_pd" if seed is None else "predictive_pd+ippo"
    rows = [
        {
            "case": case,
            "train_seed": -1 if seed is None else seed,
            "eval_seed": eval_seed,
            "controller": name,
            **evaluate(case, agents, s, eval_seed),
        }
        for eval_seed in s.eval_seeds
    ]
    return {"rows": rows, "curve": curve, "train_s": train_s, "eval_s": time.perf_counter() - start}


def _job(args) -> dict:
    return job(*args)


# ---------------------------------------------------------------------------- report


# below these reference levels a change is reported in the metric's unit, not in % (the
# study's rule, baselines.study.NEAR_ZERO): predictive PD's final error is about 4e-6 rad
NEAR_ZERO = {"final_coordination_error": 1e-3}
UNITS = {
    "rms_coordination_error": "rad",
    "final_coordination_error": "rad",
    "static_force_reflection_error": "1",
    "rms_force_error_contact": "N m",
}


def summarize(rows: list[dict], s: Settings) -> list[dict]:
    """Per case and metric: predictive PD's mean with its 95 % CI over the evaluation seeds,
    the learned pair's mean with its 95 % CI over training seeds (each the mean over the
    evaluation seeds), the paired change (pair minus predictive PD, same evaluation seed) per
    training seed in % of predictive PD (in the metric's unit where predictive PD is below
    :data:`NEAR_ZERO`) with its CI, how many training seeds are better and worse, and the
    verdict: ``wins`` when the CI lies below 0, ``loses`` when above, else ``tie``."""
    from benchmarks.stats import interval

    out = []
    for case in s.cases:
        for metric in CASE_METRICS[case]:
            base = {
                int(r["eval_seed"]): float(r[metric])
                for r in rows
                if r["case"] == case and r["controller"] == "predictive_pd"
            }
            rm, rlo, rhi, _ = interval([v for v in base.values() if math.isfinite(v)])
            relative = not (metric in NEAR_ZERO and abs(rm) < NEAR_ZERO[metric])
            learned, change = [], []
            for seed in s.seeds:
                pol = {
                    int(r["eval_seed"]): float(r[metric])
                    for r in rows
                    if r["case"] == case
                    and int(r["train_seed"]) == seed
                    and r["controller"] != "predictive_pd"
                }
                pairs = [
                    (pol[e], base[e])
                    for e in pol
                    if e in base and math.isfinite(pol[e]) and math.isfinite(base[e])
                ]
                if not pairs:
                    continue
                p, b = np.mean([x for x, _ in pairs]), np.mean([y for _, y in pairs])
                learned.append(float(p))
                change.append(float(100.0 * (p - b) / b) if relative else float(p - b))
            lm, llo, lhi, _ = interval(learned)
            cm, clo, chi, nseeds = interval(change)
            if math.isfinite(clo):
                verdict = "wins" if chi < 0 else "loses" if clo > 0 else "tie"
            else:
                verdict = "undecided"
            out.append(
                {
                    "case": case,
                    "metric": metric,
                    "training_seeds": nseeds,
                    "eval_seeds": len(base),
                    "predictive_pd_mean": rm,
                    "predictive_pd_ci_low": rlo,
                    "predictive_pd_ci_high": rhi,
                    "ippo_mean": lm,
                    "ippo_ci_low": llo,
                    "ippo_ci_high": lhi,
                    "change": cm,
                    "change_ci_low": clo,
                    "change_ci_high": chi,
                    "change_unit": "%" if relative else UNITS[metric],
                    "seeds_better": sum(c < 0 for c in change),
                    "seeds_worse": sum(c > 0 for c in change),
                    "verdict": verdict,
                }
            )
    return out


def _g(x: float) -> str:
    return "–" if not math.isfinite(x) else f"{x:.3g}"


def _change(r: dict) -> str:
    if not math.isfinite(r["change"]):
        return "–"
    if r["change_unit"] == "%":
        text = f"{r['change']:+.1f} %"
        low, high = f"{r['change_ci_low']:+.1f}", f"{r['change_ci_high']:+.1f}"
    else:
        text = f"{r['change']:+.2g} {r['change_unit']}"
        low, high = f"{r['change_ci_low']:+.2g}", f"{r['change_ci_high']:+.2g}"
    if not math.isfinite(r["change_ci_low"]):
        return text
    return f"{text} [{low}, {high}]"


def _engine_text(s: dict) -> str:
    if not s.get("engine"):
        return ""
    return (
        f", trained on the batched engine ({s['num_envs']} envs x {s['n_steps']} steps per "
        f"PPO iteration, {s['minibatches']} minibatches x {s['epochs']} epochs)"
    )


def table(summary: list[dict], report: dict) -> str:
    s = report["settings"]
    lines = [
        f"Generated by `{report['command']}` from its episodes: "
        "independent PPO, one policy per agent, residual torques on predictive PD's halves "
        f"(at most (1.0, 0.5) N m), {s['timesteps']} agent steps per agent and training seed, "
        f"{len(s['seeds'])} training seeds per case; each pair played by the benchmark's runner "
        f"on {len(s['eval_seeds'])} held-out seeds ({', '.join(map(str, s['eval_seeds']))}) "
        f"beside predictive PD alone on the same seeds; operator noise {s['operator_noise']} "
        f"N m, numpy plant{_engine_text(s)}; "
        f"{report['wall_s'] / 60:.1f} min wall on {s['workers']} "
        f"process{'es' if s['workers'] != 1 else ''}. Predictive "
        "PD: mean [95 % CI over the evaluation seeds]; two learned agents: mean [95 % CI over "
        "training seeds]; change: paired by evaluation seed, in % of predictive PD (in the "
        "metric's unit where predictive PD is near 0), mean [95 % CI over training seeds]; "
        "'wins' / 'loses' when the interval excludes 0, else 'tie'.",
        "",
        "| case | metric | predictive PD | two learned agents | change | seeds better / worse "
        "| verdict |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for r in summary:
        lines.append(
            f"| {r['case']} | {LABELS[r['metric']]} | {_g(r['predictive_pd_mean'])} "
            f"[{_g(r['predictive_pd_ci_low'])}, {_g(r['predictive_pd_ci_high'])}] | "
            f"{_g(r['ippo_mean'])} [{_g(r['ippo_ci_low'])}, {_g(r['ippo_ci_high'])}] | "
            f"{_change(r)} | {r['seeds_better']} / {r['seeds_worse']} | {r['verdict']} |"
        )
    lines += ["", f"Evaluation episodes that ended unstable: {report['unstable_episodes']}."]
    return "\n".join(lines) + "\n"


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("teleop_gym", "torch", "numpy", "gymnasium", "pettingzoo"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def write(out: Path, result: dict, s: Settings, command: str, name: str = NAME) -> None:
    """The run's episodes, learning curves and card (``{name}.json``, without summary)."""
    out.mkdir(parents=True, exist_ok=True)
    _write_csv(out / f"{name}.csv", result["rows"])
    _write_csv(out / f"{name}_curves.csv", result["curve"])
    card = {
        "command": command,
        "settings": asdict(s),
        "wall_s": result["wall_s"],
        "train_s": result["train_s"],
        "eval_s": result["eval_s"],
        "versions": _versions(),
        "date": time.strftime("%Y-%m-%d"),
    }
    (out / f"{name}.json").write_text(json.dumps(card, indent=2) + "\n")


def report(out: Path, page: Path | None, command: str, name: str = NAME) -> tuple[list[dict], str]:
    """The summary and table from ``out``'s episodes: into ``{name}.json``, ``{name}.md`` and,
    if ``page`` is given, between its :func:`markers` of ``name``."""
    card = json.loads((out / f"{name}.json").read_text())
    with open(out / f"{name}.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    known = {f.name for f in fields(Settings)}
    settings = {k: tuple(v) if isinstance(v, list) else v for k, v in card["settings"].items()}
    s = Settings(**{k: v for k, v in settings.items() if k in known})
    summary = summarize(rows, s)
    card["report_command"] = command
    card["unstable_episodes"] = sum(r["stable"] != "True" for r in rows)
    card["summary"] = summary
    (out / f"{name}.json").write_text(json.dumps(card, indent=2) + "\n")
    text = table(summary, card)
    (out / f"{name}.md").write_text("# Two learned agents against predictive PD\n\n" + text)
    if page is not None and page.is_file():
        doc = page.read_text()
        start, end = markers(name)
        if start in doc and end in doc:
            head, rest = doc.split(start, 1)
            _, tail = rest.split(end, 1)
            page.write_text(f"{head}{start}\n{text}{end}{tail}")
    return summary, text


def plot(out: Path, name: str = NAME) -> Path | None:
    """``{name}_curves.png``: each agent's mean step reward per PPO iteration, one line per
    case and training seed (None without matplotlib)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    with open(out / f"{name}_curves.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    cases = sorted({r["case"] for r in rows})
    fig, axes = plt.subplots(
        1, len(cases), figsize=(4.5 * len(cases), 3.2), squeeze=False, sharey=False
    )
    for ax, case in zip(axes[0], cases, strict=True):
        for seed in sorted({r["seed"] for r in rows if r["case"] == case}):
            for agent, style in zip(AGENTS, ("-", "--"), strict=True):
                pts = [
                    (int(r["timesteps"]), float(r["mean_step_reward"]))
                    for r in rows
                    if r["case"] == case and r["seed"] == seed and r["agent"] == agent
                ]
                ax.plot(*zip(*pts, strict=True), style, label=f"seed {seed} {agent}")
        ax.set_title(case)
        ax.set_xlabel("agent steps per agent")
        ax.set_ylabel("mean step reward")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=6)
    fig.tight_layout()
    path = out / f"{name}_curves.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def run(s: Settings) -> dict:
    start = time.perf_counter()
    # the training jobs first (the longest), then predictive PD alone once per case
    tasks = [(case, seed, s) for case in s.cases for seed in s.seeds]
    tasks += [(case, None, s) for case in s.cases]
    if s.workers > 1 and len(tasks) > 1:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(min(s.workers, len(tasks))) as pool:
            done = pool.map(_job, tasks, chunksize=1)
    else:
        done = [_job(t) for t in tasks]
    return {
        "rows": [r for d in done for r in d["rows"]],
        "curve": [c for d in done for c in d["curve"]],
        "train_s": {
            f"{c}/{sd}": d["train_s"]
            for (c, sd, _), d in zip(tasks, done, strict=True)
            if sd is not None
        },
        "eval_s": {
            f"{c}/{'predictive_pd' if sd is None else sd}": d["eval_s"]
            for (c, sd, _), d in zip(tasks, done, strict=True)
        },
        "wall_s": time.perf_counter() - start,
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        prog="python -m baselines.two_agents",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--smoke", action="store_true", help="CI size: seconds, not minutes")
    parser.add_argument("--cases", nargs="+", choices=sorted(CASE_METRICS))
    parser.add_argument("--seeds", nargs="+", type=int)
    parser.add_argument("--timesteps", type=int, help="agent steps per agent and seed")
    parser.add_argument("--workers", type=int, help="processes (one job per case and seed)")
    parser.add_argument(
        "--engine",
        action="store_true",
        help="train on the batched engine (engine_parallel_vector_env), not the per-env path",
    )
    parser.add_argument("--num-envs", type=int, help="envs per PPO rollout")
    parser.add_argument("--n-steps", type=int, help="steps per env and PPO rollout")
    parser.add_argument("--minibatches", type=int, help="minibatches per PPO epoch")
    parser.add_argument(
        "--name",
        default=NAME,
        help="results name: NAME.csv, NAME.json, NAME.md, NAME_curves.csv and the page's "
        "NAME table markers (default two_agents, the shipped per-env run)",
    )
    parser.add_argument(
        "--plot", action="store_true", help="also draw NAME_curves.png (matplotlib)"
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="rebuild the summary and tables from the episodes in --out (no training)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        help="results folder (default baselines/results; elsewhere the documentation page "
        "is left alone)",
    )
    args = parser.parse_args(argv)
    words = list(sys.argv[1:] if argv is None else argv)
    command = " ".join(["python -m baselines.two_agents", *map(shlex.quote, words)])
    out = args.out if args.out is not None else RESULTS
    page = PAGE if (args.out is None and not args.smoke) else None
    if args.report_only:
        summary, text = report(out, page, command, args.name)
        if args.plot:
            plot(out, args.name)
        print(text)
        return {"summary": summary}
    if args.smoke and args.out is None:
        raise SystemExit("--smoke writes CI-sized results: give --out DIR (not the shipped ones)")
    s = SMOKE if args.smoke else Settings()
    changes = {
        k: tuple(v) if isinstance(v, list) else v
        for k, v in (
            ("cases", args.cases),
            ("seeds", args.seeds),
            ("timesteps", args.timesteps),
            ("workers", args.workers),
            ("engine", args.engine or None),
            ("num_envs", args.num_envs),
            ("n_steps", args.n_steps),
            ("minibatches", args.minibatches),
        )
        if v is not None
    }
    if changes:
        s = Settings(**{**asdict(s), **changes})
    for key in ("timesteps", "workers", "num_envs", "n_steps", "minibatches"):
        if getattr(s, key) < 1:
            flag = key.replace("_", "-")
            raise SystemExit(f"--{flag} must be >= 1, actual value: {getattr(s, key)!r}")
    if not args.name.isidentifier():
        raise SystemExit(f"--name must be a plain name, actual value: {args.name!r}")
    result = run(s)
    write(out, result, s, command, args.name)
    summary, text = report(out, page, command, args.name)
    if args.plot:
        plot(out, args.name)
    print(text)
    print(f"wall {result['wall_s']:.1f} s; results in {out}")
    return {**result, "summary": summary}


if __name__ == "__main__":
    main()
