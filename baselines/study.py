# Learned residuals where the reference is weak: train several seeds, evaluate paired, report CIs.
"""Issue 15's study: residual policies trained where the reference controller is weak, each
over several training seeds, evaluated against the reference on held-out seeds and delays.

    python -m baselines.study                      # train what is missing, evaluate, report
    python -m baselines.study --study force_reflection --seeds 0 1 --episodes 3   # a smaller run
    python -m baselines.study --study lossy lossy_gated --merge   # add to the others' results

One command regenerates every result. For each study of :data:`STUDIES`:

1. **Train** ``--seeds`` (default 0-4) PPO models with ``python -m baselines.train`` on the
   batched engine (the study's config in ``hyperparams/ppo.yml``), unless the model is already
   shipped in ``baselines/models/study/`` (``--retrain`` trains it again). Each shipped model
   has its card (command, seed, budget, versions, time) and its learning curve as CSV.
2. **Evaluate** each model and the reference controller (zero residual) on the same held-out
   evaluation seeds (``--seed-start``, 1000 on; training used seeds 0-68 and EvalCallback seeds
   from 10000) under each of the study's delay profiles, the trained one and held-out ones, on
   the numpy twin; and under the trained profile on PyBullet (``--pybullet-episodes``), the
   physics of record: a policy that only works on the twin is not a result.
3. **Report** the paired effect (model minus reference, same seed and delay) per training
   seed, as a percentage of the reference, and its mean with a 95 % confidence interval over
   the training seeds (Student's t): ``better`` when the whole interval is below zero,
   ``worse`` when above, else ``no clear change``.

Writes ``baselines/results/study_runs.csv`` (every episode), ``study.csv`` (the effects),
``study.md``, ``study_curves.png`` (learning curves), and the table between the ``study-table``
markers of ``baselines/README.md`` and of the documentation's page ``docs/learned.md``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym.metrics import UNITS

from .common import MODELS, RESULTS
from .policies import evaluate_operator_rows, evaluate_policy_rows

STUDY_MODELS = MODELS / "study"
LOG_DIR = Path("baselines/logs/study")
README_MARKERS = ("<!-- study-table:start -->", "<!-- study-table:end -->")
# the files that show the study table between README_MARKERS: this folder's README and the
# documentation site's page of the learned policies
README_PAGES = (
    Path(__file__).parent / "README.md",
    Path(__file__).resolve().parent.parent / "docs" / "learned.md",
)
LABELS = {
    "rms_force_error_contact": "rms force error in contact (N m)",
    "rms_coordination_error": "rms coordination (rad)",
    "rms_delay_free_deviation": "rms delay-free deviation (rad)",
    "rms_position_error_contact": "rms position error in contact (rad)",
    "final_coordination_error": "final coordination (rad)",
    "static_force_reflection_error": "static force reflection error",
    "final_task_error": "final task error",
    "time_on_stop_slave": "slave's time on a joint stop (s)",
    "task_error": "task error",
}


@dataclass(frozen=True)
class Study:
    """A weak regime of the reference (a residual) or a task (an RL operator), its training
    config and its evaluation."""

    key: str
    title: str
    env_id: str  # registered id; the config is hyperparams/ppo.yml[env_id][config]
    config: str
    scenario: str
    metric: str  # the named metric (lower is better)
    others: tuple[str, ...]
    profiles: dict[str, Any] = field(default_factory=dict)  # label -> delay; first: trained
    why: str = ""
    task: str | None = None  # operator studies: "reach" or "press"
    target: float = math.nan  # operator studies: the metric an operator must stay below
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4)  # training seeds (--seeds overrides)
    models_from: str | None = None  # evaluate another study's models (none trained here)
    gate: bool = False  # the residual only while a hand is on the master (hand_on_master)

    @property
    def trained_profile(self) -> str:
        return next(iter(self.profiles))

    @property
    def kind(self) -> str:
        return "residual" if self.task is None else "operator"


_OPERATOR_PROFILES = {
    "case1 (trained)": "case1",
    "constant 0.35 s (held out)": 0.35,
    "random 0.1-0.4 s (held out)": {"type": "random", "t_min": 0.1, "t_max": 0.4,
                                    "rate_max": 0.2},
}  # fmt: skip

_FORCE_REFLECTION: dict[str, Any] = dict(
    title="Force reflection under case 2's delay (case 2.2), residual on the master",
    env_id="PredPDTeleop-Case2.2-v0",
    config="residual_master_engine",
    scenario="case2.2",
    metric="rms_force_error_contact",
    others=(
        "rms_coordination_error",
        "rms_position_error_contact",
        "rms_delay_free_deviation",
        "final_coordination_error",
        "time_on_stop_slave",
    ),
    profiles={
        "case2 (trained)": "case2",
        "constant 0.65 s (held out)": 0.65,
        "random 0.2-0.8 s (held out)": {
            "type": "random",
            "t_min": 0.2,
            "t_max": 0.8,
            "rate_max": 0.3,
        },
    },  # fmt: skip
    why="predictive PD's operator torque misses the wall's by 3.7-4.0 N m RMS in contact"
    " here (plain PD's: about 0.14-0.15 N m at the study's operator noise, the best classic"
    " here, see the table against the classics): its master half reflects the predicted"
    " slave, not the wall; the residual sees the slave's measured tau_env in its newest"
    " packet",
)

_LOSSY_CHANNEL = {"forward": "case1", "backward": 0.25, "jitter": 0.002,
                  "loss": {"type": "gilbert_elliott", "rate": 0.1, "burst": 3}}  # fmt: skip
_LOSSY: dict[str, Any] = {
    **_FORCE_REFLECTION,
    "title": "Force reflection through a lossy, jittery, asymmetric channel (case 2.2's press,"
    " case 1's delay forward, 0.25 s back, 10 % bursty loss, 2 ms jitter), residual on the"
    " master",
    "config": "residual_lossy_engine",
    "profiles": {
        "lossy (trained)": _LOSSY_CHANNEL,
        "25 % loss, bursts of 5, 5 ms jitter (held out)": {
            **_LOSSY_CHANNEL,
            "jitter": 0.005,
            "loss": {"type": "gilbert_elliott", "rate": 0.25, "burst": 5},
        },
        "case1 both ways, 10 % Bernoulli loss (held out)": {"delay": "case1", "loss": 0.1},
    },
    "why": "through this channel (compensation 'auto', which picks 'max') predictive PD's"
    " operator torque misses the wall's by 0.5-0.8 N m RMS in contact (PD's: 0.16); on case"
    " 2's delay the same loss and jitter leave predictive PD unstable in every run",
}

STUDIES: dict[str, Study] = {
    s.key: s
    for s in (
        Study(key="force_reflection", **_FORCE_REFLECTION),
        Study(
            key="force_reflection_gated",
            **{
                **_FORCE_REFLECTION,
                "title": "The same residuals, acting only while a hand is on the master",
                "why": "the residuals above keep pushing after the release: with tau_op = 0"
                " the seed-0 residual sits at its bound on joint 1 (-4 N m) from 36 s to the"
                " end and leaves the arms 0.08 rad apart, where the reference parks both on"
                " the joint-2 stop; gated to zero whenever the master's measured operator"
                " torque is exactly 0 (a dead-man rule from the master's own view, the same"
                " trained models): if that is the cause, the final coordination error is then"
                " the reference's and the contact metrics are unchanged",
            },
            models_from="force_reflection",
            gate=True,
        ),
        Study(
            key="long_delay",
            title="A delay past the certificate (case 1.1 through 1.0 + 0.6 sin t s), residual"
            " on the slave",
            env_id="PredPDTeleop-Case1.1-v0",
            config="residual_long_delay_engine",
            scenario="case1.1",
            metric="rms_delay_free_deviation",
            others=(
                "rms_coordination_error",
                "final_coordination_error",
                "time_on_stop_slave",
                "time_on_stop_master",
            ),
            profiles={
                "1.0 + 0.6 sin t s (trained)": {"type": "sinusoid", "mean": 1.0, "amplitude": 0.6},
                "0.85 + 0.51 sin t s (held out)": {
                    "type": "sinusoid",
                    "mean": 0.85,
                    "amplitude": 0.51,
                },
                "random 0.6-1.4 s (held out)": {
                    "type": "random",
                    "t_min": 0.6,
                    "t_max": 1.4,
                    "rate_max": 0.5,
                },
            },
            why="past Lemma 2's certificate (a mean delay of about 0.62 s on the sweep's line)"
            " predictive PD's delay-free deviation rises to about 1.9 rad RMS at 1.0 s (PD's:"
            " 0.39) and both arms spend seconds on their joint stops, where its joint-2 torques"
            " reach 70-80 N m; the residual on the slave sees the master's packet a second late"
            " and is bounded at (20, 10) N m",
        ),
        Study(key="lossy", **_LOSSY),
        Study(
            key="lossy_gated",
            **{
                **_LOSSY,
                "title": "The lossy channel's residuals, acting only while a hand is on the master",
                "why": "as force_reflection_gated: the same trained models, zero whenever the"
                " master's measured operator torque is exactly 0",
            },
            models_from="lossy",
            gate=True,
        ),
        Study(
            key="reach",
            title="RL operator: bring the slave tip to a target through the delay",
            env_id="PredPDTeleopReach-v0",
            config="operator_engine",
            scenario="reach",
            metric="final_task_error",
            others=("task_error", "rms_coordination_error"),
            profiles=_OPERATOR_PROFILES,
            why="issue 15 asks for a final tip error below 1 cm (the scripted operator: 0.18 cm)",
            task="reach",
            target=0.01,
        ),
        Study(
            key="press",
            title="RL operator: press the wall with a target force through the delay",
            env_id="PredPDTeleopPress-v0",
            config="operator_engine",
            scenario="press",
            metric="task_error",
            others=("final_task_error", "rms_coordination_error"),
            profiles=_OPERATOR_PROFILES,
            why="issue 15 asks for a mean force error over the hold below 20 %",
            task="press",
            target=0.2,
        ),
    )
}


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m baselines.study", description=__doc__.split("\n")[0]
    )
    p.add_argument("--study", nargs="*", default=None, choices=sorted(STUDIES),
                   help="studies to run (default: all)")  # fmt: skip
    p.add_argument("--seeds", nargs="*", type=int, default=None,
                   help="training seeds (default: each study's, 0-4)")  # fmt: skip
    p.add_argument("--episodes", type=int, default=10, help="evaluation seeds per profile")
    p.add_argument("--pybullet-episodes", type=int, default=3,
                   help="evaluation seeds on PyBullet (trained profile)")  # fmt: skip
    p.add_argument("--seed-start", type=int, default=1000)
    p.add_argument("--duration", type=float, default=None, help="shorter episodes (s), tests")
    p.add_argument("--timesteps", type=int, default=None, help="override the training budget")
    p.add_argument("--retrain", action="store_true", help="train even if a model is shipped")
    p.add_argument("--hyperparams", default=None, help="YAML file instead of hyperparams/ppo.yml")
    p.add_argument("--models-dir", default=str(STUDY_MODELS))
    p.add_argument("--log-dir", default=str(LOG_DIR))
    p.add_argument("--out-dir", default=str(RESULTS))
    p.add_argument("--no-readme", action="store_true",
                   help="leave baselines/README.md and docs/learned.md alone")  # fmt: skip
    p.add_argument(
        "--report-only", action="store_true", help="rebuild the report from study_runs.csv"
    )
    p.add_argument(
        "--merge", action="store_true", help="keep the other studies' episodes, report all"
    )
    p.add_argument("--classics", nargs="*", default=None, choices=classics(),
                   help="classical schemes run beside the reference (default: all of"
                   " teleop_gym.control.ALL_CONTROLLERS but delay_free; none: no"
                   " names)")  # fmt: skip
    p.add_argument("--classic-episodes", type=int, default=3,
                   help="evaluation seeds per profile for each classic (the first of the"
                   " study's)")  # fmt: skip
    p.add_argument(
        "--classic-pybullet-episodes",
        type=int,
        default=1,
        help="evaluation seeds on PyBullet for each classic (trained profile)",
    )
    p.add_argument("--grid", action="store_true",
                   help="the grid stage (issue 36): train the grid residuals not shipped, evaluate"
                   " them unbounded and bounded on grid cells beside every classic")  # fmt: skip
    p.add_argument("--grid-report-only", action="store_true",
                   help="the grid stage's tables from grid_learned_runs.csv")  # fmt: skip
    p.add_argument("--workers", type=int, default=1, help="grid stage: processes")
    p.add_argument("--grid-config", default=None, choices=sorted(GRID_CONFIGS),
                   help="grid stage: the config of hyperparams/ppo.yml to train and evaluate"
                   " (default residual_grid_engine; the others' shipped runs stay in the"
                   " tables)")  # fmt: skip
    p.add_argument("--grid-train-only", action="store_true",
                   help="grid stage: train (and ship) the models of --grid-config and --seeds"
                   " not shipped; no evaluation")  # fmt: skip
    p.add_argument("--grid-rates", nargs="+", default=None, choices=sorted(GRID_CONFIGS),
                   metavar="CONFIG",
                   help="measure PPO agent steps/s of these grid configs in one run (each"
                   " trained --timesteps steps, default 131072, seed --seeds[0] or 100, no"
                   " evaluation) and write grid_learned_rates.csv/.md")  # fmt: skip
    p.add_argument(
        "--classics-only",
        action="store_true",
        help="keep the episodes of study_runs.csv, evaluate the classics again",
    )
    return p


CLASSIC = "classic:"  # the model column of a classic's episodes: classic:<controller>
REFERENCE_SCHEME = "predictive_pd"  # the reference's own scheme: its rows are this classic's


def classics() -> tuple[str, ...]:
    """The classical schemes a learned policy is held against: the built-in controllers
    (:data:`teleop_gym.control.ALL_CONTROLLERS`) but ``delay_free``, the ideal no channel
    gives; predictive PD, the reference, among them."""
    from teleop_gym.control import ALL_CONTROLLERS

    return tuple(c for c in ALL_CONTROLLERS if c != "delay_free")


def is_classic(model: Any) -> bool:
    return str(model).startswith(CLASSIC)


def is_policy(model: Any) -> bool:
    """A learned model's episodes (not the reference's, not a classic's)."""
    return model != "reference" and not is_classic(model)


def _num(value: Any) -> float:
    """A metric as a float; NaN for an empty cell (a column of another kind of study)."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def _mean(values) -> float:
    """The mean of the finite ``values``; NaN, without numpy's warning, when there are none."""
    x = np.array([_num(v) for v in values], dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan


def model_name(study: Study, seed: int) -> str:
    return f"{study.key}_ppo_seed{seed}"


def train_models(study: Study, args: argparse.Namespace) -> list[Path]:
    """The study's models (paths without suffix), trained where missing or ``--retrain``;
    a study with ``models_from`` has those of the other study (trained there, not again)."""

    models = Path(args.models_dir)
    if study.models_from is not None:
        base = STUDIES[study.models_from]
        seeds = base.seeds if args.seeds is None else args.seeds
        paths = [models / model_name(base, seed) for seed in seeds]
        missing = [str(p) for p in paths if not p.with_suffix(".json").exists()]
        if missing:
            raise FileNotFoundError(
                f"study {study.key!r} evaluates the models of {base.key!r}; run that study "
                f"first, missing: {missing}"
            )
        return paths
    models.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in study.seeds if args.seeds is None else args.seeds:
        name = model_name(study, seed)
        path = models / name
        if args.retrain or not path.with_suffix(".json").exists():
            argv = ["--algo", "ppo", "--env", study.env_id, "--config", study.config,
                    "--seed", str(seed), "--name", name, "--log-dir", args.log_dir,
                    "--no-progress"]  # fmt: skip
            if args.timesteps:
                argv += ["--timesteps", str(args.timesteps)]
            _train_and_ship(argv, args, name, path, models)
        paths.append(path)
    return paths


def _train_and_ship(argv: list[str], args, name: str, path: Path, models: Path) -> None:
    """Train with ``baselines.train`` (``argv``, plus ``--hyperparams`` if given) and ship the
    run's model, card and learning curve beside ``path`` in ``models``."""
    from . import train  # (SB3 and torch load on first use)

    if args.hyperparams:
        argv = [*argv, "--hyperparams", args.hyperparams]
    train.main(argv)
    run = Path(args.log_dir) / name
    shutil.copy(run / "model.zip", path.with_suffix(".zip"))
    shutil.copy(run / "model.json", path.with_suffix(".json"))
    _write_curve(run, models / f"{name}_curve.csv")


def _write_curve(run_dir: Path, out: Path, points: int = 100) -> None:
    """The training curve (mean episode return of each batch of episodes against agent steps)
    and the evaluation returns, as a small CSV shipped with the model."""
    monitor = np.loadtxt(run_dir / "monitor.csv", delimiter=",", skiprows=2, ndmin=2)
    monitor = monitor.reshape(-1, 3)  # (episodes, (return, length, time)); none: (0, 3)
    steps = np.cumsum(monitor[:, 1])
    returns = monitor[:, 0]
    edges = np.linspace(0, len(returns), min(points, len(returns)) + 1).astype(int)
    rows = [("training", int(steps[b - 1]), float(returns[a:b].mean()))
            for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]  # fmt: skip
    evals = run_dir / "evaluations.npz"
    if evals.exists():
        data = np.load(evals)
        rows += [("evaluation", int(t), float(r.mean()))
                 for t, r in zip(data["timesteps"], data["results"], strict=True)]  # fmt: skip
    with open(out, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(("kind", "timesteps", "mean_return"))
        writer.writerows((k, t, f"{r:.6g}") for k, t, r in rows)


RUN_COLUMNS = ("study", "profile", "backend", "model", "training_seed")


def evaluate_study(study: Study, paths: list[Path], args: argparse.Namespace) -> list[dict]:
    """Episode rows of the reference and of every model, on each profile (numpy) and on the
    trained profile (PyBullet)."""
    from tqdm import tqdm

    seeds = list(range(args.seed_start, args.seed_start + args.episodes))
    jobs = [(label, "numpy", seeds) for label in study.profiles]
    if args.pybullet_episodes > 0:
        jobs.append((study.trained_profile, "pybullet", seeds[: args.pybullet_episodes]))
    rows = []
    steps = [(job, p) for job in jobs for p in (None, *paths)]
    for (label, backend, job_seeds), path in tqdm(steps, desc=study.key, unit="policy"):
        card = None if path is None else json.loads(path.with_suffix(".json").read_text())
        policy = None if path is None else str(path)
        common = dict(delay=study.profiles[label], seeds=job_seeds, duration=args.duration,
                      backend=backend)  # fmt: skip
        if study.kind == "operator":  # the reference: the scripted operator, same targets
            got = evaluate_operator_rows(policy, task=study.task, **common)
        else:
            kwargs = {}
            if path is None:  # the reference (zero residual) sampled at the study's agent step
                from .common import load_config

                config = load_config("ppo", study.env_id, study.config, args.hyperparams)
                kwargs["agent_dt"] = config["env_kwargs"].get("agent_dt")
            if study.gate and path is not None:
                kwargs["gate"] = True
            got = evaluate_policy_rows(policy, scenario=study.scenario, **common, **kwargs)
        for row in got:
            row.update(
                study=study.key,
                profile=label,
                backend=backend,
                model="reference" if path is None else path.name + "+gate" * study.gate,
                training_seed="" if card is None else card["seed"],
            )
            rows.append(row)
    return rows


def evaluate_classics(study: Study, args: argparse.Namespace,
                      cache: dict | None = None) -> list[dict]:  # fmt: skip
    """Episode rows of every classic (``--classics``, all but the reference's own scheme,
    whose rows are the reference's) on the study's cells, through the reference's own
    evaluation (:func:`evaluate_policy_rows` with zero residual at the study's agent step, or
    the scripted operator of :func:`evaluate_operator_rows`), on the first
    ``--classic-episodes`` evaluation seeds of each profile and the first
    ``--classic-pybullet-episodes`` of the PyBullet cell. ``cache``: rows by cell, shared by
    studies on the same cells (a gated study and its ungated one)."""
    from tqdm import tqdm

    names = [c for c in (classics() if args.classics is None else args.classics)
             if c != REFERENCE_SCHEME]  # fmt: skip
    cache = {} if cache is None else cache
    seeds = list(range(args.seed_start, args.seed_start + args.classic_episodes))
    jobs = [(label, "numpy", seeds) for label in study.profiles]
    n_pyb = min(args.classic_pybullet_episodes, args.pybullet_episodes, len(seeds))
    if n_pyb > 0:
        jobs.append((study.trained_profile, "pybullet", seeds[:n_pyb]))
    agent_dt = None
    if study.kind == "residual":
        from .common import load_config

        config = load_config("ppo", study.env_id, study.config, args.hyperparams)
        agent_dt = config["env_kwargs"].get("agent_dt")
    rows = []
    steps = [(job, name) for job in jobs for name in names]
    for (label, backend, job_seeds), name in tqdm(steps, desc=f"{study.key} classics",
                                                  unit="scheme"):  # fmt: skip
        delay = study.profiles[label]
        key = (study.kind, study.scenario, study.task, json.dumps(delay, sort_keys=True),
               backend, name, tuple(job_seeds), args.duration, agent_dt)  # fmt: skip
        if key not in cache:
            common = dict(delay=delay, seeds=job_seeds, duration=args.duration,
                          backend=backend, controller=name)  # fmt: skip
            if study.kind == "operator":
                cache[key] = evaluate_operator_rows(None, task=study.task, **common)
            else:
                cache[key] = evaluate_policy_rows(None, scenario=study.scenario,
                                                  agent_dt=agent_dt, **common)  # fmt: skip
        for row in cache[key]:
            rows.append({**row, "study": study.key, "profile": label, "backend": backend,
                         "model": CLASSIC + name, "training_seed": ""})  # fmt: skip
    return rows


def best_classic(sel: list[dict], metric: str) -> dict | None:
    """The classic with the lowest mean ``metric`` over its finished runs, on the seeds the
    classics ran (the reference, predictive PD, on the same seeds): ``{"name", "score",
    "stable", "runs", "rows"}``; None without a classic's episode; ``name`` ``"none
    finished"`` when no classic finished a run."""
    runs = [r for r in sel if is_classic(r["model"])]
    if not runs:
        return None
    seeds = {r["seed"] for r in runs}
    groups: dict[str, list[dict]] = {}
    for r in runs:
        groups.setdefault(r["model"][len(CLASSIC) :], []).append(r)
    if REFERENCE_SCHEME not in groups:
        reference = [r for r in sel if r["model"] == "reference"]
        groups[REFERENCE_SCHEME] = [r for r in reference if r["seed"] in seeds]
    order = {c: i for i, c in enumerate(classics())}
    scored = []
    for name, rows in groups.items():
        score = _mean(r[metric] for r in rows if r["stable"])
        if math.isfinite(score):
            scored.append((score, order.get(name, len(order)), name, rows))
    if not scored:
        return {"name": "none finished", "score": math.nan, "stable": 0, "runs": 0, "rows": []}
    score, _, name, rows = min(scored, key=lambda x: x[:2])
    return {"name": name, "score": score, "stable": sum(bool(r["stable"]) for r in rows),
            "runs": len(rows), "rows": rows}  # fmt: skip


def paired(sel: list[dict], other: list[dict], metric: str) -> dict:
    """The learned models' change against ``other``'s episodes over the runs that both
    finished (same evaluation seed, neither ended unstable, both metrics finite): per
    training seed the mean difference in % of ``other``'s mean over the same runs, its mean
    and 95 % CI over training seeds (Student's t), the verdict, and ``n``, the pairs used."""
    by_seed = {r["seed"]: r for r in other}
    models = sorted({r["model"] for r in sel if is_policy(r["model"])})
    relative, n = [], 0
    for m in models:
        pairs = [(_num(r[metric]), _num(by_seed[r["seed"]][metric])) for r in sel
                 if r["model"] == m and r["seed"] in by_seed and r["stable"]
                 and by_seed[r["seed"]]["stable"]]  # fmt: skip
        pairs = [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]
        if not pairs:
            continue
        a, b = np.array(pairs, dtype=float).T
        n += len(pairs)
        if b.mean() != 0.0:
            relative.append(100.0 * (a.mean() - b.mean()) / b.mean())
    mean, low, high = interval(relative)
    return {"change": mean, "low": low, "high": high, "n": n, "seeds": len(relative),
            "verdict": verdict(low, high)}  # fmt: skip


AGAINST = ("beats every classic", "beats the reference only", "neither")


def against_classics(vs_reference: str, vs_best: str) -> str:
    """The verdict of a learned policy against the classics from its paired verdicts (over
    the runs that both finished) against the reference and against the best classic:
    ``beats every classic`` when both are ``better``, ``beats the reference only`` when
    the reference's is and the best classic's is decided otherwise, ``neither`` when both
    are decided and the reference's is not ``better``; else undecided (no run that both
    finished, so no interval)."""
    if vs_reference == "better" and vs_best == "better":
        return AGAINST[0]
    if vs_reference == "better" and vs_best != "n/a":
        return AGAINST[1]
    if vs_reference != "n/a" and vs_best != "n/a":
        return AGAINST[2]
    missing = [who for who, v in (("the reference", vs_reference), ("the best classic", vs_best))
               if v == "n/a"]  # fmt: skip
    return "undecided: no interval against " + " and ".join(missing)


CLASSIC_COLUMNS = ("best_classic", "best_classic_score", "best_classic_stable",
                   "vs_reference_change", "vs_reference_low", "vs_reference_high",
                   "vs_reference_n", "vs_best_classic_change", "vs_best_classic_low",
                   "vs_best_classic_high", "vs_best_classic_n", "reference_finished_mean",
                   "policy_finished_mean", "against_classics")  # fmt: skip


def _classic_columns(study: Study, sel: list[dict], metric: str) -> dict:
    """The best classic (chosen on the study's named metric) and, on the named metric's row,
    the paired comparisons over the runs that both finished and the verdict."""
    best = best_classic(sel, study.metric)
    if best is None:
        return {}
    out: dict[str, Any] = {
        "best_classic": best["name"],
        "best_classic_score": _mean(r[metric] for r in best["rows"] if r["stable"]),
        "best_classic_stable": f"{best['stable']}/{best['runs']}",
    }
    if metric != study.metric:
        return out
    ref = [r for r in sel if r["model"] == "reference"]
    vs_ref = paired(sel, ref, metric)
    # the reference is the best classic: held against it on all its seeds
    vs_best = vs_ref if best["name"] == REFERENCE_SCHEME else paired(sel, best["rows"], metric)
    for name, got in (("vs_reference", vs_ref), ("vs_best_classic", vs_best)):
        for key in ("change", "low", "high", "n"):
            out[f"{name}_{key}"] = got[key]
    out["reference_finished_mean"] = _mean(r[metric] for r in ref if r["stable"])
    out["policy_finished_mean"] = _mean(r[metric] for r in sel
                                        if is_policy(r["model"]) and r["stable"])  # fmt: skip
    out["against_classics"] = against_classics(vs_ref["verdict"], vs_best["verdict"])
    return out


def interval(values) -> tuple[float, float, float]:
    """Mean and 95 % confidence interval (Student's t) of the finite ``values``; NaN bounds
    below two (the benchmark's :func:`benchmarks.stats.interval`, without its count)."""
    from benchmarks.stats import interval as t_interval

    mean, low, high, _ = t_interval(list(values))
    return mean, low, high


EFFECT_COLUMNS = ("study", "profile", "backend", "metric", "named", "reference_mean",
                  "policy_mean", "effect", "ci_low", "ci_high", "effect_unit",
                  "training_seeds", "episodes", "stable", "verdict",
                  "reference_stable")  # fmt: skip
# below these reference levels a change is reported in the metric's unit, not in %
NEAR_ZERO = {"final_coordination_error": 1e-3, "time_on_stop_master": 0.05,
             "time_on_stop_slave": 0.05}  # fmt: skip


def effects(study: Study, rows: list[dict]) -> list[dict]:
    """Per (profile, backend, metric): the paired effect in % of the reference, one value per
    training seed, its mean and 95 % CI over training seeds, and the verdict; for an operator
    study, the operators' metric itself with its CI against the study's target."""
    if study.kind == "operator":
        return _operator_effects(study, rows)
    out = []
    for label in study.profiles:
        for backend in ("numpy", "pybullet"):
            sel = [r for r in rows if r["profile"] == label and r["backend"] == backend]
            ref = {r["seed"]: r for r in sel if r["model"] == "reference"}
            models = sorted({r["model"] for r in sel if is_policy(r["model"])})
            if not ref or not models:
                continue
            for metric in (study.metric, *study.others):
                absolute, relative, pol_means = [], [], []
                for m in models:
                    pairs = [(r, ref[r["seed"]]) for r in sel
                             if r["model"] == m and r["seed"] in ref]  # fmt: skip
                    d = np.array([r[metric] - z[metric] for r, z in pairs], dtype=float)
                    level = np.array([z[metric] for _, z in pairs], dtype=float)
                    ok = np.isfinite(d) & np.isfinite(level)
                    if ok.any():
                        absolute.append(float(d[ok].mean()))
                        relative.append(100.0 * d[ok].mean() / level[ok].mean()
                                        if level[ok].mean() != 0.0 else math.nan)  # fmt: skip
                    pol_means.append(_mean(r[metric] for r, _ in pairs))
                ref_mean = _mean(r[metric] for r in ref.values())
                # a reference near zero (the final error of an arm at rest) has no useful
                # percentage: such a change is given in the metric's own unit
                in_pct = abs(ref_mean) > NEAR_ZERO.get(metric, 1e-6)
                mean, low, high = interval(relative if in_pct else absolute)
                n_pol = [r for r in sel if is_policy(r["model"])]
                out.append(
                    {
                        "study": study.key,
                        "profile": label,
                        "backend": backend,
                        "metric": metric,
                        "named": metric == study.metric,
                        "reference_mean": ref_mean,
                        "policy_mean": _mean(pol_means),
                        "effect": mean,
                        "ci_low": low,
                        "ci_high": high,
                        "effect_unit": "%" if in_pct else UNITS.get(metric, ""),
                        "training_seeds": len(absolute),
                        "episodes": len(ref),
                        "stable": f"{sum(bool(r['stable']) for r in n_pol)}/{len(n_pol)}",
                        "reference_stable": f"{sum(bool(r['stable']) for r in ref.values())}/"
                        f"{len(ref)}",
                        "verdict": verdict(low, high),
                        **_classic_columns(study, sel, metric),
                    }
                )
    return out


OPERATOR_COLUMNS = ("study", "profile", "backend", "metric", "named", "target",
                    "scripted_mean", "policy_mean", "ci_low", "ci_high", "seeds_meeting",
                    "training_seeds", "episodes", "stable", "verdict")  # fmt: skip


def _operator_effects(study: Study, rows: list[dict]) -> list[dict]:
    out = []
    for label in study.profiles:
        for backend in ("numpy", "pybullet"):
            sel = [r for r in rows if r["profile"] == label and r["backend"] == backend]
            ref = [r for r in sel if r["model"] == "reference"]
            models = sorted({r["model"] for r in sel if is_policy(r["model"])})
            if not ref or not models:
                continue
            for metric in (study.metric, *study.others):
                per_seed = [_mean(r[metric] for r in sel if r["model"] == m) for m in models]
                mean, low, high = interval(per_seed)
                named = metric == study.metric
                meeting = sum(v < study.target for v in per_seed) if named else ""
                pol = [r for r in sel if is_policy(r["model"])]
                if not named:
                    word = ""
                elif all(v < study.target for v in per_seed):
                    word = "meets the target"
                else:
                    word = "misses the target"
                out.append(
                    {
                        "study": study.key,
                        "profile": label,
                        "backend": backend,
                        "metric": metric,
                        "named": named,
                        "target": study.target if named else math.nan,
                        "scripted_mean": _mean(r[metric] for r in ref),
                        "policy_mean": mean,
                        "ci_low": low,
                        "ci_high": high,
                        "seeds_meeting": meeting,
                        "training_seeds": len(per_seed),
                        "episodes": len(ref),
                        "stable": f"{sum(bool(r['stable']) for r in pol)}/{len(pol)}",
                        "reference_stable": f"{sum(bool(r['stable']) for r in ref)}/{len(ref)}",
                        "verdict": word,
                        **_classic_columns(study, sel, metric),
                    }
                )
    return out


def operator_table(effect_rows: list[dict]) -> str:
    """The markdown table of the RL operators against their targets."""
    lines = [
        "| task | delay | backend | metric | scripted operator | RL operator (95 % CI over"
        " training seeds) | seeds below the target | verdict |",
        "|---|---|---|---|---:|---|---:|---|",
    ]
    for r in effect_rows:
        name = LABELS.get(r["metric"], r["metric"])
        if r["named"]:
            name = f"**{name}** (target < {r['target']:g})"
        ci = f"{r['policy_mean']:.4g}"
        if math.isfinite(r["ci_low"]):
            ci += f" [{r['ci_low']:.4g}, {r['ci_high']:.4g}]"
        seeds = f"{r['seeds_meeting']}/{r['training_seeds']}" if r["named"] else ""
        lines.append(
            f"| {r['study']} | {r['profile']} | {r['backend']} | {name} | "
            f"{r['scripted_mean']:.4g} | {ci} | {seeds} | {r['verdict']} |"
        )
    return "\n".join(lines)


ISSUE_GAIN, ISSUE_SLACK = 20.0, 10.0  # issue 15: >= 20 % better, no worse than 10 % elsewhere


def issue_test(effect_rows: list[dict]) -> list[dict]:
    """Issue 15's test of a residual, per (study, delay, backend): the named metric at least
    20 % better with its whole interval below 0, and no other metric more than 10 % worse:
    each other interval's upper end at most +10 %, or, where the reference is near 0 and the
    change is in the metric's unit, at most the near-0 level itself (:data:`NEAR_ZERO`: below
    it a percentage says nothing). Undecided: a run that ended unstable (with the residual or
    the reference alone: its metrics cover only the ticks before the end), a metric with no
    interval, or a named metric whose reference is near 0 (no percentage to compare)."""
    out = []
    groups: dict[tuple, list[dict]] = {}
    for r in effect_rows:
        if "effect" in r:  # (residual rows only)
            groups.setdefault((r["study"], r["profile"], r["backend"]), []).append(r)
    for (study, profile, backend), rows in groups.items():
        named = next((r for r in rows if r["named"]), None)
        reasons, undecided = [], []
        first = rows[0]
        runs_of = ((first.get("stable", ""), "with the residual"),
                   (first.get("reference_stable", ""), "of the reference alone"))  # fmt: skip
        for runs, who in runs_of:
            k, _, n = runs.partition("/")
            if n and k != n:
                undecided.append(f"{k} of {n} runs {who} stable")
        if named is None:
            undecided.append("no named metric")
        elif named["effect_unit"] != "%" or not math.isfinite(named["ci_high"]):
            undecided.append(f"no interval in % for {named['metric']}")
        elif not (named["ci_high"] < 0 and named["effect"] <= -ISSUE_GAIN):
            reasons.append(f"{named['metric']} {named['effect']:+.1f} % [{named['ci_low']:+.1f}, "
                           f"{named['ci_high']:+.1f}]")  # fmt: skip
        for r in rows:
            if r["named"]:
                continue
            if not math.isfinite(r["ci_high"]):
                undecided.append(f"no interval for {r['metric']}")
                continue
            slack = ISSUE_SLACK if r["effect_unit"] == "%" else NEAR_ZERO.get(r["metric"], 0.0)
            if r["ci_high"] > slack:
                reasons.append(f"{r['metric']} up to {r['ci_high']:+.3g} {r['effect_unit']}")
        if undecided:
            result = "undecided: " + "; ".join(undecided)
            if reasons:
                result += " (and not met: " + "; ".join(reasons) + ")"
        elif reasons:
            result = "not met: " + "; ".join(reasons)
        else:
            result = "met"
        out.append({"study": study, "profile": profile, "backend": backend, "test": result})
    return out


def issue_table(effect_rows: list[dict]) -> str:
    """The markdown table of :func:`issue_test`."""
    lines = [
        f"| study | delay | backend | named metric >= {ISSUE_GAIN:g} % better, no other more"
        f" than {ISSUE_SLACK:g} % worse |",
        "|---|---|---|---|",
    ]
    lines += [f"| {r['study']} | {r['profile']} | {r['backend']} | {r['test']} |"
              for r in issue_test(effect_rows)]  # fmt: skip
    return "\n".join(lines)


def verdict(low: float, high: float) -> str:
    """``better`` when the whole 95 % interval of the change is below zero, ``worse`` when
    above it, else ``no clear change`` (lower is better for every metric here)."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return "n/a"
    if high < 0:
        return "better"
    if low > 0:
        return "worse"
    return "no clear change"


def _write_csv(path: Path, rows: list[dict], columns) -> None:
    """``columns`` of every row (the benchmark's CSV writer); a column a row lacks (another
    kind of study's) is empty."""
    from benchmarks.report import write_csv

    write_csv(path, [{c: row.get(c, "") for c in columns} for row in rows], columns)


def table(effect_rows: list[dict]) -> str:
    """The markdown table of the effects (baselines/README.md and docs/learned.md show it)."""
    lines = [
        "| study | delay | backend | metric | reference | with residual | change (95 % CI over"
        " training seeds) | seeds | verdict |",
        "|---|---|---|---|---:|---:|---|---:|---|",
    ]
    for r in effect_rows:
        name = LABELS.get(r["metric"], r["metric"])
        if r["named"]:
            name = f"**{name}**"
        unit = r["effect_unit"]
        fmt = "{:+.1f}" if unit == "%" else "{:+.3g}"
        ci = "n/a"
        if math.isfinite(r["effect"]):
            ci = f"{fmt.format(r['effect'])} {unit}"
        if math.isfinite(r["ci_low"]):
            ci += f" [{fmt.format(r['ci_low'])}, {fmt.format(r['ci_high'])}]"
        lines.append(
            f"| {r['study']} | {r['profile']} | {r['backend']} | {name} | "
            f"{r['reference_mean']:.4g} | {r['policy_mean']:.4g} | {ci} | "
            f"{r['training_seeds']} x {r['episodes']} | {r['verdict']} |"
        )
    return "\n".join(lines)


def _change(r: dict, who: str) -> str:
    """A paired change column of :func:`classic_table`: ``-12.3 % [-15.0, -9.6] (n 40)``."""
    mean, n = _num(r.get(f"{who}_change")), int(_num(r.get(f"{who}_n")) or 0)
    if not math.isfinite(mean):
        return f"n/a (n {n})"
    text = f"{mean:+.1f} %"
    low, high = _num(r.get(f"{who}_low")), _num(r.get(f"{who}_high"))
    if math.isfinite(low):
        text += f" [{low:+.1f}, {high:+.1f}]"
    return f"{text} (n {n})"


def _unstable(stable: str) -> str:
    """``"43/50"`` stable as ``"7/50"`` unstable."""
    k, _, n = str(stable).partition("/")
    return f"{int(n) - int(k)}/{n}" if n else "n/a"


def classic_table(effect_rows: list[dict]) -> str:
    """The markdown table of the learned policies against the classics, on each study's
    named metric: runs ended unstable and the mean over finished runs of the reference, of
    the best classic and of the learned policy; the paired changes over the runs that both
    finished (n pairs) and the verdict."""
    lines = [
        "| study | delay | backend | metric | reference: unstable, mean of finished | best"
        " classic: unstable, mean of finished | learned: unstable, mean of finished | learned"
        " vs reference, runs both finished | learned vs best classic, runs both finished |"
        " verdict |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in effect_rows:
        if not r["named"] or not r.get("best_classic"):
            continue
        name = LABELS.get(r["metric"], r["metric"])
        best = f"{r['best_classic']}: {_unstable(r['best_classic_stable'])}"
        if math.isfinite(_num(r["best_classic_score"])):
            best += f", {_num(r['best_classic_score']):.4g}"
        lines.append(
            f"| {r['study']} | {r['profile']} | {r['backend']} | {name} | "
            f"{_unstable(r['reference_stable'])}, {_num(r['reference_finished_mean']):.4g} | "
            f"{best} | {_unstable(r['stable'])}, {_num(r['policy_finished_mean']):.4g} | "
            f"{_change(r, 'vs_reference')} | {_change(r, 'vs_best_classic')} | "
            f"{r['against_classics']} |"
        )
    return "\n".join(lines) if len(lines) > 2 else ""


def gate_rows(rows: list[dict]) -> list[dict]:
    """Per gated study's (profile, backend): the runs ended unstable without the gate (the
    study it takes its models from) and with it, and the gated minus the ungated named
    metric over the runs that both finished (same training seed, same evaluation seed), in %
    of the ungated mean per training seed, with its 95 % CI over training seeds."""
    out = []
    for study in STUDIES.values():
        if not study.gate or study.models_from is None:
            continue
        for label in study.profiles:
            for backend in ("numpy", "pybullet"):
                cell = [r for r in rows if r["profile"] == label and r["backend"] == backend
                        and is_policy(r["model"])]  # fmt: skip
                gated = [r for r in cell if r["study"] == study.key]
                plain = [r for r in cell if r["study"] == study.models_from]
                if not gated or not plain:
                    continue
                by_run = {(r["training_seed"], r["seed"]): r for r in plain}
                relative, n = [], 0
                for seed in sorted({r["training_seed"] for r in gated}):
                    pairs = [(_num(g[study.metric]), _num(by_run[k][study.metric]))
                             for g in gated if g["training_seed"] == seed
                             for k in [(seed, g["seed"])]
                             if k in by_run and g["stable"] and by_run[k]["stable"]]  # fmt: skip
                    pairs = [(a, b) for a, b in pairs if math.isfinite(a) and math.isfinite(b)]
                    if not pairs:
                        continue
                    a, b = np.array(pairs, dtype=float).T
                    n += len(pairs)
                    if b.mean() != 0.0:
                        relative.append(100.0 * (a.mean() - b.mean()) / b.mean())
                mean, low, high = interval(relative)
                out.append({
                    "study": study.key, "ungated": study.models_from, "profile": label,
                    "backend": backend, "metric": study.metric,
                    "ungated_unstable": f"{sum(not r['stable'] for r in plain)}/{len(plain)}",
                    "gated_unstable": f"{sum(not r['stable'] for r in gated)}/{len(gated)}",
                    "change": mean, "ci_low": low, "ci_high": high, "n": n,
                    "verdict": verdict(low, high),
                })  # fmt: skip
    return out


def gate_table(rows: list[dict]) -> str:
    """The markdown table of :func:`gate_rows`."""
    lines = [
        "| gated study | delay | backend | metric | runs unstable without the gate | with it |"
        " gated vs ungated, runs both finished | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in gate_rows(rows):
        ci = "n/a" if not math.isfinite(r["change"]) else f"{r['change']:+.1f} %"
        if math.isfinite(r["ci_low"]):
            ci += f" [{r['ci_low']:+.1f}, {r['ci_high']:+.1f}]"
        lines.append(
            f"| {r['study']} | {r['profile']} | {r['backend']} | "
            f"{LABELS.get(r['metric'], r['metric'])} | {r['ungated_unstable']} | "
            f"{r['gated_unstable']} | {ci} (n {r['n']}) | {r['verdict']} |"
        )
    return "\n".join(lines) if len(lines) > 2 else ""


def plot_curves(studies: list[Study], models_dir: Path, out: Path) -> Path | None:
    """Training and evaluation returns of every seed of every study against agent steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    studies = [s for s in studies if s.models_from is None]  # (the others' curves are these)
    if not studies:
        return None
    fig, axes = plt.subplots(1, len(studies), figsize=(6 * len(studies), 4), squeeze=False)
    for ax, study in zip(axes[0], studies, strict=True):
        for path in sorted(models_dir.glob(f"{study.key}_ppo_seed*_curve.csv")):
            seed = path.stem.split("seed")[-1].split("_")[0]
            with open(path) as fh:
                rows = list(csv.DictReader(fh))
            for kind, style in (("training", "-"), ("evaluation", "o")):
                xs = [int(r["timesteps"]) for r in rows if r["kind"] == kind]
                ys = [float(r["mean_return"]) for r in rows if r["kind"] == kind]
                if xs:
                    ax.plot(xs, ys, style, ms=3, label=f"seed {seed} {kind}")
        ax.set_title(study.key)
        ax.set_xlabel("agent steps")
        ax.set_ylabel("episode return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _tables(studies: list[Study], effect_rows: list[dict], rows: list[dict] = ()) -> str:
    """The tables (residuals, operators, against the classics, the gate) of the studies
    run, as baselines/README.md and docs/learned.md show them."""
    parts = []
    residual = [r for r in effect_rows if STUDIES[r["study"]].kind == "residual"]
    operator = [r for r in effect_rows if STUDIES[r["study"]].kind == "operator"]
    if residual:
        parts += [table(residual), issue_table(residual)]
    if operator:
        parts.append(operator_table(operator))
    parts += [classic_table(effect_rows), gate_table(list(rows))]
    return "\n\n".join(p for p in parts if p)


def _classic_note(rows: list[dict]) -> str:
    """What the classics' rows are, with the seeds they ran (from the rows themselves)."""
    runs = [r for r in rows if is_classic(r["model"])]
    if not runs:
        return ""
    names = sorted({r["model"][len(CLASSIC) :] for r in runs}, key=classics().index)
    numpy_seeds = sorted({r["seed"] for r in runs if r["backend"] == "numpy"})
    pyb = sorted({r["seed"] for r in runs if r["backend"] == "pybullet"})

    def span(x: list[int]) -> str:
        return f"{x[0]}-{x[-1]}" if len(x) > 1 else f"{x[0]}" if x else "none"

    return (
        " Classics: the reference (predictive PD) and "
        + ", ".join(names)
        + (" (every built-in scheme but delay_free)" if len(names) == len(classics()) - 1 else "")
        + ", each through the reference's own"
        " evaluation (same cells, operator and noise, zero residual; the scripted operator"
        f" for the operator studies) on evaluation seeds {span(numpy_seeds)} on the numpy"
        f" twin and {span(pyb)} on PyBullet (a subset, `--classic-episodes`,"
        " `--classic-pybullet-episodes`: about 10 CPU minutes for all). The best classic: the"
        " lowest mean of the study's named metric over its finished runs on those seeds. A"
        " learned policy against the reference or the best classic: the paired change over the"
        " runs that both finished (neither ended unstable; n pairs), in % of the other's mean,"
        " per training seed, with the 95 % interval over training seeds; `beats every classic`"
        " when both intervals lie below 0, `beats the reference only` when only the"
        " reference's does, else `neither` (undecided where no run both finished)."
    )


def markdown(studies: list[Study], effect_rows: list[dict], args, seconds: float,
             rows: list[dict] = ()) -> str:  # fmt: skip
    lines = [
        "# Learned policies where the reference is weak, and RL operators",
        "",
        (
            "Rebuilt by `python -m baselines.study --report-only` from `study_runs.csv`"
            " (made by `python -m baselines.study`"
            + (
                ", the classics' episodes by `--classics-only`"
                if any(is_classic(r["model"]) for r in rows)
                else ""
            )
            + ")."
            if args.report_only
            else "The models' and the reference's episodes are those of `study_runs.csv` (made"
            " by `python -m baselines.study`); the classics' were evaluated by `python -m"
            f" baselines.study --classics-only` in {seconds:.0f} s."
            if args.classics_only
            else f"Produced by `python -m baselines.study` in {seconds:.0f} s (training skipped"
            " for shipped models)."
            + (
                " With `--merge`: that run evaluated "
                + ", ".join(f"`{k}`" for k in args.study or STUDIES)
                + "; the other studies' episodes are those already in `study_runs.csv`."
                if args.merge
                else ""
            )
        )
        + " Residuals: each change is the paired difference (residual minus the"
        " reference alone, same evaluation seed and delay) in % of the reference, averaged per"
        " training seed; the interval is the 95 % Student's t interval over training seeds."
        " Operators: the RL operator's metric, averaged per training seed, with the same"
        " interval; the scripted operator on the same targets beside it. Evaluation seeds"
        f" {args.seed_start}-{args.seed_start + args.episodes - 1} on the numpy twin, the"
        f" first {args.pybullet_episodes} on PyBullet; scripted operator noise 0.1 N m"
        " (residual studies); metrics sampled once per agent step (50 ms). Lower is better"
        " for every metric. Reach errors are in m, press errors relative to the target force."
        + _classic_note(list(rows)),
        "",
    ]
    gates = {r["study"]: r for r in gate_rows(list(rows))}
    for study in studies:
        mine = [r for r in effect_rows if r["study"] == study.key]
        lines += [f"## {study.key}: {study.title}", "", f"{study.why}.", ""]
        if study.kind == "residual":
            lines += [table(mine), "", issue_table(mine), ""]
        else:
            lines += [operator_table(mine), ""]
        against = classic_table(mine)
        if against:
            lines += ["Against the classics:", "", against, ""]
        if study.key in gates:
            own = [r for r in rows if r["study"] in (study.key, study.models_from)]
            lines += ["Unstable runs without and with the gate:", "", gate_table(own), ""]
    lines += ["![learning curves](study_curves.png)", ""]
    return "\n".join(lines)


def read_runs(path: Path) -> list[dict]:
    """The episode rows of ``study_runs.csv`` with their numbers as numbers."""
    text = {"study", "profile", "backend", "model", "scenario", "controller", "task",
            "operator", "target"}  # fmt: skip
    rows = []
    with open(path) as fh:
        for raw in csv.DictReader(fh):
            row: dict[str, Any] = {}
            for key, value in raw.items():
                if key in text or value == "":
                    row[key] = value
                elif key == "stable":
                    row[key] = value == "True"
                elif key in ("seed", "training_seed"):
                    row[key] = int(value)
                else:
                    row[key] = float(value)
            rows.append(row)
    return rows


def _union(*groups) -> tuple[str, ...]:
    seen: dict[str, None] = {}
    for group in groups:
        seen.update(dict.fromkeys(group))
    return tuple(seen)


def main(argv: list[str] | None = None) -> dict:
    from .policies import COLUMNS
    from .policies import OPERATOR_COLUMNS as OP_ROW_COLUMNS

    args = _parser().parse_args(argv)
    if args.grid_rates:
        return {"rates": grid_rates(args)}
    if args.grid or args.grid_report_only or args.grid_train_only:
        return grid_stage(args)
    studies = [STUDIES[k] for k in (args.study or STUDIES)]
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    all_rows: list[dict] = []
    all_effects: list[dict] = []
    columns = _union(RUN_COLUMNS, COLUMNS[2:], OP_ROW_COLUMNS[2:])
    saved: list[dict] = []
    keep = args.report_only or args.classics_only  # the episodes of study_runs.csv
    chosen = {s.key for s in studies}
    if keep or (args.merge and (out_dir / "study_runs.csv").exists()):
        saved = read_runs(out_dir / "study_runs.csv")
    if keep:
        studies = [s for s in STUDIES.values() if any(r["study"] == s.key for r in saved)]
        if not args.classics_only:
            studies = [s for s in studies if s.key in chosen]
    run = {} if keep else {s.key: s for s in studies}
    # the studies whose classics run now: those evaluated, or with --classics-only those named
    classic_run = set() if args.report_only else chosen if args.classics_only else set(run)
    if args.merge and not keep:  # the others' episodes as they are, in order
        studies = [s for s in STUDIES.values()
                   if s.key in run or any(r["study"] == s.key for r in saved)]  # fmt: skip
    cache: dict = {}
    classic_seconds = 0.0
    for study in studies:
        if study.key in run:
            rows = evaluate_study(study, train_models(study, args), args)
        else:
            rows = [r for r in saved if r["study"] == study.key]
        if study.key in classic_run:
            rows = [r for r in rows if not is_classic(r["model"])]
            tic = time.perf_counter()
            rows += evaluate_classics(study, args, cache)
            classic_seconds += time.perf_counter() - tic
        all_rows += rows
        all_effects += effects(study, rows)
    seconds = time.perf_counter() - start
    if classic_run:
        print(f"classics: {classic_seconds:.0f} s wall for {sorted(classic_run)}")
    if not args.report_only:
        _write_csv(out_dir / "study_runs.csv", all_rows, columns)
    _write_csv(out_dir / "study.csv", all_effects,
               _union(EFFECT_COLUMNS, OPERATOR_COLUMNS, CLASSIC_COLUMNS))  # fmt: skip
    plot_curves(studies, Path(args.models_dir), out_dir / "study_curves.png")
    (out_dir / "study.md").write_text(markdown(studies, all_effects, args, seconds, all_rows))
    if not args.no_readme:
        from benchmarks.report import update_readme_section

        body = _tables(studies, all_effects, all_rows)
        for page in README_PAGES:
            update_readme_section(page, README_MARKERS, body, "study-table")
    print(f"wrote {out_dir}/study.csv, study_runs.csv, study.md, study_curves.png "
          f"in {seconds:.0f} s")  # fmt: skip
    return {"rows": all_rows, "effects": all_effects}


# --- the grid stage (issue 36): one domain-randomised residual beside every classic -------

GRID_KEY = "grid_residual"  # its models: models/study/grid_residual_ppo_seed<S>
GRID_ENV, GRID_CONFIG = "PredPDTeleop-Case1.2-v0", "residual_grid_engine"
# each grid config of hyperparams/ppo.yml (PredPDTeleop-Case1.2-v0) -> the key of its models
# (models/study/<key>_ppo_seed<S>) and of its rows in the tables (<key>_s<S>[_bounded])
GRID_CONFIGS = {
    GRID_CONFIG: GRID_KEY,
    "residual_grid_large": "grid_large",  # large-batch PPO (256 envs x 64 steps, 5 epochs)
    "residual_grid_large_stack4": "grid_stack4",  # the same, the last 4 observations
}
GRID_SEEDS = (100, 200, 300, 400, 500)  # training seeds: envs seed..seed+63, none a grid seed
ENERGY_BUDGET = 1.0  # J: the safety layer's budget (ResidualHalf), fixed before evaluation
GRID_MARKERS = ("<!-- grid-learned:start -->", "<!-- grid-learned:end -->")
BOUNDED = "_bounded"


def grid_eval_config():
    """The grid cells the learned residuals are evaluated on (a subset of ``python -m
    benchmarks.grid``'s, the same seeds, operator noise and loss draws): contact, constant
    delay, round trips 0.4, 0.8 and 1.1 s without loss and with 200 ms outages, and the
    1e5 N/m wall at a 0.2 s round trip (a boundary cell); the first 2 of the grid's seeds."""
    from benchmarks.grid import GridConfig

    return GridConfig(round_trips=(0.4, 0.8, 1.1), losses=("none", "outages_200ms"),
                      profiles=("constant",), tasks=("contact",), seeds=2,
                      settings=("wall_1e5",), ladder=(0.1,), boundary_seeds=2)  # fmt: skip


def held_out(cell: dict, training: dict) -> str:
    """How a grid cell relates to the training distribution (the config's ``env_kwargs``):
    ``interpolation`` or ``extrapolation`` per axis (delay, loss, wall stiffness)."""
    delays, losses = [], set()
    for spec in training.get("delay_choices", ()):
        inner = spec.get("delay", spec) if isinstance(spec, dict) and "delay" in spec else spec
        if isinstance(spec, dict) and "loss" in spec:
            losses.add(json.dumps(spec["loss"], sort_keys=True))
        delays.append(float(inner["mean"]) if isinstance(inner, dict) else float(inner))
    t = 0.5 * float(cell["round_trip_s"])
    parts = []
    if delays:
        inside = min(delays) <= t <= max(delays) and t not in delays
        parts.append(f"delay {'interpolation' if inside else 'extrapolation'}"
                     if t not in delays else "delay trained")  # fmt: skip
    loss = cell["loss"]
    parts.append("loss trained" if loss == "none" or loss == "bursts_50ms" else
                 f"loss held out ({loss})")  # fmt: skip
    lo, hi = training.get("wall_stiffness_range", (5000.0, 5000.0))
    k = 1e5 if cell["setting"] == "wall_1e5" else 5000.0
    parts.append("wall interpolation" if lo <= k <= hi else "wall extrapolation")
    return ", ".join(parts)


def load_training_kwargs(hyperparams: str | None = None) -> dict:
    """The grid residuals' training ``env_kwargs`` (``hyperparams/ppo.yml``)."""
    from .common import load_config

    return load_config("ppo", GRID_ENV, GRID_CONFIG, hyperparams)["env_kwargs"]


GRID_TIMESTEPS = 196_608  # 3 x 65,536 agent steps per seed: what fit here (see the cards)
# the budget per seed of each config (--timesteps overrides) and the evaluation interval
GRID_BUDGETS = {GRID_CONFIG: (GRID_TIMESTEPS, 65_536),
                "residual_grid_large": (1_048_576, 262_144),  # 64 rollouts of 16,384
                "residual_grid_large_stack4": (1_048_576, 262_144)}  # fmt: skip
GRID_RATE_STEPS = 131_072  # --grid-rates: agent steps per config (--timesteps overrides)
GRID_NOTES = {
    "trained_on": "case 1.2 (the grid's contact task, its whole 42 s protocol), residual on the"
    " master half of predictive PD, {n_envs} envs of the batched engine{stack}, each episode"
    " drawn from:"
    " one-way delay 0.05, 0.15, 0.25, 0.35 or 0.45 s, constant, as T (1 + 0.4 sin t), or"
    " constant with Gilbert-Elliott loss (10 %, 50 ms bursts); wall log-uniform on 2e3-2e4"
    " N/m; operator noise uniform on 0-0.1 N m (env_kwargs)",
    "held_out": "the grid's cells: round trips 0.4 and 0.8 s (delay interpolation), 1.1 s"
    " (extrapolation), 200 ms outages (a loss not trained), the 1e5 N/m wall (stiffness"
    " extrapolation); the grid's operator seeds 0-1 (training envs seeded from the training"
    " seed on, 100 and up; EvalCallback seeds 10,000 and up)",
    "budget": "{n:,} agent steps per seed ({k:g} PPO rollouts of 64 envs x 1024 steps): the"
    " agent steps/s measured here (agent_steps_per_s: 64 envs, one torch thread, 2 cores"
    " shared with other work) put 1M steps per seed past the session's training time; the"
    " issue's 10M would take hours per seed here",
}
# the budget's reason per config (the cards' "budget"); {n}: agent steps, {r}: rollouts
GRID_BUDGET_NOTES = {
    "residual_grid_large": "{n:,} agent steps per seed ({r:g} PPO rollouts of 256 envs x 64"
    " steps), 5 seeds: the large-batch config's rate measured here (results/"
    "grid_learned_rates.md: 6,620 agent steps/s on one niced core of 2, 9.5x the first"
    " config's) puts the issue's 5 x 10M at over 2 hours of training even at that rate, and"
    " the runs got a fifth to a half of it beside the host's other work (agent_steps_per_s;"
    " load 8-11 on 2 cores): 7 runs of 1M (these 5 seeds and the 2 frame-stacking runs) were the"
    " largest equal budget that fit in the about 90 minutes of one core this session had for"
    " training. Whether more steps would help is read from the learning curves"
    " (results/grid_learned_configs.md: the training return over the 40-50 % and the last"
    " 10 % of the episodes, the evaluation returns at half the budget and at the end)",
    "residual_grid_large_stack4": "{n:,} agent steps per seed ({r:g} PPO rollouts of 256 envs"
    " x 64 steps), 2 seeds (100, 200): the frame-stacking measurement, the same budget and"
    " seeds as grid_large's seeds 100 and 200 (its arm without a history)",
}


def annotate_grid_card(path: Path) -> dict:
    """The shipped card of a grid residual with what it was trained on, what was held out,
    its budget, the agent steps/s of its run (from its own ``n_timesteps`` and
    ``training_time_s``) and its return on the training range (:func:`range_return`);
    written back when it lacks them."""
    from .common import frame_stack

    card_path = path.with_suffix(".json")
    card = json.loads(card_path.read_text())
    n = int(card["n_timesteps"])
    config = card.get("config", GRID_CONFIG)
    stack = frame_stack(card.get("hyperparams"))
    rollout = int(card.get("n_envs", 64)) * int(card["hyperparams"].get("n_steps", 2048))
    budget = (GRID_BUDGET_NOTES[config].format(n=n, r=n / rollout) if config in GRID_BUDGET_NOTES
              else GRID_NOTES["budget"].format(n=n, k=n / 65536))  # fmt: skip
    trained_on = GRID_NOTES["trained_on"].format(
        n_envs=card.get("n_envs", 64),
        stack=f", the policy seeing its last {stack} observations" if stack > 1 else "",
    )
    notes = {**GRID_NOTES, "trained_on": trained_on, "budget": budget,
             "agent_steps_per_s": round(n / card["training_time_s"], 1)}  # fmt: skip
    if "range_return" not in card:
        notes["range_return"] = range_return(path)
    if "range_reference" not in card:  # the zero residual on the same episodes
        notes["range_reference"] = range_return(path, reference=True)
    if any(card.get(k) != v for k, v in notes.items()):
        card.update(notes)
        card_path.write_text(json.dumps(card, indent=2) + "\n")
    return card


RANGE_EPISODES, RANGE_SEED = 32, 20_000  # the training-range evaluation: envs 20000-20031


def range_return(path: Path, episodes: int = RANGE_EPISODES, seed: int = RANGE_SEED,
                 reference: bool = False) -> dict:  # fmt: skip
    """The model's mean episode return (deterministic, the training reward with its
    termination penalty) over ``episodes`` episodes of its training range (the card's
    ``env_kwargs``, domain randomisation included) on the batched engine, env ``i`` seeded
    ``seed + i`` (none a training or EvalCallback seed); with its frame stack if it has one.
    Also how many of the episodes ended unstable. ``reference``: the zero residual
    (predictive PD alone) on the same episodes instead of the model."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecFrameStack

    from .common import frame_stack, make_vec_env

    card = json.loads(path.with_suffix(".json").read_text())
    env = make_vec_env(card["env_id"], episodes, seed, card["env_kwargs"], card["reward"])
    stack = frame_stack(card.get("hyperparams"))
    if stack > 1:
        env = VecFrameStack(env, stack)
    model = None if reference else PPO.load(str(path.with_suffix(".zip")), device="cpu")
    obs = env.reset()
    total = np.zeros(episodes)
    live = np.ones(episodes, dtype=bool)
    unstable = 0
    while live.any():
        if model is None:
            action = np.zeros((episodes, 2))
        else:
            action, _ = model.predict(obs, deterministic=True)
        obs, reward, done, infos = env.step(action)
        total[live] += reward[live]
        for i in np.flatnonzero(done & live):
            unstable += not infos[i].get("TimeLimit.truncated", False)
        live &= ~done
    env.close()
    return {"episodes": episodes, "seeds": f"{seed}-{seed + episodes - 1}",
            "mean": round(float(total.mean()), 2), "unstable": int(unstable)}  # fmt: skip


def grid_config(args: argparse.Namespace) -> tuple[str, str]:
    """``(config, key)`` of the grid stage's ``--grid-config`` (default :data:`GRID_CONFIG`)."""
    config = getattr(args, "grid_config", None) or GRID_CONFIG
    return config, GRID_CONFIGS[config]


def train_grid_models(args: argparse.Namespace) -> list[Path]:
    """The grid residuals of ``--grid-config`` and ``--seeds`` (default :data:`GRID_SEEDS`),
    trained where not shipped (``--retrain``: again), at ``--timesteps`` (default the
    config's :data:`GRID_BUDGETS`)."""

    config, key = grid_config(args)
    steps, every = GRID_BUDGETS[config]
    models = Path(args.models_dir)
    models.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in GRID_SEEDS if args.seeds is None else args.seeds:
        name = f"{key}_ppo_seed{seed}"
        path = models / name
        if args.retrain or not path.with_suffix(".json").exists():
            argv = ["--algo", "ppo", "--env", GRID_ENV, "--config", config, "--seed",
                    str(seed), "--timesteps", str(args.timesteps or steps),
                    "--eval-freq", str(every), "--name", name, "--log-dir", args.log_dir,
                    "--no-progress"]  # fmt: skip
            if config != GRID_CONFIG:  # (the first config's models kept the default)
                argv += ["--checkpoint-freq", str(every)]
            _train_and_ship(argv, args, name, path, models)
        annotate_grid_card(path)
        paths.append(path)
    return paths


def _grid_factory(path: str, budget: float | None, label: str):
    from .policies import residual_controller

    return residual_controller(path, label=label, energy_budget=budget)


def grid_models(models_dir: Path, key: str = GRID_KEY) -> list[Path]:
    """The shipped grid residuals of ``key`` (paths without suffix), by training seed."""
    found = sorted(models_dir.glob(f"{key}_ppo_seed*.json"),
                   key=lambda p: int(p.stem.split("seed")[-1]))  # fmt: skip
    return [p.with_suffix("") for p in found]


def policy_name(path: Path, bounded: bool = False) -> str:
    """The rows' label of a grid model: ``<key>_s<seed>``, ``_bounded`` behind the rule."""
    key, seed = path.name.split("_ppo_seed")
    return f"{key}_s{seed}" + (BOUNDED if bounded else "")


def policy_order(name: str) -> tuple[int, int, str]:
    """Rows of the grid stage in order: by config (:data:`GRID_CONFIGS`), then seed."""
    key, _, rest = name.rpartition("_s")
    keys = list(GRID_CONFIGS.values())
    head = rest.split("_")[0]  # (another name, e.g. a user's: after the grid's, by name)
    return (keys.index(key) if key in keys else len(keys), int(head) if head.isdigit() else -1,
            name)  # fmt: skip


def grid_cards(models_dir: Path) -> list[dict]:
    """The cards of every shipped grid model (all of :data:`GRID_CONFIGS`)."""
    return [json.loads(m.with_suffix(".json").read_text())
            for key in GRID_CONFIGS.values() for m in grid_models(models_dir, key)]  # fmt: skip


def evaluate_grid(models: list[Path], workers: int = 1) -> list[dict]:
    """Run rows (``grid_runs.csv``'s columns) of every model, unbounded and behind the safety
    layer (``ENERGY_BUDGET``), on :func:`grid_eval_config`'s cells."""
    from functools import partial

    from benchmarks import grid

    cfg = grid_eval_config()
    rows = []
    for path in models:
        for budget in (None, ENERGY_BUDGET):
            name = policy_name(path, budget is not None)
            factory = partial(_grid_factory, str(path), budget, name)
            rows += grid.evaluate(factory, name, cfg, workers=workers, progress=False)
    return rows


RULE_CELL = (0.8, "none", 0)  # round trip (s), loss, seed: a contact cell of the grid stage
RULE_COLUMNS = ("policy", "round_trip_s", "loss", "seed", "budget_J", "energy_max_J",
                "energy_end_J", "cut_ticks", "ticks", "rms_force_error_contact")  # fmt: skip


def rule_record(path: Path) -> dict:
    """What the safety layer did to the model ``path`` on one grid cell (:data:`RULE_CELL`,
    the whole contact protocol): the observed energy's largest and final value (J) and the
    ticks at which the rule scaled the residual down, with :data:`ENERGY_BUDGET`."""
    from benchmarks import grid
    from benchmarks._common import play_config, play_duration
    from teleop_gym.runner import run_config

    from .policies import residual_controller

    rt, loss, seed = RULE_CELL
    cfg = grid.GridConfig(round_trips=(rt,), losses=(loss,), profiles=("constant",),
                          tasks=("contact",), seeds=2, settings=())  # fmt: skip
    p = next(p for key, p in grid.plays(cfg, "pd") if key[0] == "grid" and p.seed == seed)
    ctrl = residual_controller(str(path), energy_budget=ENERGY_BUDGET)
    config = play_config(p, ctrl)
    metrics = run_config(config, p.seed, delay_free_partner=False).metrics
    half = config.controller.master if ctrl.master.energy_budget else config.controller.slave
    return {"policy": policy_name(path, True), "round_trip_s": rt,
            "loss": loss, "seed": seed, "budget_J": ENERGY_BUDGET,
            "energy_max_J": half.energy_max, "energy_end_J": half.energy,
            "cut_ticks": half.cut_ticks, "ticks": round(play_duration(p) / 1e-3),
            "rms_force_error_contact": metrics["rms_force_error_contact"]}  # fmt: skip


def rule_markdown(records: list[dict]) -> str:
    """The safety layer's record per bounded policy, as sentences."""
    lines = []
    for r in records:
        lines.append(
            f"- `{r['policy']}` (round trip {float(r['round_trip_s']):g} s, loss"
            f" {r['loss']}, seed {int(r['seed'])}, budget {float(r['budget_J']):g} J): the"
            f" observed energy peaks at {float(r['energy_max_J']):.3g} J and ends at"
            f" {float(r['energy_end_J']):.3g} J; the rule scaled the residual down at"
            f" {int(r['cut_ticks'])} of {int(r['ticks'])} ticks."
        )
    return "\n".join(lines)


def _cells_of(rows: list[dict]) -> dict[tuple, dict[str, list[dict]]]:
    from benchmarks.grid import CELL_KEYS

    keys = [k for k in CELL_KEYS if k != "controller"]
    out: dict[tuple, dict[str, list[dict]]] = {}
    for r in rows:
        if r["part"] == "delay_free":
            continue
        out.setdefault(tuple(r[k] for k in keys), {}).setdefault(r["controller"], []).append(r)
    return out


GRID_VERDICTS = ("better than every classic", "better than the reference only",
                 "no better than the reference")  # fmt: skip


def beats(mine: list[dict], other: list[dict], metric: str) -> tuple[bool, dict]:
    """Whether the runs ``mine`` beat ``other`` on the same seeds: fewer failed runs
    (oscillating, growing, diverged), or as many and the paired score difference (mine minus
    other, seed by seed, over the seeds neither failed) has its whole 95 % Student's t
    interval below 0. Also the paired difference ``{"change", "low", "high", "n",
    "fails"}``."""
    from benchmarks.grid import FAILED
    from benchmarks.stats import interval as t_interval

    by_seed = {r["seed"]: r for r in other}
    runs = [(r, by_seed[r["seed"]]) for r in mine if r["seed"] in by_seed]
    fails_a = sum(a["outcome"] in FAILED for a, _ in runs)
    fails_b = sum(b["outcome"] in FAILED for _, b in runs)
    diffs = [a[metric] - b[metric] for a, b in runs
             if a["outcome"] not in FAILED and b["outcome"] not in FAILED
             and math.isfinite(a[metric]) and math.isfinite(b[metric])]  # fmt: skip
    mean, low, high, n = t_interval(diffs)
    got = {"change": mean, "low": low, "high": high, "n": n, "fails": (fails_a, fails_b)}
    if fails_a != fails_b:
        return fails_a < fails_b, got
    return bool(math.isfinite(high) and high < 0), got


def grid_verdicts(learned: list[dict], builtin: list[dict], training: dict) -> list[dict]:
    """Per grid cell and learned policy: its outcome and score beside the reference's
    (predictive PD, its base) and the best classic's (the grid's rows, same cells and seeds),
    the paired differences, and the verdict (:data:`GRID_VERDICTS`): better than every
    classic when it :func:`beats` each of them, better than the reference only when it
    beats predictive PD alone, else no better than the reference."""
    from benchmarks.grid import FAILED, GRID_CONTROLLERS, SCORES, worst

    seeds = {r["seed"] for r in learned}
    cells = _cells_of(learned + [r for r in builtin if r["seed"] in seeds])
    out = []
    for key, by in cells.items():
        cell = dict(zip(("part", "task", "setting", "profile", "round_trip_s", "loss"), key,
                        strict=True))  # fmt: skip
        metric = SCORES[cell["task"]]
        classics_here = [c for c in GRID_CONTROLLERS if c in by]
        if "predictive_pd" not in classics_here:
            continue

        def summary(runs, metric=metric):
            ok = [r[metric] for r in runs if r["outcome"] not in FAILED]
            return (worst([r["outcome"] for r in runs]),
                    sum(r["outcome"] in FAILED for r in runs), _mean(ok))  # fmt: skip

        def rank(c, summary=summary, by=by):  # fewest failed runs, then the lowest score
            _, fails, score = summary(by[c])
            return fails, score if math.isfinite(score) else math.inf

        ranked = sorted(classics_here, key=rank)
        best = ranked[0]
        for name in sorted(c for c in by if c not in GRID_CONTROLLERS):
            mine = by[name]
            wins = {c: beats(mine, by[c], metric) for c in classics_here}
            if all(w for w, _ in wins.values()):
                word = GRID_VERDICTS[0]
            elif wins["predictive_pd"][0]:
                word = GRID_VERDICTS[1]
            else:
                word = GRID_VERDICTS[2]
            outcome_l, fails_l, score_l = summary(mine)
            outcome_r, fails_r, score_r = summary(by["predictive_pd"])
            outcome_b, fails_b, score_b = summary(by[best])
            vs_ref, vs_best = wins["predictive_pd"][1], wins[best][1]
            out.append({**cell, "held_out": held_out(cell, training), "policy": name,
                        "runs": len(mine), "outcome": outcome_l, "unstable": fails_l,
                        "score": score_l, "reference_outcome": outcome_r,
                        "reference_unstable": fails_r, "reference_score": score_r,
                        "best_classic": best, "best_classic_outcome": outcome_b,
                        "best_classic_unstable": fails_b, "best_classic_score": score_b,
                        "vs_reference": vs_ref["change"], "vs_reference_low": vs_ref["low"],
                        "vs_reference_high": vs_ref["high"], "vs_reference_n": vs_ref["n"],
                        "vs_best": vs_best["change"], "vs_best_low": vs_best["low"],
                        "vs_best_high": vs_best["high"], "vs_best_n": vs_best["n"],
                        "classics_beaten": sum(w for w, _ in wins.values()),
                        "classics": len(wins), "verdict": word,
                        "score_metric": metric})  # fmt: skip
    out.sort(key=lambda r: (r["part"], r["setting"], r["round_trip_s"], r["loss"],
                            policy_order(r["policy"])))  # fmt: skip
    return out


GRID_COLUMNS = ("part", "task", "setting", "profile", "round_trip_s", "loss", "held_out",
                "policy", "runs", "outcome", "unstable", "score", "reference_outcome",
                "reference_unstable", "reference_score", "best_classic", "best_classic_outcome",
                "best_classic_unstable", "best_classic_score", "vs_reference",
                "vs_reference_low", "vs_reference_high", "vs_reference_n", "vs_best",
                "vs_best_low", "vs_best_high", "vs_best_n", "classics_beaten", "classics",
                "verdict", "score_metric")  # fmt: skip


def _diff(mean: float, low: float, high: float, n: int) -> str:
    if not math.isfinite(mean):
        return f"n/a (n {n})"
    text = f"{mean:+.3g}"
    if math.isfinite(low):
        text += f" [{low:+.3g}, {high:+.3g}]"
    return f"{text} (n {n})"


def _score(outcome: str, unstable: int, runs: int, score: float) -> str:
    return f"{outcome}, {unstable}/{runs} unstable, {score:.4g}"


def grid_summary(verdicts: list[dict], learned: list[dict]) -> list[dict]:
    """Per learned policy: cells better than every classic, better than the reference only,
    no better, and its unstable runs (oscillating, growing, diverged) of all its runs."""
    from benchmarks.grid import FAILED

    out = []
    for name in sorted({v["policy"] for v in verdicts}, key=policy_order):
        mine = [v for v in verdicts if v["policy"] == name]
        runs = [r for r in learned if r["controller"] == name and r["part"] != "delay_free"]
        out.append({"policy": name, "cells": len(mine),
                    **{w: sum(v["verdict"] == w for v in mine) for w in GRID_VERDICTS},
                    "unstable_runs": sum(r["outcome"] in FAILED for r in runs),
                    "runs": len(runs)})  # fmt: skip
    return out


def grid_markdown(verdicts: list[dict], summary: list[dict], board_md: str) -> str:
    """The grid stage's tables: the summary per policy, the verdict per cell, the
    leaderboard over the evaluated cells."""
    lines = []
    for s in summary:
        lines.append(
            f"- `{s['policy']}`: better than every classic in {s[GRID_VERDICTS[0]]} of"
            f" {s['cells']} cells, better than the reference only in {s[GRID_VERDICTS[1]]},"
            f" no better than the reference in {s[GRID_VERDICTS[2]]}; {s['unstable_runs']}"
            f" of its {s['runs']} runs unstable (oscillating, growing or diverged)."
        )
    lines += [
        "",
        "| learned policy | cells | better than every classic | better than the reference"
        " only | no better than the reference | unstable runs |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for s in summary:
        lines.append(
            f"| `{s['policy']}` | {s['cells']} | "
            + " | ".join(str(s[w]) for w in GRID_VERDICTS)
            + f" | {s['unstable_runs']}/{s['runs']} |"
        )
    lines += [
        "",
        "| cell | held out | policy | learned | reference (predictive PD) | best classic |"
        " learned - reference (N m) | learned - best classic (N m) | verdict |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for v in verdicts:
        cell = f"{v['setting']}, {v['profile']}, {v['round_trip_s']:g} s, {v['loss']}"
        lines.append(
            f"| {cell} | {v['held_out']} | `{v['policy']}` | "
            f"{_score(v['outcome'], v['unstable'], v['runs'], v['score'])} | "
            f"{_score(v['reference_outcome'], v['reference_unstable'], v['runs'], v['reference_score'])} | "  # noqa: E501
            f"{v['best_classic']}: {_score(v['best_classic_outcome'], v['best_classic_unstable'], v['runs'], v['best_classic_score'])} | "  # noqa: E501
            f"{_diff(v['vs_reference'], v['vs_reference_low'], v['vs_reference_high'], v['vs_reference_n'])} | "  # noqa: E501
            f"{_diff(v['vs_best'], v['vs_best_low'], v['vs_best_high'], v['vs_best_n'])} | "
            f"{v['verdict']} |"
        )
    return "\n".join(lines) + "\n\n" + board_md


def read_rule(path: Path) -> list[dict]:
    """The rows of ``grid_learned_rule.csv`` (:data:`RULE_COLUMNS`)."""
    with open(path, newline="") as fh:
        return [{k: v if k in ("policy", "loss") else float(v) for k, v in r.items()}
                for r in csv.DictReader(fh)]  # fmt: skip


def grid_report(learned: list[dict], out_dir: Path, training: dict,
                pages: tuple[Path, ...] = (), rules: list[dict] = (), cards: list[dict] = (),
                models_dir: Path | None = None) -> dict:  # fmt: skip
    """Verdicts, summary and leaderboard of the learned rows beside the shipped grid's
    (``benchmarks/results/grid_runs.csv``) on the same cells and seeds; writes
    ``grid_learned.csv``, ``grid_learned_leaderboard.csv``, ``grid_learned.md`` and the
    ``grid-learned`` section of ``pages``; with the models' ``cards`` (and their curves in
    ``models_dir``) also the configs' comparison (:func:`config_rows`),
    ``grid_learned_configs.csv`` and ``.md``, appended to the section."""
    from benchmarks import grid

    # the paper's rows (the common tuning rule's rows rank in the grid's own second board)
    builtin = [r for r in grid.load_runs() if r["controller"] in grid.GRID_CONTROLLERS]
    verdicts = grid_verdicts(learned, builtin, training)
    summary = grid_summary(verdicts, learned)
    keys = {(r["part"], r["task"], r["setting"], r["profile"], r["round_trip_s"], r["loss"],
             r["seed"]) for r in learned}  # fmt: skip
    same = [r for r in builtin if (r["part"], r["task"], r["setting"], r["profile"],
                                   r["round_trip_s"], r["loss"], r["seed"]) in keys]  # fmt: skip
    board = grid.leaderboard(same + learned)
    cfg = grid_eval_config()
    board_md = (
        grid.leaderboard_markdown(board, cfg)
        .replace("x constant and time-varying delay;", "x constant delay;")
        .replace(
            "Generated by `python -m benchmarks.grid` from `benchmarks/results/grid_runs.csv`.",
            "The classics' runs are those of `benchmarks/results/grid_runs.csv` on the same cells"
            " and seeds; generated by `python -m baselines.study --grid-report-only` from"
            " `baselines/results/grid_learned_runs.csv`.",
        )
    )
    _write_csv(out_dir / "grid_learned.csv", verdicts, GRID_COLUMNS)
    _write_csv(out_dir / "grid_learned_leaderboard.csv", board, grid.LEADER_COLUMNS)
    body = grid_markdown(verdicts, summary, board_md)
    configs = config_rows(cards, summary, models_dir) if cards else []
    if configs:
        _write_csv(out_dir / "grid_learned_configs.csv", configs, CONFIG_COLUMNS)
        table_md = config_markdown(configs)
        stacking = stack_rows(configs)
        if stacking:
            _write_csv(out_dir / "grid_learned_stacking.csv", stacking, STACK_COLUMNS)
            table_md += "\n" + stack_markdown(stacking)
        (out_dir / "grid_learned_configs.md").write_text(
            "# The grid residuals per config and training seed\n\n" + table_md
        )
        body += "\n" + table_md
    if rules:
        body += (
            "\nThe safety layer's observer (`energy_budget`) on one cell, the whole protocol"
            " (`grid_learned_rule.csv`):\n\n" + rule_markdown(rules) + "\n"
        )
    (out_dir / "grid_learned.md").write_text(
        "# One domain-randomised residual beside every classic, on grid cells\n\n" + body
    )
    from benchmarks.report import update_readme_section

    for page in pages:
        update_readme_section(page, GRID_MARKERS, body.rstrip("\n"), "grid-learned")
    return {"verdicts": verdicts, "summary": summary, "leaderboard": board}


CONFIG_COLUMNS = ("policy", "config", "seed", "frame_stack", "n_envs", "n_timesteps",
                  "training_time_s", "agent_steps_per_s", "train_return_40_50",
                  "train_return_90_100", "eval_return_half", "eval_return_final",
                  "range_return", "range_reference", "range_unstable", "range_episodes",
                  "better_than_every_classic",
                  "better_than_the_reference_only", "cells", "unstable_runs",
                  "runs")  # fmt: skip


def curve_points(path: Path) -> dict:
    """From a model's ``_curve.csv``: the mean training return (stochastic, on the training
    range) over the 40-50 % and the last 10 % of its training episodes in order (the curve's
    training points, equal groups of episodes), and the EvalCallback returns
    (deterministic, the env's nominal cell) at the evaluation nearest half the budget and at
    the last."""
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    train = [(int(r["timesteps"]), float(r["mean_return"])) for r in rows
             if r["kind"] == "training"]  # fmt: skip
    evals = [(int(r["timesteps"]), float(r["mean_return"])) for r in rows
             if r["kind"] == "evaluation"]  # fmt: skip
    end = max([t for t, _ in train + evals], default=0)

    def window(lo, hi):
        a = int(lo * len(train))
        b = max(a + 1, int(hi * len(train)))  # (at least one point)
        return _mean([x for _, x in train[a:b]])

    half = min(evals, key=lambda e: abs(e[0] - end / 2)) if evals else (0, math.nan)
    return {"train_return_40_50": window(0.4, 0.5), "train_return_90_100": window(0.9, 1.0),
            "eval_return_half": half[1],
            "eval_return_final": evals[-1][1] if evals else math.nan}  # fmt: skip


def config_rows(cards: list[dict], summary: list[dict], models_dir: Path | None) -> list[dict]:
    """One row per grid model: its config, budget, training time and rate, its learning
    curve's points (:func:`curve_points`), its return on the training range
    (:func:`range_return`, from the card) and its grid summary (unbounded)."""
    from .common import frame_stack

    by_policy = {s["policy"]: s for s in summary}
    out = []
    for card in cards:
        key = GRID_CONFIGS.get(card["config"])
        if key is None:
            continue
        name = f"{key}_s{card['seed']}"
        curve = None if models_dir is None else models_dir / f"{card['name']}_curve.csv"
        points = curve_points(curve) if curve is not None and curve.exists() else {}
        got = by_policy.get(name, {})
        ranged = card.get("range_return") or {}
        out.append({"policy": name, "config": card["config"], "seed": card["seed"],
                    "frame_stack": frame_stack(card.get("hyperparams")),
                    "n_envs": card["n_envs"], "n_timesteps": card["n_timesteps"],
                    "training_time_s": card["training_time_s"],
                    "agent_steps_per_s": card.get("agent_steps_per_s", math.nan),
                    **{k: points.get(k, math.nan) for k in CONFIG_COLUMNS[8:12]},
                    "range_return": ranged.get("mean", math.nan),
                    "range_reference": (card.get("range_reference") or {}).get("mean", math.nan),
                    "range_unstable": ranged.get("unstable", ""),
                    "range_episodes": ranged.get("episodes", ""),
                    "better_than_every_classic": got.get(GRID_VERDICTS[0], ""),
                    "better_than_the_reference_only": got.get(GRID_VERDICTS[1], ""),
                    "cells": got.get("cells", ""), "unstable_runs": got.get("unstable_runs", ""),
                    "runs": got.get("runs", "")})  # fmt: skip
    out.sort(key=lambda r: policy_order(r["policy"]))
    return out


def _g(x, digits: int = 4) -> str:
    return "n/a" if isinstance(x, float) and not math.isfinite(x) else f"{x:.{digits}g}"


def config_markdown(rows: list[dict]) -> str:
    """The configs' comparison as a markdown table, with the mean over seeds per config."""
    lines = [
        "Per config and training seed (`grid_learned_configs.csv`): budget, training time, its"
        " agent steps/s; the learning curve's training return (stochastic policy, training"
        " range) over the 40-50 % and the last 10 % of its episodes in order, and its"
        " EvalCallback return (deterministic, the env's nominal cell, 2 episodes) at half the"
        " budget and at the end; the return on the training range (deterministic,"
        f" {RANGE_EPISODES} episodes, seeds {RANGE_SEED}-{RANGE_SEED + RANGE_EPISODES - 1},"
        " with how many of them ended unstable) beside the zero residual's (predictive PD"
        " alone) on the same episodes; and the grid's verdicts of the unbounded"
        " policy (cells better than every classic / than the reference only, unstable runs).",
        "",
        "| policy | config | frame stack | agent steps | training (s) | agent steps/s |"
        " training return, episodes 40-50 % | 90-100 % | eval return half | final | training-range"
        " return | zero residual | unstable episodes | beats every classic | beats the"
        " reference only | unstable runs |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]

    def line(r, name):
        return (f"| {name} | `{r['config']}` | {r['frame_stack']} | {r['n_timesteps']:,} | "
                f"{_g(r['training_time_s'])} | {_g(r['agent_steps_per_s'])} | "
                f"{_g(r['train_return_40_50'])} | {_g(r['train_return_90_100'])} | "
                f"{_g(r['eval_return_half'])} | {_g(r['eval_return_final'])} | "
                f"{_g(r['range_return'])} | {_g(r['range_reference'])} | "
                f"{r['range_unstable']}/{r['range_episodes']} | "
                f"{r['better_than_every_classic']}/{r['cells']} | "
                f"{r['better_than_the_reference_only']}/{r['cells']} | "
                f"{r['unstable_runs']}/{r['runs']} |")  # fmt: skip

    for r in rows:
        lines.append(line(r, f"`{r['policy']}`"))
    for config in dict.fromkeys(r["config"] for r in rows):
        mine = [r for r in rows if r["config"] == config]
        mean = {k: _mean([r[k] for r in mine]) for k in CONFIG_COLUMNS[6:14]}

        def total(k, mine=mine):
            vals = [r[k] for r in mine if r[k] != ""]
            return sum(vals) if vals else ""

        agg = {**mine[0], **mean, "n_timesteps": mine[0]["n_timesteps"],
               **{k: total(k) for k in ("range_unstable", "range_episodes",
                                        "better_than_every_classic",
                                        "better_than_the_reference_only", "cells",
                                        "unstable_runs", "runs")}}  # fmt: skip
        lines.append(line(agg, f"mean of {len(mine)} seeds (sums of counts)"))
    return "\n".join(lines) + "\n"


STACK_PAIRS = (("residual_grid_large_stack4", "residual_grid_large"),)  # (history, none)
STACK_COLUMNS = ("seed", "n_timesteps", "none", "stacked", "frame_stack", "range_none",
                 "range_stacked", "range_change", "eval_none", "eval_stacked", "beats_ref_none",
                 "beats_ref_stacked", "unstable_none", "unstable_stacked", "runs")  # fmt: skip


def stack_rows(rows: list[dict]) -> list[dict]:
    """The frame-stacking measurement: per training seed, a frame-stacked model beside the
    model of its twin config without history (:data:`STACK_PAIRS`) at the same budget."""
    out = []
    for stacked_cfg, none_cfg in STACK_PAIRS:
        none = {(r["seed"], r["n_timesteps"]): r for r in rows if r["config"] == none_cfg}
        for r in rows:
            twin = none.get((r["seed"], r["n_timesteps"]))
            if r["config"] != stacked_cfg or twin is None:
                continue
            out.append({"seed": r["seed"], "n_timesteps": r["n_timesteps"],
                        "none": twin["policy"], "stacked": r["policy"],
                        "frame_stack": r["frame_stack"], "range_none": twin["range_return"],
                        "range_stacked": r["range_return"],
                        "range_change": r["range_return"] - twin["range_return"],
                        "eval_none": twin["eval_return_final"],
                        "eval_stacked": r["eval_return_final"],
                        "beats_ref_none": twin["better_than_the_reference_only"],
                        "beats_ref_stacked": r["better_than_the_reference_only"],
                        "unstable_none": twin["unstable_runs"],
                        "unstable_stacked": r["unstable_runs"], "runs": r["runs"]})  # fmt: skip
    return out


def stack_markdown(rows: list[dict]) -> str:
    """The frame-stacking measurement as a table, with the mean change and its 95 % t
    interval over the seeds."""
    from benchmarks.stats import interval as t_interval

    lines = [
        "Frame stacking against none, the same seeds and budget (`grid_learned_stacking.csv`;"
        " returns: higher is better; the training-range return as above, the EvalCallback"
        " return at the end; the grid's cells better than the reference only, and unstable"
        " runs, of the unbounded policy):",
        "",
        "| seed | agent steps | none | stacked | training-range return, none | stacked |"
        " stacked - none | eval return, none | stacked | cells beating the reference, none |"
        " stacked | unstable runs, none | stacked |",
        "|---:|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['seed']} | {r['n_timesteps']:,} | `{r['none']}` | `{r['stacked']}` |"
                     f" {_g(r['range_none'])} | {_g(r['range_stacked'])} |"
                     f" {r['range_change']:+.4g} | {_g(r['eval_none'])} | {_g(r['eval_stacked'])} |"
                     f" {r['beats_ref_none']} | {r['beats_ref_stacked']} | {r['unstable_none']}/"
                     f"{r['runs']} | {r['unstable_stacked']}/{r['runs']} |")  # fmt: skip
    mean, low, high, n = t_interval([r["range_change"] for r in rows])
    lines += ["", f"Training-range return, stacked minus none: {_diff(mean, low, high, n)}."]
    return "\n".join(lines) + "\n"


RATE_COLUMNS = ("config", "seed", "n_envs", "n_steps", "batch_size", "n_epochs", "frame_stack",
                "agent_steps", "training_time_s", "agent_steps_per_s", "load_before",
                "load_after")  # fmt: skip


def grid_rates(args: argparse.Namespace) -> list[dict]:
    """``--grid-rates``: PPO agent steps/s of each named grid config, one after the other in
    this run on the same seed and budget (``--timesteps``, default :data:`GRID_RATE_STEPS`),
    trained by ``baselines.train`` without evaluations or checkpoints (the time of
    ``model.learn``); the host's 1-minute load average before and after each. Writes
    ``grid_learned_rates.csv`` and ``.md`` in ``--out-dir``."""
    import os

    from . import train
    from .common import frame_stack, load_config

    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    seed = args.seeds[0] if args.seeds else GRID_SEEDS[0]
    steps = args.timesteps or GRID_RATE_STEPS
    rows = []
    for config in args.grid_rates:
        cfg = load_config("ppo", GRID_ENV, config, args.hyperparams)
        before = os.getloadavg()[0]
        argv = ["--algo", "ppo", "--env", GRID_ENV, "--config", config, "--seed", str(seed),
                "--timesteps", str(steps), "--eval-freq", str(10**12), "--checkpoint-freq",
                str(10**12), "--name", f"rate_{config}", "--log-dir", args.log_dir,
                "--no-progress"]  # fmt: skip
        if args.hyperparams:
            argv += ["--hyperparams", args.hyperparams]
        card = train.main(argv)
        seconds = float(card["training_time_s"])
        rows.append({"config": config, "seed": seed, "n_envs": cfg["n_envs"],
                     "n_steps": cfg["n_steps"], "batch_size": cfg["batch_size"],
                     "n_epochs": cfg["n_epochs"], "frame_stack": frame_stack(cfg),
                     "agent_steps": steps, "training_time_s": seconds,
                     "agent_steps_per_s": round(steps / seconds, 1) if seconds > 0 else math.nan,
                     "load_before": round(before, 2),
                     "load_after": round(os.getloadavg()[0], 2)})  # fmt: skip
        rate = rows[-1]["agent_steps_per_s"]
        print(f"{config}: {steps} agent steps in {seconds:.1f} s, {rate:.0f} agent steps/s",
              flush=True)  # fmt: skip
    _write_csv(out_dir / "grid_learned_rates.csv", rows, RATE_COLUMNS)
    lines = [
        "# PPO agent steps/s of the grid configs, measured in one run",
        "",
        f"`python -m baselines.study --grid-rates {' '.join(args.grid_rates)} --timesteps"
        f" {steps}`: each config trained {steps:,} agent steps on seed {seed} by"
        " `baselines.train` on the batched engine, one torch thread, without evaluations or"
        " checkpoints (the time of `model.learn`), one after the other; the host's 1-minute"
        " load average before and after each (2 cores, shared with other work).",
        "",
        "| config | envs | n_steps | batch | epochs | frame stack | agent steps | time (s) |"
        " agent steps/s | load before | load after |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| `{r['config']}` | {r['n_envs']} | {r['n_steps']} | {r['batch_size']} |"
                     f" {r['n_epochs']} | {r['frame_stack']} | {r['agent_steps']:,} |"
                     f" {r['training_time_s']:.1f} | {r['agent_steps_per_s']:.0f} |"
                     f" {r['load_before']:g} | {r['load_after']:g} |")  # fmt: skip
    if len(rows) > 1:
        base = rows[0]["agent_steps_per_s"]
        lines += ["", *(f"- `{r['config']}`: {r['agent_steps_per_s'] / base:.2f}x the rate of"
                        f" `{rows[0]['config']}`." for r in rows[1:])]  # fmt: skip
    (out_dir / "grid_learned_rates.md").write_text("\n".join(lines) + "\n")
    return rows


def grid_stage(args: argparse.Namespace) -> dict:
    """``--grid``: evaluate the shipped grid residuals (``--grid-report-only``: from
    ``grid_learned_runs.csv``) and write the grid stage's tables."""
    from benchmarks import grid

    out_dir = Path(args.out_dir)
    runs_csv = out_dir / "grid_learned_runs.csv"
    if args.grid_train_only:
        return {"models": train_grid_models(args)}
    if args.grid_report_only:
        learned = grid.load_runs(runs_csv)
    else:
        from benchmarks.report import write_csv

        models = train_grid_models(args)
        kept = grid.load_runs(runs_csv) if runs_csv.exists() else []
        have = {r["controller"] for r in kept}
        # a model whose runs are in the CSV is not evaluated again (unless --retrain)
        todo = [m for m in models if args.retrain or policy_name(m) not in have]
        tic = time.perf_counter()
        new = evaluate_grid(todo, workers=args.workers)
        print(f"grid stage: {len(new)} runs in {time.perf_counter() - tic:.0f} s")
        done = {r["controller"] for r in new}
        learned = [r for r in kept if r["controller"] not in done] + new
        learned.sort(key=lambda r: policy_order(r["controller"]))
        write_csv(runs_csv, learned, grid.RUN_COLUMNS)
        rule_csv = out_dir / "grid_learned_rule.csv"
        records = read_rule(rule_csv) if rule_csv.exists() else []
        known = {r["policy"] for r in records}
        for m in models:
            name = policy_name(m, True)
            if args.retrain or name not in known:
                records = [r for r in records if r["policy"] != name] + [rule_record(m)]
        records.sort(key=lambda r: policy_order(r["policy"]))
        write_csv(rule_csv, records, RULE_COLUMNS)
    training = load_training_kwargs(args.hyperparams)
    pages = () if args.no_readme else README_PAGES[1:]
    rule_csv = out_dir / "grid_learned_rule.csv"
    rules = read_rule(rule_csv) if rule_csv.exists() else []
    models_dir = Path(args.models_dir)
    curves = [Study(key=key, title="", env_id=GRID_ENV, config=config, scenario="case1.2",
                    metric="rms_force_error_contact", others=())
              for config, key in GRID_CONFIGS.items() if grid_models(models_dir, key)]  # fmt: skip
    plot_curves(curves, models_dir, out_dir / "grid_learned_curves.png")
    cards = grid_cards(models_dir)
    return grid_report(learned, out_dir, training, pages, rules, cards, models_dir)


if __name__ == "__main__":
    main()
