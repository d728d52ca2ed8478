# The benchmark suite: quick mode end to end, output schemas, determinism, pairing identities.
from __future__ import annotations

import csv
import dataclasses
import importlib
import itertools
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from benchmarks import _common as common
from benchmarks import cross_backend, paper, report, run, scaling, sweep
from teleop_gym.control import CONTROLLERS
from teleop_gym.metrics import SUMMARY_KEYS
from teleop_gym.runner import delay_free_deviation, run_scenario

CASES = ("case1.1", "case1.2", "case2.1", "case2.2")
PAPER_COLUMNS = {
    "scenario",
    "controller",
    "seed",
    "rms_coordination_error",
    "final_coordination_error",
    "rms_delay_free_deviation",
    "static_force_reflection_error",
    "rms_prediction_error",
    "stable",
}


def _header(path: Path) -> list[str]:
    with open(path, newline="") as f:
        return next(csv.reader(f))


def test_paper_cases_schema(quick_out: Path) -> None:
    rows = report.read_csv(quick_out / "paper_cases.csv")
    assert PAPER_COLUMNS <= set(_header(quick_out / "paper_cases.csv"))
    # the shipped learned residuals add rows on case 2.1 (stable-baselines3 is a test extra)
    learned = {(s, c) for s in paper.LEARNED_CASES for c in paper.LEARNED}
    assert {(r["scenario"], r["controller"]) for r in rows} == {
        (s, c) for s in CASES for c in CONTROLLERS
    } | learned
    for r in rows:
        if (r["scenario"], r["controller"]) in learned:
            assert r["stable"] and r["rms_delay_free_deviation"] > 0
    assert all(r["seed"] == 0 for r in rows)
    assert all(isinstance(r["stable"], bool) for r in rows)
    data = json.loads((quick_out / "paper_cases.json").read_text())
    assert set(data["units"]) >= PAPER_COLUMNS
    assert len(data["rows"]) == len(rows)
    assert set(data["rows"][0]) == set(_header(quick_out / "paper_cases.csv"))
    for r in rows:  # the oracle is its own partner; predictive PD has a prediction error
        if r["controller"] == "delay_free":
            assert r["rms_delay_free_deviation"] == 0.0
        if r["controller"] in ("pd", "wave"):
            assert math.isnan(r["rms_prediction_error"])
        if r["controller"] == "predictive_pd":
            assert r["rms_prediction_error"] > 0


def test_figures_non_empty(quick_out: Path) -> None:
    names = [f"fig_{s}_{c}.png" for s in CASES for c in CONTROLLERS]
    names += ["delay_sweep.png", "scaling.png"]
    for name in names:
        data = (quick_out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert 5_000 < len(data) < 200_000, (name, len(data))


def test_claims_schema(quick_out: Path) -> None:
    data = json.loads((quick_out / "claims.json").read_text())
    assert set(data["thresholds"]) == set(paper.THRESHOLDS)
    ids = [c["id"] for c in data["claims"]]
    assert len(ids) == 5 and len(set(ids)) == 5
    for c in data["claims"]:
        assert {"id", "claim", "test", "measured", "verdict", "verdict_seed0"} <= set(c)
        assert c["verdict"] in {
            "holds", "does not hold", "holds for some seeds", "partly holds", "not measured"
        }  # fmt: skip
    text = (quick_out / "claims.md").read_text()
    assert all(i in text for i in ids)


def test_sweep_schema(quick_out: Path) -> None:
    assert tuple(_header(quick_out / "delay_sweep.csv")) == sweep.COLUMNS
    rows = report.read_csv(quick_out / "delay_sweep.csv")
    assert len(rows) == len(sweep.QUICK.means) * len(CONTROLLERS)
    assert {r["backend"] for r in rows} == {"numpy"}
    for r in rows:
        assert r["t_max_s"] == pytest.approx(r["mean_delay_s"] + r["amplitude_s"])
        assert r["amplitude_s"] == pytest.approx(min(0.6 * r["mean_delay_s"], 0.9))
        assert isinstance(r["lemma2_feasible"], bool) and isinstance(r["degraded"], bool)
    by_mean = {r["mean_delay_s"]: r["lemma2_feasible"] for r in rows}
    assert by_mean[0.0] is True  # no delay: A + E Hurwitz
    data = json.loads((quick_out / "delay_sweep.json").read_text())
    assert 0 < data["lemma2_boundary_mean_s"] < 2
    assert set(data["first_degraded_mean_s"]) == set(CONTROLLERS)


def test_scaling_summary_timing(quick_out: Path) -> None:
    assert tuple(_header(quick_out / "scaling.csv")) == scaling.COLUMNS
    rows = report.read_csv(quick_out / "scaling.csv")
    assert {(r["scenario"], r["impedance_factor"]) for r in rows} == {
        (s, f) for s in scaling.SCENARIOS for f in scaling.QUICK.factors
    }
    assert "| Mbar, Bbar factor |" in (quick_out / "scaling.md").read_text()
    summary = (quick_out / "summary.md").read_text()
    assert paper.table_from_csv(quick_out / "paper_cases.csv") in summary
    assert "1 seed (0)" in summary
    # timing.json records the wall time, never judged; what is checked is what ran: every
    # distinct simulation of the four stages' plans once, for its full length
    timing = json.loads((quick_out / "timing.json").read_text())
    assert {"wall_s", "simulated_s_per_wall_s", "run_cpu_s_sum"} <= set(timing)
    cfg = run.config(True, None, learned=common.learned_available() is None)
    plays = paper.paper_plan(cfg) + sweep.plan(cfg.sweep) + scaling.plan(cfg.scaling)
    plays += cross_backend.plan(cfg.cross)
    distinct = {common.canonical(p) for p in plays}
    assert timing["runs"] == len(distinct) > len(CASES) * len(CONTROLLERS)
    assert timing["simulated_s"] == pytest.approx(sum(common.play_duration(p) for p in distinct))


def test_csv_independent_of_workers(quick_out: Path, tmp_path: Path) -> None:
    """One worker, scaling stage only: the same bytes as the two-worker full quick run."""
    assert run.main(["--quick", "--workers", "1", "--out", str(tmp_path), "--only",
                       "scaling", "--no-progress"]) == 0  # fmt: skip
    assert (tmp_path / "scaling.csv").read_bytes() == (quick_out / "scaling.csv").read_bytes()


def test_table_from_csv(tmp_path: Path) -> None:
    rows = [
        {"scenario": "case1.1", "controller": "pd", "seed": s, "stable": True,
         **{k: float(s + 1) for k in report.MAIN_METRICS}}
        for s in range(3)
    ]  # fmt: skip
    rows[0]["rms_prediction_error"] = math.nan
    cols = ["scenario", "controller", "seed", "stable", *report.MAIN_METRICS]
    report.write_csv(tmp_path / "t.csv", rows, cols)
    table = report.table_from_csv(tmp_path / "t.csv")
    lines = table.splitlines()
    assert lines[2].startswith("| case1.1 | pd | 2 ± 1 |")
    assert "2.5 ± 0.71" in lines[2]  # NaN left out: mean of (2, 3)
    assert lines[2].endswith("| 3/3 |")
    assert "3 seeds (0, 1, 2)" in table


def test_write_csv_round_trip(tmp_path: Path) -> None:
    rows = [{"a": 0.1 + 0.2, "b": math.nan, "c": True, "d": "x", "e": 3}]
    report.write_csv(tmp_path / "r.csv", rows, list(rows[0]))
    back = report.read_csv(tmp_path / "r.csv")[0]
    assert back["a"] == 0.1 + 0.2 and math.isnan(back["b"])
    assert back["c"] is True and back["d"] == "x" and back["e"] == 3


def test_delay_free_is_predictive_pd_at_zero_delay() -> None:
    """The identity the benchmark's run sharing rests on (see benchmarks/_common.py)."""
    kw = dict(backend="numpy", duration=1.5, delay_free_partner=False)
    a = run_scenario("case1.2", "predictive_pd", 1, delay=0.0, **kw, operator_kwargs={
        "noise_std": 0.02})  # fmt: skip
    b = run_scenario("case2.2", "delay_free", 1, **kw, operator_kwargs={"noise_std": 0.02})
    for key in ("q_m", "q_s", "tau_op", "tau_env", "zhat"):
        np.testing.assert_array_equal(a.series[key], b.series[key])


def test_paired_deviation_matches_runner() -> None:
    kw = dict(backend="numpy", duration=2.0)
    own = run_scenario("case2.1", "pd", 0, **kw)
    delayed = run_scenario("case2.1", "pd", 0, **kw, delay_free_partner=False)
    free = run_scenario("case1.1", "pd", 0, delay=0.0, **kw, delay_free_partner=False)
    value = delay_free_deviation("case2.1", delayed.series, free.series)
    assert value == own.metrics["rms_delay_free_deviation"]
    assert value > 0


def test_canonical_sharing() -> None:
    Play = common.Play
    p = Play("case2.1", "predictive_pd", 0)
    assert common.twin(p) == common.canonical(Play("case1.1", "delay_free", 0))
    assert common.twin(Play("case2.2", "wave", 1)) == Play("case1.2", "wave", 1, 0.0)
    assert common.canonical(p) == p
    assert common.canonical(Play("case1.1", "pd", 0, (0.0, 0.0))) == Play("case1.1", "pd", 0, 0.0)
    assert set(SUMMARY_KEYS) <= set(paper.COLUMNS)


def test_predictive_pd_auto_under_loss_is_the_max_run() -> None:
    """Any loss makes the channel asymmetric, so 'auto' resolves to 'max': canonical() runs
    the two specs once; simulated apart (per-env path) they give the same metrics."""
    from teleop_gym.runner import run_config

    Play = common.Play
    lossy = Play("case1.2", "predictive_pd", 1, 0.2, 1.0, "numpy", 6.0, 0.02,
                 ("gilbert_elliott", 0.2, 50.0))  # fmt: skip
    as_max = dataclasses.replace(lossy, compensation="max")
    assert common.canonical(lossy) == common.canonical(as_max) == as_max
    no_loss = dataclasses.replace(lossy, loss=0.0)
    assert common.canonical(no_loss) == no_loss  # 'measured' on a symmetric channel
    a, b = (run_config(common.play_config(p), p.seed, delay_free_partner=False).metrics
            for p in (lossy, as_max))  # fmt: skip
    assert math.isfinite(a["rms_coordination_error"])
    assert repr(a) == repr(b)


def _fake_clock(step: float):
    """A clock that advances by ``step`` at every read: a measurement between two reads
    spans exactly ``step``, whatever the machine."""
    reads = itertools.count()
    return lambda: next(reads) * step


@pytest.mark.parametrize(("step_s", "met"), [(0.002, True), (0.02, False)])
def test_bench_env_figures_are_per_tick_and_the_verdict_follows_them(
    capsys, monkeypatch, step_s, met
) -> None:
    """With a fake clock, each figure is the known span over its ticks (10 or 100 us per
    tick), and the target's verdict follows the loop figure. No test times anything: the
    real figures are machine dependent and only the benchmark prints them."""
    bench_env = importlib.import_module("benchmarks.bench_env")
    monkeypatch.setattr(time, "perf_counter", _fake_clock(step_s))  # bench_plant's too
    result = bench_env.main(["--ticks", "200", "--repeat", "1", "--json"])
    out = capsys.readouterr().out
    assert json.loads(out[out.index("{") :]) == result
    per_tick_us = step_s / 200 * 1e6  # 200 ticks; the env: 20 steps of 10 ticks
    for key in ("plant_tick_us", "loop_tick_us", "loop_tick_numpy_backend_us", "env_tick_us"):
        assert result[key] == pytest.approx(per_tick_us, rel=1e-9), key
    assert result["loop_over_plant"] == pytest.approx(1.0)
    assert result["target_met"] is met  # 10 us <= 50 us; 100 us is not


def test_bench_env_breakdown_charges_each_part_its_own_calls(monkeypatch) -> None:
    """The breakdown against an independent count of the calls to each part: with a clock
    that advances 1 us per read, a part's figure (us per tick) is its calls per measured tick,
    and the rest is what the timers' own reads leave; the warm-up must not count."""
    bench_env = importlib.import_module("benchmarks.bench_env")
    build = bench_env.build_system
    calls: dict[str, int] = dict.fromkeys([name for name, _, _ in bench_env.STAGES], 0)
    warm = {}

    def counted_system(*args, **kwargs):
        system = build(*args, **kwargs)
        owners = {"plant": [system.plant], "operator": [system.operator],
                  "master": [system.controller.master], "slave": [system.controller.slave],
                  "links": [system.forward, system.backward]}  # fmt: skip

        def counter(name, method):
            def wrapper(*a, **kw):
                calls[name] += 1
                return method(*a, **kw)

            return wrapper

        for name, owner, methods in bench_env.STAGES:
            for obj in owners[owner]:
                for method in methods:
                    setattr(obj, method, counter(name, getattr(obj, method)))
        tick = system.tick

        def counted_tick(*a, **kw):
            if system.k == 1000:  # the first measured tick: after the 1000-tick warm-up
                warm.update(calls)
            return tick(*a, **kw)

        system.tick = counted_tick
        return system

    monkeypatch.setattr(bench_env, "build_system", counted_system)
    monkeypatch.setattr(time, "perf_counter_ns", _fake_clock(1000))
    ticks = 300
    stages = bench_env.stage_breakdown(ticks)
    measured = {name: calls[name] - warm[name] for name in calls}
    assert all(n >= ticks for n in measured.values())  # every part runs at least once a tick
    for name, n in measured.items():
        assert stages[name] == pytest.approx(n / ticks, rel=1e-12), name
    total = sum(measured.values())  # two reads per timed call, and the loop's own two
    assert stages["total (with timers)"] == pytest.approx((2 * total + 1) / ticks, rel=1e-12)
    assert stages["tick loop (the rest)"] == pytest.approx((total + 1) / ticks, rel=1e-9)


def test_statistical_rows_on_the_batched_engine(quick_out: Path) -> None:
    """The stats stage: every cell with its seeds, means inside their 95 % intervals, and a
    run of the batched engine equal to the per-env runner's run of the same config and seed
    (metrics to 1e-9), amplitude factors drawn in the stated range."""
    from benchmarks import stats
    from teleop_gym.runner import run_config

    runs = report.read_csv(quick_out / "stats_runs.csv")
    cells = report.read_csv(quick_out / "stats.csv")
    assert len(runs) == len(CASES) * len(CONTROLLERS) * stats.QUICK.seeds
    assert {(r["scenario"], r["controller"]) for r in cells} == {
        (c, k) for c in CASES for k in CONTROLLERS
    }
    from scipy.stats import t as student

    m = "rms_coordination_error"
    for r in cells:  # mean and t interval recomputed from the per-run rows
        assert r["seeds"] == stats.QUICK.seeds and r[f"{m}_n"] == stats.QUICK.seeds
        x = np.array([q[m] for q in runs if (q["scenario"], q["controller"]) ==
                      (r["scenario"], r["controller"])])  # fmt: skip
        half = student.ppf(0.975, x.size - 1) * x.std(ddof=1) / np.sqrt(x.size)
        assert r[m] == pytest.approx(x.mean(), rel=1e-12)
        assert r[f"{m}_ci_high"] - r[m] == pytest.approx(half, rel=1e-9)
    free = [r for r in runs if r["scenario"] == "case2.1"]
    assert all(0.8 <= r["amplitude_scale"] <= 1.2 for r in free)
    assert len({r["amplitude_scale"] for r in free}) == stats.QUICK.seeds
    row = next(r for r in runs if (r["scenario"], r["controller"], r["seed"])
               == ("case2.1", "predictive_pd", 2))  # fmt: skip
    ref = run_config(stats._config(stats.QUICK, "case2.1", "predictive_pd", 2), 2).metrics
    for key in ("rms_coordination_error", "rms_delay_free_deviation", "rms_prediction_error"):
        assert row[key] == pytest.approx(ref[key], rel=1e-9, abs=1e-12), key
    assert "95 % confidence interval" in (quick_out / "stats.md").read_text()
    pairs = report.read_csv(quick_out / "stats_paired.csv")
    pair = next(r for r in pairs if (r["scenario"], r["b"], r["metric"])
                == ("case2.1", "pd", "rms_coordination_error"))  # fmt: skip
    by = {(q["controller"], q["seed"]): q[m] for q in runs if q["scenario"] == "case2.1"}
    diff = [by["predictive_pd", s] - by["pd", s] for s in range(stats.QUICK.seeds)]
    assert pair["n"] == stats.QUICK.seeds
    assert pair["mean_difference"] == pytest.approx(np.mean(diff), rel=1e-12)
