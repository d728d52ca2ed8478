# Offline data: reference-controller rollouts as a Minari dataset, and behaviour cloning from it.
"""Record the reference controller as a Minari dataset, clone it, evaluate the clone.

    python -m baselines.offline                 # record, train, evaluate (about 4 minutes)
    python -m baselines.offline --stage record --episodes 10

Three stages (``--stage``, default all):

1. **record**: ``--episodes`` rollouts of the reference controller (``--controller``, default
   predictive PD) on ``--scenario`` with operator noise, seeds from ``--seed-start``, as the
   Minari dataset ``--dataset-id`` under ``--data-dir`` (``MINARI_DATASETS_PATH``). The env
   runs the reference (role ``residual``, one 1 ms tick per step) and each step's action is
   the chosen side's own torque that tick, scaled as the ``controller`` role's action
   (``tau / max_torque``): the dataset holds what a policy in the ``controller`` role must
   output. By default the rollouts are DART's (``--perturb``): the residual is a random
   low-pass torque (:class:`Perturbation`), so the data also holds how the reference pulls
   the arm back from where a clone's small errors take it; ``--perturb 0`` records the
   reference alone (plain behaviour cloning, whose clone drifts away in closed loop).
   Observations are that side's view (the same layout in both roles); rewards the env's;
   infos the step's delays, torques, coordination error and reward terms.
2. **train**: behaviour cloning, an MLP (64, 64, tanh) regressing the action on the
   observation standardised by the dataset's mean and std (mean squared error, Adam,
   ``--epochs``; the action over its std as the target), with 10 % of the episodes held out
   for validation (the MSE reported is of the standardised action); saved as a
   ``torch.save`` file with its card (command, dataset, seed, epochs, losses, versions, time).
3. **evaluate**: the clone in the ``controller`` role on that side, against the reference on
   the same held-out seeds (from 1000), on the numpy plant it was recorded on and on
   PyBullet, with the benchmark's metrics (rows of ``paper_cases.csv``) and the paired
   change per metric; writes ``results/offline.csv`` and ``results/offline.md`` (for
   another dataset than the default, ``results/offline_<dataset name>.csv`` and ``.md``).

Minari is the optional extra ``offline`` (``pip install -e ".[offline]"``, Python >= 3.11).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from teleop_gym import checks

from .common import MODELS, RESULTS, versions
from .policies import NO_LIMIT

DATA_DIR = Path("baselines/data")
# DART's perturbation of the recorded side (N m per joint): on case 1.1 the slave's own
# torque is small (std 0.018 / 0.009 N m), and a perturbation of that size (0.02, 0.01) left
# the slave's states as they were (their stds the same to 3 digits) and the clone as bad as
# without it (3.6 rad RMS coordination error); at (0.2, 0.1) the clone tracks (0.116 rad
# against the reference's 0.114)
PERTURB_STD = (0.2, 0.1)
PERTURB_TIME = 0.2  # s, its correlation time
PERTURB_BOUND = 4.0  # the perturbation is bounded at this many stds (the residual's scale)
OFFLINE_MODELS = MODELS / "offline"
INFO_KEYS = ("t", "delay_forward", "delay_backward", "coordination_error")
INFO_VECTORS = ("tau_m_ref", "tau_s_ref", "tau_op", "tau_env")
METRICS = ("rms_coordination_error", "final_coordination_error", "rms_delay_free_deviation",
           "rms_position_error_free")  # fmt: skip


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m baselines.offline", description=__doc__.split("\n")[0]
    )
    p.add_argument("--stage", nargs="*", default=["record", "train", "evaluate"],
                   choices=["record", "train", "evaluate"])  # fmt: skip
    p.add_argument("--scenario", default="case1.1")
    p.add_argument("--controller", default="predictive_pd")
    p.add_argument("--side", default="slave", choices=["master", "slave"])
    p.add_argument("--episodes", type=int, default=5, help="recorded episodes")
    p.add_argument("--seed-start", type=int, default=0, help="seed of the first recorded one")
    p.add_argument("--operator-noise", type=float, default=0.1, help="N m")
    p.add_argument("--perturb", nargs="+", type=float, default=list(PERTURB_STD),
                   metavar="STD",
                   help="DART: record under a low-pass random torque on the side, std per "
                   "joint (N m, one value for both; 0: unperturbed, plain behaviour "
                   "cloning); the labels stay the reference's own torque (default: "
                   f"{' '.join(map(str, PERTURB_STD))})")  # fmt: skip
    p.add_argument("--perturb-time", type=float, default=PERTURB_TIME,
                   help=f"the perturbation's correlation time (s, default {PERTURB_TIME:g}); the "
                   f"perturbation is bounded at {PERTURB_BOUND:g} stds")  # fmt: skip
    p.add_argument("--duration", type=float, default=None, help="shorter episodes (s)")
    p.add_argument("--dataset-id", default=None,
                   help="default teleop_gym/<scenario>-<controller>-<side>[-dart...]"
                   "-v0")  # fmt: skip
    p.add_argument("--data-dir", default=str(DATA_DIR), help="MINARI_DATASETS_PATH")
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--seed", type=int, default=0, help="training seed")
    p.add_argument("--eval-episodes", type=int, default=5, help="held-out seeds, numpy plant")
    p.add_argument("--pybullet-episodes", type=int, default=3, help="held-out seeds, PyBullet")
    p.add_argument("--models-dir", default=str(OFFLINE_MODELS))
    p.add_argument("--out-dir", default=str(RESULTS))
    return p


def _env_kwargs(args, role: str) -> dict[str, Any]:
    kwargs = dict(scenario=args.scenario, controller=args.controller, side=args.side,
                  role=role, backend="numpy", agent_dt=0.001,
                  operator_noise=args.operator_noise)  # fmt: skip
    if args.duration is not None:
        kwargs["duration"] = args.duration
    return kwargs


def _dataset_id(args) -> str:
    scenario = args.scenario.replace(".", "_")
    std = perturbation_std(args)
    if std is None:
        dart = ""
    elif np.allclose(std, PERTURB_STD) and args.perturb_time == PERTURB_TIME:
        dart = "-dart"
    else:  # its own dataset and clone, not the default's (Minari names: no dots)

        def tag(x):
            return f"{1000 * x:g}".replace(".", "p")

        dart = f"-dart{tag(std[0])}_{tag(std[1])}mNm_{tag(args.perturb_time)}ms"
    return args.dataset_id or f"teleop_gym/{scenario}-{args.controller}-{args.side}{dart}-v0"


def _minari(data_dir: str):
    os.environ["MINARI_DATASETS_PATH"] = str(Path(data_dir).resolve())
    try:
        import minari
    except ImportError as err:  # the optional extra
        raise SystemExit(
            f"Minari is not installed ({err}): pip install -e '.[offline]' (Python >= 3.11)"
        ) from None
    return minari


def _step_callback(side: str, scale: np.ndarray):
    """The Minari step callback; ``scale``: the controller role's ``max_torque`` (N m)."""
    from minari import StepDataCallback

    key = "tau_m_ref" if side == "master" else "tau_s_ref"

    class ReferenceAction(StepDataCallback):
        """The chosen side's own torque of the step as the ``controller`` role's action, and
        the step's scalar and 2-vector infos (the reset's the same keys, zero torques)."""

        def __call__(self, env, obs, info, action=None, rew=None, terminated=None,
                     truncated=None):  # fmt: skip
            data = super().__call__(env, obs=obs, info=info, action=action, rew=rew,
                                    terminated=terminated, truncated=truncated)  # fmt: skip
            if action is not None:
                scaled = np.asarray(info[key], dtype=float) / scale
                if not np.all(np.abs(scaled) <= 1.0):
                    raise ValueError(
                        f"the reference's torque {info[key]!r} N m exceeds the controller "
                        f"role's bound max_torque {scale.tolist()!r}: raise max_torque"
                    )
                data["action"] = scaled.astype(np.float32)
            flat = {k: np.float64(info.get(k, 0.0)) for k in INFO_KEYS}
            flat.update({k: np.asarray(info.get(k, np.zeros(2)), dtype=np.float64)
                         for k in INFO_VECTORS})  # fmt: skip
            terms = info.get("reward_terms") or {}
            for name in ("coordination", "force", "action"):
                flat[f"reward_{name}"] = np.float64(terms.get(name, 0.0))
            data["info"] = flat
            return data

    return ReferenceAction


def perturbation_std(args) -> np.ndarray | None:
    """``--perturb`` as a std per joint (N m), or None for ``0`` (no perturbation); refuses
    what is not a std."""
    std = np.asarray(args.perturb, dtype=float)
    if std.size == 1:
        std = np.repeat(std, 2)
    if std.shape == (2,) and np.all(std == 0.0):
        return None
    if std.shape != (2,) or not np.all(np.isfinite(std)) or not np.all(std > 0):
        raise ValueError(
            f"--perturb must be 0 or 1 or 2 stds > 0 (N m), actual value: {args.perturb!r}"
        )
    checks.positive("--perturb-time", args.perturb_time, "s")
    return std


def recorded_perturbation(dataset) -> np.ndarray | None:
    """The perturbation std (N m per joint) a dataset was recorded under, from its recording
    env's ``max_residual`` (:data:`PERTURB_BOUND` stds), or None for the reference alone."""
    spec = dataset.spec.env_spec
    bound = None if spec is None else spec.kwargs.get("max_residual")
    return None if bound is None else np.asarray(bound, dtype=float) / PERTURB_BOUND


class Perturbation:
    """DART's perturbation (Laskey et al. 2017) for a 1 ms step: a torque added to the
    reference's on the recorded side, an Ornstein-Uhlenbeck process with std ``std`` per joint
    and correlation time ``tau`` (s), bounded at :data:`PERTURB_BOUND` stds; seeded per
    episode. The recorded action stays the reference's own torque at the perturbed state, so
    the data says how the reference corrects the drift a clone's small errors cause."""

    def __init__(self, std: np.ndarray, tau: float, dt: float = 0.001):
        self.std, self.a = np.asarray(std, dtype=float), math.exp(-dt / tau)
        self.x = np.zeros(2)
        self.rng = np.random.default_rng(0)

    def reset(self, seed: int) -> None:
        self.rng = np.random.default_rng([seed, 0xDA27])
        self.x = self.std * self.rng.standard_normal(2)

    def step(self) -> np.ndarray:
        """The next torque over its bound (the residual role's action)."""
        a = self.a
        self.x = a * self.x + math.sqrt(1.0 - a * a) * self.std * self.rng.standard_normal(2)
        bound = PERTURB_BOUND * self.std
        return (np.clip(self.x, -bound, bound) / bound).astype(np.float32)


def record(args) -> Any:
    """Stage 1: the Minari dataset of the reference's rollouts (returns the dataset)."""
    std = perturbation_std(args)
    minari = _minari(args.data_dir)
    from tqdm import tqdm

    dataset_id = _dataset_id(args)
    if dataset_id in minari.list_local_datasets():
        minari.delete_dataset(dataset_id)
    kwargs = _env_kwargs(args, "residual")
    if std is not None:  # the perturbation is the residual, scaled by its bound
        kwargs["max_residual"] = tuple(PERTURB_BOUND * std)
    # 1 ms steps: the registration's limit (10 ms steps) must not cut the episode short
    env = gym.make("PredPDTeleop-v0", max_episode_steps=NO_LIMIT, **kwargs)
    eval_env = gym.make("PredPDTeleop-v0", max_episode_steps=NO_LIMIT,
                        **_env_kwargs(args, "controller"))  # fmt: skip
    collector = minari.DataCollector(
        env, step_data_callback=_step_callback(args.side, eval_env.unwrapped.scales.copy()),
        record_infos=True,
        action_space=eval_env.action_space,
    )  # fmt: skip
    zero = np.zeros(2, dtype=np.float32)
    perturb = None if std is None else Perturbation(std, args.perturb_time)
    for seed in tqdm(range(args.seed_start, args.seed_start + args.episodes), desc="record",
                     unit="episode"):  # fmt: skip
        collector.reset(seed=seed)
        if perturb is not None:
            perturb.reset(seed)
        while True:
            action = zero if perturb is None else perturb.step()
            _, _, terminated, truncated, _ = collector.step(action)
            if terminated or truncated:
                break
    command = "python -m baselines.offline " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    dataset = collector.create_dataset(
        dataset_id=dataset_id,
        eval_env=eval_env,
        algorithm_name=f"{args.controller} (reference controller, {args.side} half)",
        author="teleop_gym",
        code_permalink="baselines/offline.py",
        description=(
            f"{args.episodes} rollouts of {args.controller} on {args.scenario} (operator noise "
            f"{args.operator_noise} N m, seeds {args.seed_start}-"
            f"{args.seed_start + args.episodes - 1}, numpy plant, 1 ms steps). Actions: the "
            f"{args.side} half's own torque / max_torque, the controller role's action. "
            + (
                ""
                if std is None
                else f"Recorded under DART perturbations: an Ornstein-Uhlenbeck torque added on the"
                f" {args.side} side, std {std.tolist()} N m, correlation time "
                f"{args.perturb_time} s; the actions are the reference's own torque without "
                "it. "
            )
            + f"Made by: {command}"
        ),
    )
    collector.close()
    eval_env.close()
    return dataset


def _arrays(dataset) -> tuple[list[np.ndarray], list[np.ndarray]]:
    obs, act = [], []
    for episode in dataset.iterate_episodes():
        obs.append(np.asarray(episode.observations[:-1], dtype=np.float32))
        act.append(np.asarray(episode.actions, dtype=np.float32))
    return obs, act


def train_bc(args) -> dict:
    """Stage 2: behaviour cloning from the dataset; returns the card."""
    import torch

    minari = _minari(args.data_dir)
    dataset = minari.load_dataset(_dataset_id(args))
    recorded = recorded_perturbation(dataset)
    asked = perturbation_std(args)
    if (recorded is None) != (asked is None) or (
        recorded is not None and not np.allclose(recorded, asked)
    ):
        shown = None if recorded is None else recorded.tolist()
        raise ValueError(
            f"dataset {_dataset_id(args)!r} was recorded with perturbation std "
            f"{shown!r} N m, but --perturb is {args.perturb!r}:"
            " pass the recording's --perturb (0 for none)"
        )
    obs, act = _arrays(dataset)
    n_val = max(1, len(obs) // 10) if len(obs) > 1 else 0
    x_train = np.concatenate(obs[n_val:])
    y_train = np.concatenate(act[n_val:])
    mean, std = x_train.mean(axis=0), x_train.std(axis=0)
    std = np.where(std > 1e-8, std, 1.0)  # a constant input (theta_hat unadapted) stays 0
    # the actions are small fractions of max_torque: the net regresses them over their std
    y_std = np.maximum(y_train.std(axis=0), 1e-8)
    y_train = y_train / y_std
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    net = _network(x_train.shape[1])
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    xt = torch.as_tensor((x_train - mean) / std)
    yt = torch.as_tensor(y_train)
    xv = torch.as_tensor((np.concatenate(obs[:n_val]) - mean) / std) if n_val else None
    yv = torch.as_tensor(np.concatenate(act[:n_val]) / y_std) if n_val else None
    gen = torch.Generator().manual_seed(args.seed)
    start = time.perf_counter()
    losses = []
    for _ in range(args.epochs):
        order = torch.randperm(len(xt), generator=gen)
        for i in range(0, len(xt), 1024):
            batch = order[i : i + 1024]
            loss = torch.mean((net(xt[batch]) - yt[batch]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
        with torch.no_grad():
            train_loss = float(torch.mean((net(xt) - yt) ** 2))
            val = float(torch.mean((net(xv) - yv) ** 2)) if n_val else math.nan
        losses.append((train_loss, val))
    seconds = time.perf_counter() - start
    name = f"bc_{_dataset_id(args).split('/')[-1]}_seed{args.seed}"
    models = Path(args.models_dir)
    models.mkdir(parents=True, exist_ok=True)
    torch.save({"state_dict": net.state_dict(), "mean": mean, "std": std, "y_std": y_std},
               models / f"{name}.pt")  # fmt: skip
    card = {
        "name": name,
        "algo": "bc",
        "role": "controller",
        "dataset_id": _dataset_id(args),
        "env_kwargs": _env_kwargs(args, "controller"),
        "perturb": None if recorded is None else recorded.tolist(),  # the dataset's
        "perturb_time": None if recorded is None else args.perturb_time,  # as passed
        "samples": int(len(xt)),
        "validation_episodes": n_val,
        "epochs": args.epochs,
        "seed": args.seed,
        "final_train_mse": losses[-1][0],
        "final_validation_mse": losses[-1][1],
        "training_time_s": round(seconds, 1),
        "command": "python -m baselines.offline " + " ".join(shlex.quote(a) for a in sys.argv[1:]),
        "versions": versions(),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    (models / f"{name}.json").write_text(json.dumps(card, indent=2) + "\n")
    print(f"{name}: {args.epochs} epochs on {len(xt)} samples in {seconds:.0f} s, validation "
          f"MSE {losses[-1][1]:.3g}")  # fmt: skip
    return card


def _network(n_in: int):
    import torch

    return torch.nn.Sequential(
        torch.nn.Linear(n_in, 64), torch.nn.Tanh(), torch.nn.Linear(64, 64), torch.nn.Tanh(),
        torch.nn.Linear(64, 2),
    )  # fmt: skip


def load_bc(path: str | Path):
    """The cloned controller ``callable(obs) -> action`` of a ``.pt`` file and its card."""
    import torch

    path = Path(path)
    card = json.loads(path.with_suffix(".json").read_text())
    saved = torch.load(path.with_suffix(".pt"), weights_only=False)
    net = _network(len(saved["mean"]))
    net.load_state_dict(saved["state_dict"])
    net.eval()
    mean, std, y_std = saved["mean"], saved["std"], saved["y_std"]

    def policy(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(((np.asarray(obs, dtype=np.float32) - mean) / std)[None])
        with torch.no_grad():
            return (net(x).numpy()[0] * y_std).astype(np.float32)

    policy.card = card  # type: ignore[attr-defined]
    return policy


def results_stem(args) -> str:
    """``offline`` for the default dataset (the shipped results), else ``offline_<name>``
    (``offline_case1_1-predictive_pd-slave-v0`` for ``--perturb 0``), so another run does
    not overwrite them."""
    defaults = _parser().parse_args([])
    keys = ("dataset_id", "scenario", "controller", "side", "perturb", "perturb_time")
    default = all(getattr(args, k) == getattr(defaults, k) for k in keys)
    return "offline" if default else f"offline_{_dataset_id(args).split('/')[-1]}"


def evaluate(args, card: dict | None = None) -> list[dict]:
    """Stage 3: the clone in the controller role against the reference, same seeds, on the
    numpy plant (``--eval-episodes``) and on PyBullet (``--pybullet-episodes``)."""
    from .policies import COLUMNS, evaluate_policy_rows

    models = Path(args.models_dir)
    name = f"bc_{_dataset_id(args).split('/')[-1]}_seed{args.seed}"
    policy = load_bc(models / name)
    rows: list[dict] = []
    runs = (("numpy", args.eval_episodes), ("pybullet", args.pybullet_episodes))
    for backend, episodes in runs:
        if episodes <= 0:
            continue
        seeds = range(1000, 1000 + episodes)
        common = dict(scenario=args.scenario, controller=args.controller, seeds=seeds,
                      operator_noise=args.operator_noise, duration=args.duration,
                      agent_dt=0.001, side=args.side, backend=backend)  # fmt: skip
        pair = evaluate_policy_rows(None, **common, label=args.controller)
        pair += evaluate_policy_rows(policy, **common, role="controller",
                                     label=f"bc({args.controller})")  # fmt: skip
        rows += [{"backend": backend, **r} for r in pair]
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    from .study import _write_csv, interval

    stem = results_stem(args)
    _write_csv(out / f"{stem}.csv", rows, ("backend", *COLUMNS))
    lines = [
        "# Behaviour cloning from the reference's Minari dataset",
        "",
        f"Produced by `python -m baselines.offline`. Dataset `{_dataset_id(args)}`; the clone"
        f" `{name}` runs in the `controller` role on the {args.side} side, 1 ms steps, against"
        f" {args.controller} itself on the same held-out seeds from 1000 ({args.scenario},"
        f" operator noise {args.operator_noise} N m): {args.eval_episodes} on the numpy plant"
        f" it was recorded on, {args.pybullet_episodes} on PyBullet. Change: clone minus"
        " reference, mean and 95 % CI over the seeds.",
        "",
        "| backend | metric | reference | clone | change (95 % CI) | stable |",
        "|---|---|---:|---:|---|---|",
    ]
    for backend, _ in runs:
        sel = [r for r in rows if r["backend"] == backend]
        ref = {r["seed"]: r for r in sel if r["controller"] == args.controller}
        cloned = [r for r in sel if r["controller"] != args.controller]
        for metric in METRICS if sel else ():
            d = [r[metric] - ref[r["seed"]][metric] for r in cloned if r["seed"] in ref]
            mean, low, high = interval(d)
            ci = f"{mean:+.3g} [{low:+.3g}, {high:+.3g}]" if math.isfinite(low) else f"{mean:+.3g}"
            reference = _mean_of_numbers([r[metric] for r in ref.values()])
            lines.append(
                f"| {backend} | {metric} | {reference:.4g} | "
                f"{_mean_of_numbers([r[metric] for r in cloned]):.4g} | {ci} | "
                f"{sum(r['stable'] for r in cloned)}/{len(cloned)} |"
            )
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return rows


def _mean_of_numbers(values) -> float:
    """The mean of the values that are not NaN; NaN when none is (a metric undefined in every
    episode, such as a contact metric in free motion), without numpy's empty-slice warning."""
    v = np.asarray(values, dtype=float)
    v = v[~np.isnan(v)]
    return float(v.mean()) if v.size else math.nan


def main(argv: list[str] | None = None) -> dict:
    args = _parser().parse_args(argv)
    out: dict[str, Any] = {}
    if "record" in args.stage:
        out["dataset"] = record(args)
    if "train" in args.stage:
        out["card"] = train_bc(args)
    if "evaluate" in args.stage:
        out["rows"] = evaluate(args)
    return out


if __name__ == "__main__":
    main()
