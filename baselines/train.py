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

A grid of runs (training seeds x hyperparameter values), one run per trial::

    python -m baselines.train --algo ppo --config residual --seeds 0 1 2 \
        --grid learning_rate=0.0003,0.0001 [--ray [ADDRESS]]

Each trial is the single run above with ``--seed S --set KEY=VALUE ... --name
<name>_<key><value>..._seed<S>``, so it writes the same run directory and card; a trial whose
``model.json`` already exists is skipped (a resumed grid does only what is left), and
``<log-dir>/<name>_grid.csv`` lists every trial with its status. Without ``--ray`` the trials
run one after the other here; with it, each is a Ray Tune trial (one CPU each, the optional
extra ``cluster``), on a local Ray or on the cluster at ``ADDRESS``. On a cluster of several
machines ``--log-dir`` must be a folder that every machine sees (a shared file system): each
trial writes its run directory where it runs.
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import itertools
import json
import shlex
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .common import (
    ALGOS,
    MODELS,
    RESERVED,
    frame_stack,
    load_config,
    make_env,
    make_vec_env,
    normalization_card,
    role_of,
    versions,
)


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
    p.add_argument("--n-envs", type=int, default=None,
                   help="envs trained on at once (override the config's n_envs; > 1: the "
                   "batched engine through gym.make_vec)")  # fmt: skip
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one hyperparameter of the config (YAML value; repeatable)",
    )
    p.add_argument(
        "--seeds",
        type=int,
        nargs="+",
        default=None,
        help="a grid over these training seeds (one trial each)",
    )
    p.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="a grid over these values of one hyperparameter (repeatable: product)",
    )
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="run the grid's trials as Ray Tune trials (local Ray, or join ADDRESS)",
    )
    return p


def main(argv: list[str] | None = None) -> dict | list[dict]:
    """Train one model and return its card (also written as ``model.json``); with
    ``--seeds``, ``--grid`` or ``--ray``, run the grid and return one row per trial."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(argv)
    if args.seeds is not None or args.grid or args.ray is not None:
        try:
            trials(args)  # a malformed grid is a usage error, before anything runs
        except ValueError as err:
            _parser().error(str(err))
        return run_grid(args, argv)
    return train(args, argv)


def _overrides(items: list[str], option: str) -> dict[str, Any]:
    """``["KEY=VALUE", ...]`` -> ``{KEY: yaml value}``; a clear error for a malformed item."""
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key or key in RESERVED:
            raise ValueError(
                f"{option} must be KEY=VALUE with KEY a hyperparameter (not one of {RESERVED}), "
                f"actual value: {item!r}"
            )
        parsed = yaml.safe_load(value)
        if isinstance(parsed, str):  # YAML 1.1 reads 3e-4 as a string: a number was meant
            try:
                parsed = float(value)
            except ValueError:
                pass
        out[key] = parsed
    return out


def learning_rate(value: Any) -> float | Callable[[float], float]:
    """A YAML ``learning_rate``: a number, or ``"lin_X"`` (the rl-baselines3-zoo spelling),
    decayed linearly from ``X`` at the start of training to 0 at its end (SB3 calls the
    schedule with the fraction of training left, 1 to 0)."""
    if isinstance(value, str) and value.startswith("lin_"):
        try:
            start = float(value[4:])
        except ValueError:
            start = float("nan")
        if not (start > 0 and start < float("inf")):
            raise ValueError(f"learning_rate lin_X needs a rate X > 0, actual value: {value!r}")
        return lambda remaining: remaining * start
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not (number and 0 < value < float("inf")):
        raise ValueError(f"learning_rate must be a number > 0 or 'lin_X', actual value: {value!r}")
    return float(value)


def train(args: argparse.Namespace, argv: list[str]) -> dict:
    """One training run (see the module docstring); returns its card."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.monitor import Monitor

    torch.set_num_threads(args.threads)
    cfg = load_config(args.algo, args.env, args.config, args.hyperparams)
    cfg.update(_overrides(args.set, "--set"))
    n_timesteps = int(args.timesteps or cfg["n_timesteps"])
    env_kwargs = dict(cfg.get("env_kwargs") or {})
    if args.env_kwargs:
        env_kwargs.update(json.loads(args.env_kwargs))
    env_kwargs.setdefault("role", role_of(args.config))
    reward = dict(cfg.get("reward") or {})
    eval_cfg = dict(cfg.get("eval") or {})
    eval_freq = int(args.eval_freq or eval_cfg.get("eval_freq", 5000))
    algo_kwargs = {k: v for k, v in cfg.items() if k not in RESERVED}
    if "learning_rate" in algo_kwargs:
        algo_kwargs["learning_rate"] = learning_rate(algo_kwargs["learning_rate"])
    name = args.name or f"{args.algo}_{args.config}_seed{args.seed}"
    run_dir = Path(args.log_dir) / name
    run_dir.mkdir(parents=True, exist_ok=True)

    n_envs = int(args.n_envs or cfg.get("n_envs", 1))
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, actual value: {n_envs!r}")
    # evaluation stays on one per-env env at the env's nominal cell: the domain randomisation
    # keywords are the batched engine's (teleop_gym.vector.RANDOMIZE), not the single env's
    from teleop_gym.vector import RANDOMIZE

    single_kwargs = {k: v for k, v in env_kwargs.items() if k not in RANDOMIZE}
    if n_envs == 1 and len(single_kwargs) < len(env_kwargs):
        raise ValueError(
            f"domain randomisation {sorted(set(env_kwargs) - set(single_kwargs))} "
            f"runs on the batched engine: n_envs must be > 1, actual: {n_envs}"
        )
    if n_envs > 1:  # the batched engine: env i of the training batch seeded seed + i
        # evaluation stays one per-env env on purpose (the path of record), which SB3 flags
        import warnings

        warnings.filterwarnings("ignore", message="Training and eval env are not of the same")
        env = make_vec_env(args.env, n_envs, args.seed, env_kwargs, reward,
                           monitor=str(run_dir / "monitor.csv"))  # fmt: skip
    else:
        env = Monitor(make_env(args.env, env_kwargs, reward), str(run_dir / "monitor.csv"))
    (run_dir / "eval").mkdir(exist_ok=True)
    eval_env = Monitor(
        make_env(args.env, single_kwargs, reward), str(run_dir / "eval" / "monitor.csv")
    )
    eval_env.reset(seed=10_000 + args.seed)  # evaluation episodes: seeds apart from training's
    normalize = cfg.get("normalize")
    if normalize:  # SB3's VecNormalize; EvalCallback copies its statistics to the eval env
        from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

        options = {} if normalize is True else dict(normalize)
        options.setdefault("gamma", float(algo_kwargs.get("gamma", 0.99)))
        if n_envs == 1:
            env = DummyVecEnv([lambda e=env: e])
        else:  # the eval env wrapped as the training env (SB3 syncs the two chains in step)
            eval_env.close()
            eval_env = _vec_eval_env(args.env, single_kwargs, reward, run_dir / "eval")
        env = VecNormalize(env, **options)
        if n_envs == 1:
            eval_env = DummyVecEnv([lambda e=eval_env: e])
        eval_options = {k: v for k, v in options.items() if k != "norm_reward"}
        eval_env = VecNormalize(eval_env, training=False, norm_reward=False, **eval_options)
        eval_env.seed(10_000 + args.seed)

    stack = frame_stack(cfg)
    if stack > 1:  # observation history: the last `stack` observations (SB3's VecFrameStack)
        from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecFrameStack

        if normalize:
            raise ValueError("frame_stack with normalize is not supported: use one of them")
        if not isinstance(env, VecEnv):
            env = DummyVecEnv([lambda e=env: e])
        env = VecFrameStack(env, stack)
        eval_env = VecFrameStack(DummyVecEnv([lambda e=eval_env: e]), stack)
        eval_env.seed(10_000 + args.seed)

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
                eval_freq=max(1, eval_freq // n_envs),  # callbacks count vector steps
                log_path=str(run_dir),
                best_model_save_path=str(run_dir),
                deterministic=True,
                verbose=0,
            ),
            CheckpointCallback(
                max(1, args.checkpoint_freq // n_envs), str(run_dir / "checkpoints"), name
            ),  # fmt: skip
        ]
    )
    start = time.perf_counter()
    model.learn(n_timesteps, callback=callbacks, progress_bar=_progress(args.no_progress))
    seconds = time.perf_counter() - start
    model.save(run_dir / "model.zip")
    stats = normalization_card(env) if normalize else None
    env.close()
    eval_env.close()
    curve = plot_learning_curve(run_dir, f"{name} ({args.env}, {args.config})")

    command = "python -m baselines.train " + " ".join(shlex.quote(a) for a in argv)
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
        "n_envs": n_envs,
        "seed": args.seed,
        "training_time_s": round(seconds, 1),
        "torch_threads": args.threads,
        "command": command,
        "versions": versions(),
        "tensorboard": tb_dir is not None,
        "learning_curve": curve.name if curve else None,
        "obs_normalization": stats,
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


def _vec_eval_env(env_id: str, env_kwargs: dict, reward: dict, folder: Path):
    """One per-env env behind the wrappers of the training env (:func:`~baselines.common.
    wrap_vec_env`), so that a ``VecNormalize`` over it lines up with the training env's when
    EvalCallback copies the statistics."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from .common import TerminationPenalty, wrap_vec_env

    single = make_env(env_id, env_kwargs, {})
    horizon = TerminationPenalty(single, 1.0).horizon  # the episode's steps, as on one env
    return wrap_vec_env(DummyVecEnv([lambda: single]), single.unwrapped.obs_layout, horizon,
                        reward, str(folder / "monitor.csv"))  # fmt: skip


# --- grids --------------------------------------------------------------------------------

GRID_COLUMNS = ("trial", "seed", "overrides", "status", "n_timesteps", "training_time_s",
                "final_eval_return", "run_dir")  # fmt: skip
_GRID_OPTIONS = {"--seeds": "many", "--grid": 1, "--ray": "optional", "--name": 1, "--seed": 1}


def trials(args: argparse.Namespace) -> list[tuple[str, int, dict[str, Any]]]:
    """``(name, seed, overrides)`` of every trial of the grid, in a fixed order."""
    axes = []
    for item in args.grid:
        key, sep, values = item.partition("=")
        if not sep or not key or not values:
            raise ValueError(f"--grid must be KEY=V1,V2,..., actual value: {item!r}")
        split = values.split(",")
        if len(set(split)) != len(split):
            raise ValueError(f"--grid {key}: each value once, actual value: {item!r}")
        axes.append([(key, v) for v in split])
    base = args.name or f"{args.algo}_{args.config}"
    seeds = args.seeds if args.seeds is not None else [args.seed]
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds: each seed once, actual value: {seeds!r}")
    out = []
    for combo in itertools.product(*axes):
        overrides = _overrides([f"{k}={v}" for k, v in combo], "--grid")
        tag = "".join(f"_{k}{v}" for k, v in combo)
        for seed in seeds:
            out.append((f"{base}{tag}_seed{seed}", seed, overrides))
    return out


def _trial_argv(argv: list[str], name: str, seed: int, overrides: dict[str, Any]) -> list[str]:
    """The single-run command line of one trial: the grid's, less the grid options."""
    out, skip = [], 0
    for i, a in enumerate(argv):
        if skip:
            skip -= 1
            continue
        opt, eq, _ = a.partition("=")
        kind = _GRID_OPTIONS.get(opt)
        if kind is None:
            out.append(a)
            continue
        if eq:
            continue
        if kind == 1:
            skip = 1
        elif kind == "optional":
            skip = int(i + 1 < len(argv) and not argv[i + 1].startswith("-"))
        else:  # every following value
            while i + 1 + skip < len(argv) and not argv[i + 1 + skip].startswith("-"):
                skip += 1
    sets = [f"{k}={json.dumps(v)}" for k, v in overrides.items()]
    return [*out, "--seed", str(seed), "--name", name, *[x for s in sets for x in ("--set", s)]]


def _run_trial(argv: list[str]) -> dict:
    """One trial in this process: its card."""
    return train(_parser().parse_args(argv), argv)


def _tune_trial(config: dict) -> None:
    """A Ray Tune trial: one training run; reports its training time."""
    from ray import tune

    card = _run_trial(config["argv"])
    tune.report({"training_time_s": card["training_time_s"]})


def run_grid(args: argparse.Namespace, argv: list[str]) -> list[dict]:
    """Run (or resume) the grid; writes ``<log-dir>/<name>_grid.csv``; one row per trial."""
    if args.ship and (args.seeds is not None and len(args.seeds) > 1 or args.grid):
        print("--ship with a grid: every trial is shipped under its own name")
    log_dir = Path(args.log_dir).resolve()  # Tune runs a trial in its own folder
    argv = [*argv, "--log-dir", str(log_dir)]
    if args.hyperparams is not None:
        argv += ["--hyperparams", str(Path(args.hyperparams).resolve())]
    planned = trials(args)
    todo, rows = [], {}
    for name, seed, overrides in planned:
        if (log_dir / name / "model.json").exists():
            rows[name] = _grid_row(log_dir, name, seed, overrides, "done (skipped: already run)")
        else:
            todo.append((name, seed, overrides))
    print(f"grid: {len(planned)} trials, {len(planned) - len(todo)} already done, "
          f"{len(todo)} to run" + (f" on Ray ({args.ray})" if args.ray else ""))  # fmt: skip
    specs = [_trial_argv(argv, name, seed, overrides) for name, seed, overrides in todo]
    if todo and args.ray is None:
        for (name, seed, overrides), spec in zip(todo, specs, strict=True):
            try:
                _run_trial(spec)
                status = "done"
            except Exception as err:  # a failed trial must not lose the others
                status = f"error: {type(err).__name__}: {err}"
            rows[name] = _grid_row(log_dir, name, seed, overrides, status)
    elif todo:
        errors = _tune(args, log_dir, todo, specs)
        for name, seed, overrides in todo:
            status = f"error: {errors[name]}" if name in errors else "done"
            rows[name] = _grid_row(log_dir, name, seed, overrides, status)
    out = [rows[name] for name, _, _ in planned]
    base = args.name or f"{args.algo}_{args.config}"
    path = log_dir / f"{base}_grid.csv"
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=GRID_COLUMNS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(out)
    failed = [r for r in out if r["status"].startswith("error")]
    print(f"grid: {len(out) - len(failed)}/{len(out)} trials done -> {path}")
    for r in failed:
        print(f"  trial {r['trial']}: {r['status']}", file=sys.stderr)
    return out


def _tune(args, log_dir: Path, todo, specs) -> dict[str, str]:
    """Run ``specs`` as Ray Tune trials (one CPU each); ``{trial name: error}`` of failures."""
    from ray import tune

    from teleop_gym.parallel import connect

    connect(args.ray)
    names = {tuple(spec): name for (name, _, _), spec in zip(todo, specs, strict=True)}
    tuner = tune.Tuner(
        tune.with_resources(_tune_trial, {"cpu": max(1, args.threads)}),
        param_space={"argv": tune.grid_search(specs)},
        run_config=tune.RunConfig(
            name=f"{args.name or f'{args.algo}_{args.config}'}_tune",
            storage_path=str(log_dir / "_tune"),
            verbose=0,
        ),
    )
    errors: dict[str, str] = {}
    unplaced = []  # failures of trials that died before Ray recorded their config
    for result in tuner.fit():
        if result.error is not None:
            err = result.error
            cause = getattr(err, "cause", None) or err
            text = f"{type(cause).__name__}: {cause}"
            argv = (result.config or {}).get("argv")
            if argv is None:
                unplaced.append(text)
            else:
                errors[names[tuple(argv)]] = text
    if unplaced:  # each run without its model card failed, with one of these errors
        for name, _, _ in todo:
            if name not in errors and not (log_dir / name / "model.json").exists():
                errors[name] = f"{unplaced[0]} (a trial that died before it started)"
    return errors


def _grid_row(log_dir: Path, name: str, seed: int, overrides: dict, status: str) -> dict:
    card_path = log_dir / name / "model.json"
    card = json.loads(card_path.read_text()) if card_path.exists() else {}
    final = float("nan")
    evals = log_dir / name / "evaluations.npz"
    if evals.exists():
        results = np.load(evals)["results"]
        final = float(results[-1].mean()) if len(results) else final
    return {
        "trial": name,
        "seed": seed,
        "overrides": json.dumps(overrides, sort_keys=True),
        "status": status,
        "n_timesteps": card.get("n_timesteps", ""),
        "training_time_s": card.get("training_time_s", ""),
        "final_eval_return": final,
        "run_dir": str(log_dir / name),
    }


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
    done = main()
    if isinstance(done, list) and any(r["status"].startswith("error") for r in done):
        sys.exit(1)  # a grid with failed trials (listed in <name>_grid.csv)
