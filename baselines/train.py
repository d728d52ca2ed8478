# Train a PPO or SAC policy on a teleop_gym env from the YAML hyperparameters; save model + card.
"""Train PPO or SAC (stable-baselines3) on a ``teleop_gym`` env.

    python -m baselines.train --algo sac --env PredPDTeleop-Case2.1-v0 --config residual \\
        --seed 0 --name residual_sac --ship

Hyperparameters come from ``baselines/hyperparams/<algo>.yml`` keyed by env id and config
(the role, optionally ``role_variant``). A run writes, under ``--log-dir/<name>/``: Monitor
logs (``monitor.csv``, ``eval/monitor.csv``), EvalCallback results (``evaluations.npz``,
``best_model.zip``), checkpoints, ``learning_curve.png``, the final ``model.zip`` and its
card ``model.json`` (command, seed, versions, training time). TensorBoard logs go to
``tb/`` only when ``tensorboard`` is importable; otherwise they are skipped with a note.
``--ship`` copies the model and card to ``baselines/models/<name>.zip/.json``.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from .common import ALGOS, MODELS, RESERVED, load_config, make_env, role_of, versions


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m baselines.train", description=__doc__.split("\n")[0]
    )
    p.add_argument("--algo", choices=ALGOS, required=True)
    p.add_argument("--env", default="PredPDTeleop-Case2.1-v0", help="registered env id")
    p.add_argument("--config", default="residual", help="config key under the env id")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--timesteps", type=int, default=None, help="override n_timesteps")
    p.add_argument(
        "--hyperparams", default=None, help="YAML file instead of hyperparams/<algo>.yml"
    )
    p.add_argument("--env-kwargs", default=None, help="JSON dict merged into env_kwargs")
    p.add_argument("--eval-freq", type=int, default=None, help="override eval.eval_freq (steps)")
    p.add_argument("--checkpoint-freq", type=int, default=10000, help="steps between checkpoints")
    p.add_argument("--log-dir", default="baselines/logs")
    p.add_argument("--name", default=None, help="run name (default algo_config_seedN)")
    p.add_argument("--ship", action="store_true", help="copy model and card to baselines/models")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: list[str] | None = None) -> dict:
    """Train one model; returns its card (also written as ``model.json``)."""
    args = _parser().parse_args(argv)
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(args.threads)
    cfg = load_config(args.algo, args.env, args.config, args.hyperparams)
    n_timesteps = int(args.timesteps or cfg["n_timesteps"])
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    if args.env_kwargs:
        env_kwargs.update(json.loads(args.env_kwargs))
    env_kwargs.setdefault("role", role_of(args.config))
    reward = dict(cfg.get("reward") or {})
    eval_cfg = dict(cfg.get("eval") or {})
    eval_freq = int(args.eval_freq or eval_cfg.get("eval_freq", 5000))
    algo_kwargs = {k: v for k, v in cfg.items() if k not in RESERVED}
    name = args.name or f"{args.algo}_{args.config}_seed{args.seed}"
    run_dir = Path(args.log_dir) / name
    run_dir.mkdir(parents=True, exist_ok=True)

    env = Monitor(make_env(args.env, env_kwargs, reward), str(run_dir / "monitor.csv"))
    (run_dir / "eval").mkdir(exist_ok=True)
    eval_env = Monitor(
        make_env(args.env, env_kwargs, reward), str(run_dir / "eval" / "monitor.csv")
    )
    eval_env.reset(seed=10_000 + args.seed)  # evaluation episodes: seeds apart from training's

    tb_dir = None
    if importlib.util.find_spec("tensorboard") is not None:
        tb_dir = str(run_dir / "tb")
    else:
        print("tensorboard is not installed: TensorBoard logs skipped (pip install tensorboard)")
    cls = {"ppo": PPO, "sac": SAC}[args.algo]
    model = cls(
        cfg.get("policy", "MlpPolicy"),
        env,
        seed=args.seed,
        verbose=0,
        tensorboard_log=tb_dir,
        device="cpu",
        **algo_kwargs,
    )
    callbacks = CallbackList(
        [
            EvalCallback(
                eval_env,
                n_eval_episodes=int(eval_cfg.get("n_eval_episodes", 3)),
                eval_freq=max(1, eval_freq),
                log_path=str(run_dir),
                best_model_save_path=str(run_dir),
                deterministic=True,
                verbose=0,
            ),
            CheckpointCallback(max(1, args.checkpoint_freq), str(run_dir / "checkpoints"), name),
        ]
    )
    start = time.perf_counter()
    model.learn(n_timesteps, callback=callbacks, progress_bar=_progress(args.no_progress))
    seconds = time.perf_counter() - start
    model.save(run_dir / "model.zip")
    env.close()
    eval_env.close()
    curve = plot_learning_curve(run_dir, f"{name} ({args.env}, {args.config})")

    command = "python -m baselines.train " + " ".join(
        shlex.quote(a) for a in (sys.argv[1:] if argv is None else argv)
    )
    card = {
        "name": name,
        "algo": args.algo,
        "env_id": args.env,
        "config": args.config,
        "role": env_kwargs["role"],
        "env_kwargs": env_kwargs,
        "reward": reward,
        "hyperparams": {k: v for k, v in cfg.items() if k != "env_kwargs"},
        "n_timesteps": n_timesteps,
        "seed": args.seed,
        "training_time_s": round(seconds, 1),
        "torch_threads": args.threads,
        "command": command,
        "versions": versions(),
        "tensorboard": tb_dir is not None,
        "learning_curve": curve.name if curve else None,
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    (run_dir / "model.json").write_text(json.dumps(card, indent=2) + "\n")
    if args.ship:
        MODELS.mkdir(parents=True, exist_ok=True)
        shutil.copy(run_dir / "model.zip", MODELS / f"{name}.zip")
        (MODELS / f"{name}.json").write_text(json.dumps(card, indent=2) + "\n")
        if curve:
            shutil.copy(curve, MODELS / f"{name}_curve.png")
    print(f"{name}: {n_timesteps} steps in {seconds:.0f} s -> {run_dir / 'model.zip'}")
    return card


def _progress(disabled: bool) -> bool:
    if disabled:
        return False
    return all(importlib.util.find_spec(m) is not None for m in ("tqdm", "rich"))


def plot_learning_curve(run_dir: Path, title: str) -> Path | None:
    """Training episode returns (Monitor) and evaluation returns (EvalCallback) vs timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    returns, lengths = _monitor_episodes(run_dir / "monitor.csv")
    if returns.size:
        ax.plot(np.cumsum(lengths), returns, ".", alpha=0.4, label="training episodes")
    evals = run_dir / "evaluations.npz"
    if evals.exists():
        data = np.load(evals)
        mean, std = data["results"].mean(axis=1), data["results"].std(axis=1)
        ax.errorbar(data["timesteps"], mean, yerr=std, fmt="o-", label="evaluation (deterministic)")
    ax.set_xlabel("timesteps")
    ax.set_ylabel("episode return")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = run_dir / "learning_curve.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _monitor_episodes(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Episode returns and lengths of an SB3 Monitor file (without pandas)."""
    if not path.exists():
        return np.zeros(0), np.zeros(0)
    with open(path) as fh:
        rows = list(csv.DictReader(line for line in fh if not line.startswith("#")))
    returns = np.array([float(r["r"]) for r in rows])
    return returns, np.array([int(r["l"]) for r in rows])


if __name__ == "__main__":
    main()
