# Evaluate learned policies against their references on held-out seeds and delay profiles.
"""Evaluate shipped (or given) models and write ``learned.csv``, ``learned_operator.csv``
and ``learned.md``.

    python -m baselines.evaluate                        # every shipped model, 10 seeds
    python -m baselines.evaluate --residual residual_sac_seed0 --seeds 3 --duration 10

Residual policies run on ``case2.1`` (35 s, with the release) under each held-out delay
profile (``--profiles``; default the paper's ``case2`` sinusoid, never seen in training, and
smooth random delays in [0.2, 0.8] s drawn from held-out seeds), with scripted-operator
noise ``--operator-noise`` so that seeds differ; each is compared, seed by seed, with the zero
residual (the same controller alone). RL operators are compared with the scripted operator on
the same targets. Evaluation seeds start at ``--seed-start`` (1000), apart from training's.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .common import RESULTS
from .policies import (
    COLUMNS,
    OPERATOR_COLUMNS,
    evaluate_operator_rows,
    evaluate_policy_rows,
    list_models,
    load_card,
)

PROFILES = {
    "case2": "case2",
    "random": {"type": "random", "t_min": 0.2, "t_max": 0.8, "rate_max": 0.3},
    "const0.8": 0.8,
}
METRICS = (
    "rms_coordination_error",
    "final_coordination_error",
    "rms_delay_free_deviation",
    "rms_prediction_error",
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m baselines.evaluate", description=__doc__.split("\n")[0]
    )
    p.add_argument("--residual", nargs="*", default=None, help="residual models (default: shipped)")
    p.add_argument("--operator", nargs="*", default=None, help="operator models (default: shipped)")
    p.add_argument(
        "--seeds", type=int, default=10, help="evaluation episodes per policy and profile"
    )
    p.add_argument("--seed-start", type=int, default=1000)
    p.add_argument("--profiles", nargs="*", default=["case2", "random"], choices=sorted(PROFILES))
    p.add_argument("--scenario", default="case2.1")
    p.add_argument("--operator-noise", type=float, default=0.1, help="scripted operator, N m")
    p.add_argument("--duration", type=float, default=None, help="shorter episodes (s), for tests")
    p.add_argument("--out-dir", default=str(RESULTS))
    p.add_argument(
        "--report-only", action="store_true", help="rebuild learned.md from learned_rows.json"
    )
    return p


def main(argv: list[str] | None = None) -> dict[str, list[dict]]:
    """Run the evaluation; returns ``{"residual": rows, "operator": rows}``."""
    args = _parser().parse_args(argv)
    seeds = list(range(args.seed_start, args.seed_start + args.seeds))
    out_dir = Path(args.out_dir)
    if args.report_only:
        saved = json.loads((out_dir / "learned_rows.json").read_text())
        text = _markdown(saved["rows"], args, seeds, saved["seconds"])
        (out_dir / "learned.md").write_text(text)
        _readme(text, out_dir)
        return saved["rows"]
    residual = list_models("residual") if args.residual is None else args.residual
    operator = list_models("operator") if args.operator is None else args.operator
    start = time.perf_counter()

    jobs = []
    controllers = sorted(
        {load_card(n)["env_kwargs"].get("controller", "predictive_pd") for n in residual}
    )
    for profile in args.profiles:
        for ctrl in controllers:
            jobs.append(("residual", None, profile, ctrl))
        jobs += [("residual", name, profile, None) for name in residual]
    tasks = sorted({_task(load_card(n)) for n in operator})
    jobs += [("operator", None, task, None) for task in tasks]
    jobs += [("operator", name, _task(load_card(name)), None) for name in operator]

    out: dict[str, list[dict]] = {"residual": [], "operator": []}
    for kind, name, what, ctrl in tqdm(jobs, desc="evaluate", unit="policy"):
        if kind == "residual":
            rows = evaluate_policy_rows(
                name,
                scenario=args.scenario,
                delay=PROFILES[what],
                seeds=seeds,
                controller=ctrl,
                operator_noise=args.operator_noise,
                duration=args.duration,
            )
        else:
            rows = evaluate_operator_rows(name, task=what, seeds=seeds, duration=args.duration)
        for row in rows:
            row["model"] = name or "reference"
        out[kind] += rows

    out_dir.mkdir(parents=True, exist_ok=True)
    _write_csv(out_dir / "learned.csv", out["residual"], COLUMNS)
    _write_csv(out_dir / "learned_operator.csv", out["operator"], OPERATOR_COLUMNS)
    seconds = time.perf_counter() - start
    saved = {"rows": out, "seconds": seconds}
    (out_dir / "learned_rows.json").write_text(json.dumps(saved, indent=1, default=_fmt) + "\n")
    text = _markdown(out, args, seeds, seconds)
    (out_dir / "learned.md").write_text(text)
    _readme(text, out_dir)
    print(f"wrote {out_dir}/learned.csv, learned_operator.csv, learned.md in {seconds:.0f} s")
    return out


def _readme(text: str, out_dir: Path) -> None:
    """``learned.md`` (less its title, headings one level down) into baselines/README.md, when
    the results are the shipped ones (``--out-dir`` left at its default)."""
    if out_dir.resolve() != RESULTS.resolve():
        return
    from benchmarks.report import update_readme_section

    body = "\n".join(
        "#" + line if line.startswith("## ") else line for line in text.splitlines()[1:]
    )
    readme = Path(__file__).parent / "README.md"
    update_readme_section(readme, README_MARKERS, body, "learned-table")


README_MARKERS = ("<!-- learned-table:start -->", "<!-- learned-table:end -->")


def _task(card: dict) -> str:
    return "press" if "Press" in card["env_id"] else "reach"


def _write_csv(path: Path, rows: list[dict], columns) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _fmt(row[k]) for k in columns})


def _fmt(value) -> str:
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return str(value)


def _ms(values) -> str:
    a = np.asarray(values, dtype=float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return "n/a"
    return f"{a.mean():.4f} ± {a.std(ddof=1) if a.size > 1 else 0.0:.4f}"


def _group(rows: list[dict], keys: tuple[str, ...]) -> dict[tuple, list[dict]]:
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for row in rows:
        groups[tuple(row[k] for k in keys)].append(row)
    return groups


def _markdown(out: dict, args, seeds: list[int], seconds: float) -> str:
    lines = [
        "# Learned policies (stable-baselines3)",
        "",
        "Produced by `python -m baselines.evaluate"
        + (f" --seeds {args.seeds}" if args.seeds != 10 else "")
        + (f" --duration {args.duration}" if args.duration else "")
        + f"` in {seconds:.0f} s. Evaluation seeds {seeds[0]}-{seeds[-1]} (held out: training"
        " used SB3 seeds 0-2 and EvalCallback seeds from 10000). Numpy backend, 50 ms agent"
        " step; metrics sampled once per agent step, so compare learned rows with the"
        " reference rows of this table, not with the 1 kHz benchmark. Values are mean ± std"
        " (sample) over episodes (and over training seeds where a policy has several).",
        "",
    ]
    res = out["residual"]
    if res:
        lines += [
            f"## Residual on the slave, scenario `{args.scenario}` (35 s, release at 25 s),"
            f" scripted operator noise {args.operator_noise} N m",
            "",
            "| scenario / delay | controller | models | episodes | rms coordination (rad)"
            " | final coordination (rad) | rms delay-free deviation (rad) | rms prediction error"
            " | stable |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for (sc, ctrl), rows in _group(res, ("scenario", "controller")).items():
            n_models = len({r["model"] for r in rows})
            cells = [_ms([r[m] for r in rows]) for m in METRICS]
            stable = sum(bool(r["stable"]) for r in rows)
            lines.append(
                f"| {sc} | {ctrl} | {n_models} | {len(rows)} | "
                + " | ".join(cells)
                + f" | {stable}/{len(rows)} |"
            )
        lines += [
            "",
            "Paired effect of the residual (policy minus zero residual, same controller, delay"
            " profile and seed; mean ± std over episodes; negative is better; % of the"
            " reference mean):",
            "",
            "| scenario / delay | policy | model | Δ rms coordination (rad) | Δ rms delay-free"
            " deviation (rad) | Δ final coordination (rad) | verdict |",
            "|---|---|---|---|---|---|---|",
        ]
        ref = {
            (r["scenario"], r["controller"], r["seed"]): r for r in res if r["model"] == "reference"
        }
        for (sc, ctrl, model), rows in _group(res, ("scenario", "controller", "model")).items():
            if model == "reference":
                continue
            base = ctrl.split("+")[0]
            pairs = [(r, ref[(sc, base, r["seed"])]) for r in rows if (sc, base, r["seed"]) in ref]
            cells, deltas = [], {}
            for key in ("rms_coordination_error", "rms_delay_free_deviation",
                        "final_coordination_error"):  # fmt: skip
                d = np.array([r[key] - z[key] for r, z in pairs], dtype=float)
                ref_values = np.array([z[key] for _, z in pairs], dtype=float)
                ref_values = ref_values[np.isfinite(ref_values)]
                level = float(ref_values.mean()) if ref_values.size else math.nan
                deltas[key] = (d, level)
                cells.append(_delta(d, level))
            lines.append(
                f"| {sc} | {ctrl} | {model} | "
                + " | ".join(cells)
                + f" | {_verdict(deltas, rows)} |"
            )
        lines.append("")
    ops = out["operator"]
    if ops:
        lines += [
            "## RL operator against the scripted operator (same targets, delay `case1`)",
            "",
            "`task_error`: reach, mean slave-tip distance to the target over the 10 s episode"
            " (m); press, mean |F - target| / target over 6-15 s. `final`: the same over the"
            " last 2 s.",
            "",
            "| task | operator | model | episodes | task error | final task error"
            " | rms coordination (rad) | stable |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for (task, op, model), rows in _group(ops, ("task", "operator", "model")).items():
            stable = sum(bool(r["stable"]) for r in rows)
            lines.append(
                f"| {task} | {op} | {model} | {len(rows)} | {_ms([r['task_error'] for r in rows])}"
                f" | {_ms([r['final_task_error'] for r in rows])}"
                f" | {_ms([r['rms_coordination_error'] for r in rows])} | {stable}/{len(rows)} |"
            )
        lines.append("")
    lines += [
        "One training run per model (and few training seeds) is not a benchmark: these"
        " numbers show what the shipped models do, not what the algorithms can do.",
        "",
    ]
    return "\n".join(lines)


def _delta(d: np.ndarray, level: float) -> str:
    d = d[np.isfinite(d)]
    if d.size == 0:
        return "n/a"
    std = d.std(ddof=1) if d.size > 1 else 0.0
    rel = f" ({100 * d.mean() / level:+.1f} %)" if level > 1e-3 else ""
    return f"{d.mean():+.5f} ± {std:.5f}{rel}"


def _verdict(deltas: dict, rows) -> str:
    """Better/worse where the mean paired change exceeds 2 standard errors and 1 % of the
    reference (final coordination: 1 mrad); otherwise no clear or a negligible change."""
    if not all(bool(r["stable"]) for r in rows):
        return "**unstable in some episodes**"
    names = {
        "rms_coordination_error": "coordination",
        "rms_delay_free_deviation": "delay-free deviation",
        "final_coordination_error": "final coordination",
    }
    parts = []
    for key, (d, level) in deltas.items():
        d = d[np.isfinite(d)]
        if d.size < 2:
            continue
        sem = d.std(ddof=1) / math.sqrt(d.size)
        floor = 1e-3 if key == "final_coordination_error" else 0.01 * level
        if abs(d.mean()) <= 2 * sem:
            parts.append(f"no clear change in {names[key]}")
        elif abs(d.mean()) < floor:
            parts.append(f"negligible change in {names[key]}")
        else:
            parts.append(f"{'better' if d.mean() < 0 else '**worse**'} {names[key]}")
    return "; ".join(parts) or "n/a"


if __name__ == "__main__":
    main()
