# Benchmark tables: deterministic CSV/JSON rows and the markdown table of mean ± std over seeds.
"""Write and read the benchmark's row files, and render them as markdown.

Rows are plain dicts of str / int / float / bool. :func:`write_csv` writes floats with
``repr`` (shortest round-trip form, ``nan`` for "does not apply"), so two runs that compute
the same numbers write byte-identical files. :func:`table_from_csv` turns
``benchmarks/results/paper_cases.csv`` into the table the README shows.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from teleop_gym.metrics import UNITS

__all__ = [
    "MAIN_METRICS",
    "STOP_COLUMNS",
    "format_value",
    "mean_std",
    "read_csv",
    "table_from_csv",
    "table_from_rows",
    "update_readme_section",
    "write_csv",
    "write_json",
]

# Metrics of the summary table, in column order (units: teleop_gym.metrics.UNITS).
MAIN_METRICS = (
    "rms_coordination_error",
    "final_coordination_error",
    "rms_delay_free_deviation",
    "static_force_reflection_error",
    "rms_prediction_error",
)

# The time-on-stop columns (s) of teleop_gym.metrics.SUMMARY_KEYS: shown, and flagged, when present.
STOP_COLUMNS = ("time_on_stop_master", "time_on_stop_slave")

_SHORT = {
    "rms_coordination_error": "RMS coord. err",
    "final_coordination_error": "final coord. err",
    "rms_delay_free_deviation": "RMS delay-free dev.",
    "static_force_reflection_error": "static force refl. err",
    "rms_prediction_error": "RMS pred. err",
}


def _cell(value: Any) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "True" if value else "False"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return str(value)


def update_readme_section(readme: Path, markers: tuple[str, str], body: str, label: str) -> None:
    """Put ``body`` between the two ``markers`` of ``readme`` (each on its own line); print why
    and leave the file alone when the markers are missing (``label`` names the table)."""
    text = readme.read_text()
    start, end = markers
    if start not in text or end not in text:
        print(f"{readme}: no {label} markers, table not updated")
        return
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    readme.write_text(f"{head}{start}\n{body.strip()}\n{end}{tail}")


def write_csv(path: str | os.PathLike, rows: Sequence[Mapping[str, Any]], columns: Sequence[str]):
    """Write ``rows`` (dicts holding at least ``columns``) as CSV, one header line."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([_cell(row[c]) for c in columns])


def _json_value(value: Any) -> Any:
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, Mapping):
        return {str(k): _json_value(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_value(v) for v in value]
    return value


def write_json(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented JSON; NaN and infinities become ``null`` (valid JSON)."""
    with open(path, "w") as f:
        json.dump(_json_value(obj), f, indent=1, sort_keys=False)
        f.write("\n")


def _parse(text: str) -> Any:
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_csv(path: str | os.PathLike) -> list[dict[str, Any]]:
    """Rows of a CSV written by :func:`write_csv`, with ints, floats and bools parsed back."""
    with open(path, newline="") as f:
        return [{k: _parse(v) for k, v in row.items()} for row in csv.DictReader(f)]


def mean_std(values: Iterable[float]) -> tuple[float, float, int]:
    """Mean, sample std (ddof=1; 0 for one value) and count of the finite ``values``."""
    x = np.array([float(v) for v in values], dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, 0
    std = float(np.std(x, ddof=1)) if x.size > 1 else 0.0
    return float(np.mean(x)), std, int(x.size)


def format_value(mean: float, std: float, n: int, of: int | None = None) -> str:
    """``"0.0123 ± 0.00045"``; ``"–"`` when no finite value exists (metric does not apply).

    ``of``: how many values there were, finite or not (the row's seeds). When the ``n`` finite
    values are fewer, the cell says so: ``"1.02 (1/2)"``, ``"2.5 ± 0.71 (2/3)"``.
    """
    if n == 0:
        return "–"
    text = f"{mean:.3g}" if n == 1 else f"{mean:.3g} ± {std:.2g}"
    if of is not None and n < of:
        text += f" ({n}/{of})"
    return text


def outcome_counts(outcomes: Sequence[str]) -> str:
    """``"2/2 stable"``, or each outcome's count, worst first: ``"1 diverged, 1 stable"``
    (:data:`teleop_gym.metrics.OUTCOMES`)."""
    from teleop_gym.metrics import OUTCOMES

    n = len(outcomes)
    present = [o for o in reversed(OUTCOMES) if o in outcomes]
    if present == ["stable"]:
        return f"{n}/{n} stable"
    return ", ".join(f"{sum(x == o for x in outcomes)} {o}" for o in present)


def table_from_rows(
    rows: Sequence[Mapping[str, Any]],
    metrics: Sequence[str] = MAIN_METRICS,
    group: Sequence[str] = ("scenario", "controller"),
) -> str:
    """Markdown table of mean ± std over seeds per ``group`` key, for each of ``metrics``.

    Groups keep the order of their first row. A last column counts the stable runs. The
    caption line says how many seeds each cell rests on; a cell whose metric is finite for
    only some of its row's runs shows the count, ``"1.02 (1/2)"``, and the caption explains it.
    """
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[g] for g in group), []).append(row)
    seeds = sorted({int(r["seed"]) for r in rows}) if rows and "seed" in rows[0] else []
    header = [*group] + [f"{_SHORT.get(m, m)} ({UNITS.get(m, '')})" for m in metrics]
    stops = bool(rows) and all(k in rows[0] for k in STOP_COLUMNS)
    if stops:
        header.append("on a joint stop (s, master / slave)")
    header.append("outcome (runs)" if rows and "outcome" in rows[0] else "stable runs")
    lines = [
        "| " + " | ".join(header) + " |",
        "|" + "|".join(["---"] * len(group) + ["---:"] * (len(header) - len(group))) + "|",
    ]
    partial = False  # some cell rests on fewer runs than its row has
    flagged = False  # some row spends time on a joint stop
    for key, members in groups.items():
        cells = [str(k) for k in key]
        for m in metrics:
            mean, std, n = mean_std(r[m] for r in members)
            partial |= 0 < n < len(members)
            cells.append(format_value(mean, std, n, len(members)))
        if stops:
            m_s, s_s = (max(float(r[k]) for r in members) for k in STOP_COLUMNS)
            cell = f"{m_s:.3g} / {s_s:.3g}"
            if m_s > 0 or s_s > 0:
                cell = f"**{cell}**"
                flagged = True
            cells.append(cell)
        if "outcome" in members[0]:
            cells.append(outcome_counts([r["outcome"] for r in members]))
        else:
            stable = sum(bool(r.get("stable", True)) for r in members)
            cells.append(f"{stable}/{len(members)}")
        lines.append("| " + " | ".join(cells) + " |")
    n_seeds = len(seeds)
    caption = (
        f"Mean ± sample std over {n_seeds} seed{'s' if n_seeds != 1 else ''} "
        f"({', '.join(map(str, seeds))}) per row; '–': the metric does not apply. "
        "A handful of seeds of one scripted operator is a smoke-level benchmark, not a "
        "statistical study."
    )
    if stops:
        caption += (
            " 'On a joint stop': the longest time over the row's runs that a joint of the "
            "master / slave spent within 1 mrad of a stop of the URDF; "
            + (
                "rows in **bold** hit a stop, and their numbers are shaped by it."
                if flagged
                else "no run touched a stop."
            )
        )
    if rows and "outcome" in rows[0]:
        caption += (
            " 'Outcome': each run's (stable, degraded, oscillating, growing or diverged; "
            "docs/design.md section 18), over the whole protocol."
        )
    if partial:
        caption += (
            " '(k/n)': the cell's mean is over the k of the row's n runs where the metric "
            "applies (the others have no value: NaN in the CSV)."
        )
    return "\n".join(lines) + "\n\n" + caption + "\n"


def table_from_csv(
    path: str | os.PathLike,
    metrics: Sequence[str] = MAIN_METRICS,
    group: Sequence[str] = ("scenario", "controller"),
) -> str:
    """Markdown benchmark table (mean ± std over seeds) from a ``paper_cases.csv`` file."""
    return table_from_rows(read_csv(path), metrics, group)
