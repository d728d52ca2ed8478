"""The claim verdicts of benchmarks/paper.py on small synthetic tables with known answers.

Each claim is checked where it holds, where it holds for some seeds (or partly), where it
fails and where it is not measured; a verdict function that always said "holds" fails here.
"""

from __future__ import annotations

import math

import pytest

from benchmarks import paper, scaling

NAN = math.nan
CASES = ("case1.1", "case1.2", "case2.1", "case2.2")
CONTROLLERS = ("predictive_pd", "pd", "wave", "delay_free")
SEEDS = (0, 1)
FACTORS = (1.0, 2.0, 4.0)
FIN = paper.THRESHOLDS["final_coordination_error_rad"]
LIM = paper.THRESHOLDS["static_force_reflection_error"]

IDS = (
    "coordination_after_release",
    "prediction_reduces_coordination_error",
    "static_force_reflection_case1.2",
    "force_reflection_inaccurate_case2.2",
    "larger_impedance_improves_case2.2_costs_free_motion",
)
HOLDS, SOME, FAILS, PARTLY, NONE = (
    "holds", "holds for some seeds", "does not hold", "partly holds", "not measured"
)  # fmt: skip


# --- synthetic tables ------------------------------------------------------------------------
# Defaults under which every claim holds with a margin; a test changes single values.


def _paper_value(key: str, scenario: str, controller: str) -> object:
    contact = scenario in ("case1.2", "case2.2")
    predictive = controller in ("predictive_pd", "delay_free")
    values = {
        "operator_noise_std": 0.0,
        "backend": "pybullet",
        "duration_s": 35.0,
        "rms_coordination_error": 0.11 if controller == "predictive_pd" else 0.15,
        "final_coordination_error": 1e-5,
        "rms_delay_free_deviation": 0.0 if controller == "delay_free" else 0.1,
        "static_force_reflection_error": (
            (1.0 if scenario == "case2.2" and controller == "predictive_pd" else 0.02)
            if contact
            else NAN
        ),
        "rms_prediction_error": 0.05 if predictive else NAN,
        "stable": True,
        "max_abs_X": 1.0,
    }
    return values.get(key, 0.0)  # a column added later (e.g. time on a joint stop): 0


def paper_rows(extra: tuple[str, ...] = ()) -> list[dict]:
    """Rows of ``paper_cases.csv``: every key of ``paper.COLUMNS`` (and ``extra``) for each
    case, controller and seed."""
    rows = []
    for scenario in CASES:
        for controller in CONTROLLERS:
            for seed in SEEDS:
                row = {"scenario": scenario, "controller": controller, "seed": seed}
                for key in (*paper.COLUMNS, *extra):
                    if key not in row:
                        row[key] = _paper_value(key, scenario, controller)
                rows.append(row)
    return rows


# predictive PD, per factor on Mbar, Bbar: case 2.2 improves, case 2.1 degrades
_SCALED = {
    ("case2.2", "static_force_reflection_error"): (1.0, 0.3, 0.1),
    ("case2.2", "rms_prediction_error"): (0.5, 0.3, 0.2),
    ("case2.1", "rms_coordination_error"): (0.16, 0.2, 0.3),
    ("case2.1", "rms_delay_free_deviation"): (0.17, 0.2, 0.25),
}


def scaling_rows(extra: tuple[str, ...] = ()) -> list[dict]:
    """Rows of ``scaling.csv``: every key of ``scaling.COLUMNS`` (and ``extra``)."""
    rows = []
    for scenario in scaling.SCENARIOS:
        for i, factor in enumerate(FACTORS):
            row = {"impedance_factor": factor, "scenario": scenario, "seed": 0,
                   "controller": scaling.CONTROLLER}  # fmt: skip
            for key in (*scaling.COLUMNS, *extra):
                if key not in row:
                    scaled = _SCALED.get((scenario, key))
                    row[key] = scaled[i] if scaled else _paper_value(key, scenario, "predictive_pd")
            rows.append(row)
    return rows


def change(rows: list[dict], key: str, value, **match) -> list[dict]:
    """Set ``key`` to ``value`` in the rows matching ``match``; at least one must match."""
    hits = [r for r in rows if all(r[k] == v for k, v in match.items())]
    assert hits, f"no row matches {match}"
    for r in hits:
        r[key] = value
    return rows


def verdicts(paper_table: list[dict], scale_table: list[dict]) -> dict[str, tuple[str, str]]:
    """claim id -> (verdict over all seeds, verdict for seed 0)."""
    found = paper.claims(paper_table, scale_table)
    assert [c["id"] for c in found] == list(IDS)
    return {c["id"]: (c["verdict"], c["verdict_seed0"]) for c in found}


def verdict_of(claim: str, paper_table=None, scale_table=None) -> tuple[str, str]:
    paper_table = paper_rows() if paper_table is None else paper_table
    scale_table = scaling_rows() if scale_table is None else scale_table
    return verdicts(paper_table, scale_table)[claim]


# --- all claims ------------------------------------------------------------------------------


def test_defaults_every_claim_holds():
    found = paper.claims(paper_rows(), scaling_rows())
    assert {c["id"]: (c["verdict"], c["verdict_seed0"]) for c in found} == {
        i: (HOLDS, HOLDS) for i in IDS
    }
    assert not any("note" in c for c in found)  # notes explain only what does not hold


def test_extra_columns_change_nothing():
    extra = ("time_on_joint_stop_s", "comment")
    assert verdicts(paper_rows(extra), scaling_rows(extra)) == verdicts(
        paper_rows(), scaling_rows()
    )


def test_empty_tables_are_not_measured():
    assert verdicts([], []) == {i: (NONE, NONE) for i in IDS}


def test_only_seed_one_failing_spoils_all_seeds_not_seed_zero():
    rows = change(paper_rows(), "final_coordination_error", 0.1, seed=1)
    change(rows, "rms_coordination_error", 0.5, scenario="case1.1", seed=1)
    got = verdicts(rows, scaling_rows())
    assert got["coordination_after_release"] == (SOME, HOLDS)
    assert got["prediction_reduces_coordination_error"] == (SOME, HOLDS)
    assert got["static_force_reflection_case1.2"] == (HOLDS, HOLDS)


# --- coordination after release --------------------------------------------------------------

CLAIM_1 = "coordination_after_release"


@pytest.mark.parametrize(
    ("value", "match", "expected"),
    [
        (0.5 * FIN, {}, (HOLDS, HOLDS)),
        (2 * FIN, {"scenario": "case2.2", "seed": 1}, (SOME, HOLDS)),
        (2 * FIN, {"scenario": "case1.1", "seed": 0}, (SOME, SOME)),  # seed 0: 3 of 4 cases
        (2 * FIN, {"seed": 0}, (SOME, FAILS)),
        (FIN, {"scenario": "case1.2"}, (SOME, SOME)),  # the bound itself is not below it
        (NAN, {"scenario": "case2.1", "seed": 0}, (SOME, SOME)),  # no number: a failed check
        (2 * FIN, {}, (FAILS, FAILS)),
    ],
)
def test_coordination_after_release(value, match, expected):
    rows = change(paper_rows(), "final_coordination_error", value, controller="predictive_pd",
                  **match)  # fmt: skip
    assert verdict_of(CLAIM_1, rows) == expected


def test_coordination_after_release_reads_only_predictive_pd():
    rows = change(paper_rows(), "final_coordination_error", 1.0, controller="wave")
    assert verdict_of(CLAIM_1, rows) == (HOLDS, HOLDS)


# --- prediction reduces the coordination error -----------------------------------------------

CLAIM_2 = "prediction_reduces_coordination_error"


@pytest.mark.parametrize(
    ("pred", "seeds", "expected"),
    [
        (0.149, SEEDS, (HOLDS, HOLDS)),  # pd: 0.15
        (0.2, (1,), (SOME, HOLDS)),
        (0.2, (0,), (SOME, FAILS)),
        (0.15, SEEDS, (FAILS, FAILS)),  # equal is not reduced
        (NAN, SEEDS, (FAILS, FAILS)),
    ],
)
def test_prediction_reduces_coordination_error(pred, seeds, expected):
    rows = paper_rows()
    for seed in seeds:
        change(rows, "rms_coordination_error", pred, scenario="case1.1",
               controller="predictive_pd", seed=seed)  # fmt: skip
    assert verdict_of(CLAIM_2, rows) == expected


def test_prediction_claim_is_about_case_1_1():
    rows = change(paper_rows(), "rms_coordination_error", 0.5, scenario="case2.1",
                  controller="predictive_pd")  # fmt: skip
    assert verdict_of(CLAIM_2, rows) == (HOLDS, HOLDS)
    rows = change(paper_rows(), "rms_coordination_error", 0.05, scenario="case1.1",
                  controller="pd")  # fmt: skip
    assert verdict_of(CLAIM_2, rows) == (FAILS, FAILS)


# --- static force reflection in case 1.2 -----------------------------------------------------

CLAIM_3 = "static_force_reflection_case1.2"


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ((0.01, 0.049), (HOLDS, HOLDS)),
        ((0.01, 0.06), (SOME, HOLDS)),  # the shipped result: noise on seed 1
        ((0.06, 0.01), (SOME, FAILS)),
        ((LIM, LIM), (FAILS, FAILS)),
        ((NAN, 0.01), (SOME, FAILS)),  # no static window on seed 0: not achieved
        ((0.2, 0.3), (FAILS, FAILS)),
    ],
)
def test_static_force_reflection_case12(values, expected):
    rows = paper_rows()
    for seed, v in zip(SEEDS, values, strict=True):
        change(rows, "static_force_reflection_error", v, scenario="case1.2",
               controller="predictive_pd", seed=seed)  # fmt: skip
    found = {c["id"]: c for c in paper.claims(rows, scaling_rows())}
    assert (found[CLAIM_3]["verdict"], found[CLAIM_3]["verdict_seed0"]) == expected
    assert ("note" in found[CLAIM_3]) == (expected[0] != HOLDS)


# --- force reflection inaccurate in case 2.2 -------------------------------------------------

CLAIM_4 = "force_reflection_inaccurate_case2.2"


@pytest.mark.parametrize(
    ("case22", "expected"),
    [
        ((1.0, 0.9), (HOLDS, HOLDS)),  # case 1.2: 0.02
        ((1.0, NAN), (SOME, HOLDS)),  # the shipped result: seed 1 never held still
        ((0.01, 1.0), (SOME, FAILS)),
        ((0.02, 0.02), (FAILS, FAILS)),  # as accurate as case 1.2: not "less accurate"
        ((NAN, NAN), (FAILS, FAILS)),
    ],
)
def test_force_reflection_inaccurate_case22(case22, expected):
    rows = paper_rows()
    for seed, v in zip(SEEDS, case22, strict=True):
        change(rows, "static_force_reflection_error", v, scenario="case2.2",
               controller="predictive_pd", seed=seed)  # fmt: skip
    assert verdict_of(CLAIM_4, rows) == expected


def test_force_reflection_inaccurate_compares_per_seed():
    """Seed 1's case 2.2 error beats seed 0's case 1.2 error but not its own seed's."""
    rows = paper_rows()
    change(rows, "static_force_reflection_error", 0.5, scenario="case1.2",
           controller="predictive_pd", seed=1)  # fmt: skip
    change(rows, "static_force_reflection_error", 0.3, scenario="case2.2",
           controller="predictive_pd", seed=1)  # fmt: skip
    assert verdict_of(CLAIM_4, rows) == (SOME, HOLDS)


# --- larger impedance: better in case 2.2, worse in free motion --------------------------------

CLAIM_5 = "larger_impedance_improves_case2.2_costs_free_motion"


def test_impedance_claim_partly_holds_when_one_part_fails():
    # the shipped result: the delay-free deviation is not higher at the largest factor
    rows = change(scaling_rows(), "rms_delay_free_deviation", 0.16, scenario="case2.1",
                  impedance_factor=4.0)  # fmt: skip
    assert verdict_of(CLAIM_5, scale_table=rows) == (PARTLY, PARTLY)
    found = {c["id"]: c for c in paper.claims(paper_rows(), rows)}[CLAIM_5]
    assert found["measured"]["parts"] == {
        "force_error_lower": True,
        "prediction_error_lower": True,
        "free_motion_coordination_error_higher": True,
        "free_motion_delay_free_deviation_higher": False,
    }
    assert "note" in found


@pytest.mark.parametrize(
    ("scenario", "key"),
    [
        ("case2.2", "static_force_reflection_error"),
        ("case2.2", "rms_prediction_error"),
        ("case2.1", "rms_coordination_error"),
        ("case2.1", "rms_delay_free_deviation"),
    ],
)
def test_impedance_claim_each_part_counts(scenario, key):
    rows = scaling_rows()
    lo, hi = (_row(rows, scenario, f)[key] for f in (FACTORS[0], FACTORS[-1]))
    change(rows, key, lo, scenario=scenario, impedance_factor=FACTORS[-1])  # no change: fails
    assert verdict_of(CLAIM_5, scale_table=rows) == (PARTLY, PARTLY)
    change(rows, key, hi, scenario=scenario, impedance_factor=FACTORS[-1])
    assert verdict_of(CLAIM_5, scale_table=rows) == (HOLDS, HOLDS)


def test_impedance_claim_fails_when_every_part_is_reversed():
    rows = scaling_rows()
    for (scenario, key), values in _SCALED.items():
        for factor, v in zip(FACTORS, reversed(values), strict=True):
            change(rows, key, v, scenario=scenario, impedance_factor=factor)
    assert verdict_of(CLAIM_5, scale_table=rows) == (FAILS, FAILS)


def test_impedance_claim_compares_smallest_and_largest_factor():
    """Row order and the middle factor do not matter; NaN at an end fails that part."""
    rows = scaling_rows()[::-1]
    change(rows, "static_force_reflection_error", 5.0, scenario="case2.2", impedance_factor=2.0)
    assert verdict_of(CLAIM_5, scale_table=rows) == (HOLDS, HOLDS)
    change(rows, "rms_prediction_error", NAN, scenario="case2.2", impedance_factor=1.0)
    assert verdict_of(CLAIM_5, scale_table=rows) == (PARTLY, PARTLY)


def test_impedance_claim_without_scaling_rows_is_not_measured():
    assert verdict_of(CLAIM_5, scale_table=[]) == (NONE, NONE)
    assert verdict_of(CLAIM_1, scale_table=[]) == (HOLDS, HOLDS)  # the paper rows still count


def _row(rows: list[dict], scenario: str, factor: float) -> dict:
    return next(r for r in rows if r["scenario"] == scenario and r["impedance_factor"] == factor)


def test_claims_name_the_runs_that_sat_on_a_joint_stop():
    rows = change(paper_rows(), "time_on_stop_slave", 4.5, scenario="case2.2",
                  controller="predictive_pd")  # fmt: skip
    found = {c["id"]: c for c in paper.claims(rows, scaling_rows())}
    assert any(
        "case2.2 predictive_pd" in s for s in found["coordination_after_release"]["joint_stops"]
    )
    assert found["prediction_reduces_coordination_error"]["joint_stops"] == []  # reads case 1.1
    assert "joint stop" in paper.claims_md(list(found.values()), 2)
    clean = {c["id"]: c for c in paper.claims(paper_rows(), scaling_rows())}
    assert all(c["joint_stops"] == [] for c in clean.values())
