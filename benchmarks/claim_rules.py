# The rules of the paper's claims: what each claim measures in the run rows and its verdict.
"""The paper's claims as rules over run rows (``paper_cases.csv``'s and ``scaling.csv``'s), shared
by :mod:`benchmarks.paper` (stage 2, the claims) and :mod:`benchmarks.cross_backend` (the
verdicts per engine), so that neither imports the other."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

CASES = ("case1.1", "case1.2", "case2.1", "case2.2")

# Thresholds of the claim verdicts, fixed before the results were looked at.
THRESHOLDS = {
    "final_coordination_error_rad": 1e-3,  # coordination after release
    "static_force_reflection_error": 0.05,  # "achieved": below 5 % of |tau_env|
}


def values(rows, key: str, **match) -> list[float]:
    return [float(r[key]) for r in rows if all(r[k] == v for k, v in match.items())]


def fmt(values: Sequence[float]) -> str:
    return "[" + ", ".join(f"{v:.3g}" for v in values) + "]"


def paired(a: Sequence[float], b: Sequence[float], check) -> list[bool]:
    """``check(x, y)`` seed by seed; a case that did not run (one side empty) measures
    nothing, so the claim reads "not measured" rather than failing or passing."""
    if not a or not b:
        return []
    return [bool(check(x, y)) for x, y in zip(a, b, strict=True)]


def verdict(ok: list[bool], some: str = "holds for some seeds") -> str:
    """Checks (per seed, or per part) -> verdict; NaN compares False, so a missing number fails."""
    if not ok:
        return "not measured"
    return "holds" if all(ok) else ("does not hold" if not any(ok) else some)


def per_run_claims(paper: Sequence[dict[str, Any]], scale: Sequence[dict[str, Any]]) -> list[dict]:
    """The paper's claims, each with what was measured, the threshold and the verdict.

    Per-seed claims must hold for every seed ("holds for some seeds" otherwise).
    """
    out = []
    fin = THRESHOLDS["final_coordination_error_rad"]
    per_case = {case: values(paper, "final_coordination_error", scenario=case,
                              controller="predictive_pd") for case in CASES}  # fmt: skip
    ok = [v < fin for vs in per_case.values() for v in vs]
    out.append({
        "id": "coordination_after_release",
        "claim": "Position coordination is achieved after the operator releases the master "
                 "(tau_op = 0, tau_env = 0), in all four cases (Figs. 3-7).",
        "test": f"predictive_pd: final_coordination_error < {fin:g} rad in every case and seed",
        "measured": {case: vs for case, vs in per_case.items()},
        "verdict": verdict(ok),
    })  # fmt: skip

    pred = values(paper, "rms_coordination_error", scenario="case1.1", controller="predictive_pd")
    pd = values(paper, "rms_coordination_error", scenario="case1.1", controller="pd")
    out.append({
        "id": "prediction_reduces_coordination_error",
        "claim": "In case 1.1 the position error caused by the delay is reduced by the "
                 "prediction, compared with PD without prediction (Figs. 3, 4).",
        "test": "case1.1: rms_coordination_error(predictive_pd) < rms_coordination_error(pd), "
                "per seed",
        "measured": {"predictive_pd": pred, "pd": pd},
        "verdict": verdict(paired(pred, pd, lambda a, b: a < b)),
    })  # fmt: skip

    lim = THRESHOLDS["static_force_reflection_error"]
    f12 = values(paper, "static_force_reflection_error", scenario="case1.2",
                  controller="predictive_pd")  # fmt: skip
    out.append({
        "id": "static_force_reflection_case1.2",
        "claim": "In case 1.2, in static contact, the environment force is accurately "
                 "transmitted to the operator (Proposition 1, Fig. 5).",
        "test": f"case1.2, predictive_pd: static_force_reflection_error < {lim:g}, per seed",
        "measured": {"predictive_pd": f12},
        "verdict": verdict([v < lim for v in f12]),
    })  # fmt: skip

    f22 = values(paper, "static_force_reflection_error", scenario="case2.2",
                  controller="predictive_pd")  # fmt: skip
    p12 = values(paper, "rms_prediction_error", scenario="case1.2", controller="predictive_pd")
    p22 = values(paper, "rms_prediction_error", scenario="case2.2", controller="predictive_pd")
    out.append({
        "id": "force_reflection_inaccurate_case2.2",
        "claim": "In case 2.2 the force reflection is not accurate, because the large delay "
                 "increases the prediction error (Fig. 7).",
        "test": "predictive_pd: static_force_reflection_error(case2.2) > (case1.2), per seed; "
                f"also reported: whether case2.2 exceeds {lim:g}, and the prediction errors",
        "measured": {"case1.2": f12, "case2.2": f22, "case2.2_above_threshold":
                     [v > lim for v in f22], "rms_prediction_error_case1.2": p12,
                     "rms_prediction_error_case2.2": p22},
        "verdict": verdict(paired(f12, f22, lambda a, b: b > a)),
    })  # fmt: skip

    factors = sorted({r["impedance_factor"] for r in scale})
    lo, hi = (factors[0], factors[-1]) if factors else (math.nan, math.nan)

    def at(case: str, factor: float, key: str) -> float:
        vs = [r[key] for r in scale if r["scenario"] == case and r["impedance_factor"] == factor]
        return float(vs[0]) if vs else math.nan

    force = [at("case2.2", f, "static_force_reflection_error") for f in factors]
    coord = [at("case2.1", f, "rms_coordination_error") for f in factors]
    dev = [at("case2.1", f, "rms_delay_free_deviation") for f in factors]
    parts = {
        "force_error_lower": at("case2.2", hi, "static_force_reflection_error")
        < at("case2.2", lo, "static_force_reflection_error"),
        "prediction_error_lower": at("case2.2", hi, "rms_prediction_error")
        < at("case2.2", lo, "rms_prediction_error"),
        "free_motion_coordination_error_higher": at("case2.1", hi, "rms_coordination_error")
        > at("case2.1", lo, "rms_coordination_error"),
        "free_motion_delay_free_deviation_higher": at("case2.1", hi, "rms_delay_free_deviation")
        > at("case2.1", lo, "rms_delay_free_deviation"),
    }
    out.append({
        "id": "larger_impedance_improves_case2.2_costs_free_motion",
        "claim": "Increasing Mbar, Bbar decreases the prediction error and achieves force "
                 "reflection in case 2.2, but degrades free-motion performance.",
        "test": f"seed 0, factor {hi:g} vs {lo:g}: case2.2 force error and prediction error "
                "lower, case2.1 rms coordination error and delay-free deviation higher (all "
                "four parts)",
        "measured": {"factors": factors, "case2.2_static_force_reflection_error": force,
                     "case2.1_rms_coordination_error": coord,
                     "case2.1_rms_delay_free_deviation": dev, "parts": parts},
        "verdict": verdict([bool(v) for v in parts.values()], "partly holds")
        if factors
        else "not measured",
    })  # fmt: skip
    return out
