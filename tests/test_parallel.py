# Running tasks in parallel: order, failures kept apart, and the same results on Ray.
"""teleop_gym.parallel and its users: the benchmark's runs and the training grid.

The Ray tests start one local Ray with 2 CPUs for this module (the optional extra ``cluster``;
skipped with the reason where Ray is not installed; ``.ci/run`` installs it).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

from benchmarks import _common, report, run
from benchmarks._common import Play, failures, run_plays
from teleop_gym import parallel
from teleop_gym.parallel import TaskFailure, run_tasks


def _square(x: int) -> int:
    if x == 3:
        raise ValueError(f"three is not allowed, actual value: {x}")
    return x * x


@pytest.mark.parametrize("workers", [1, 2])
def test_results_in_task_order_and_a_failure_in_its_slot(workers: int) -> None:
    ticks = []
    out = run_tasks(_square, [(i,) for i in range(6)], [f"cell {i}" for i in range(6)],
                    workers=workers, progress=lambda: ticks.append(1))  # fmt: skip
    assert out[:3] == [0, 1, 4] and out[4:] == [16, 25]
    failure = out[3]
    assert isinstance(failure, TaskFailure)
    assert failure.label == "cell 3"
    assert failure.error == "ValueError: three is not allowed, actual value: 3"
    assert "_square" in failure.traceback
    assert len(ticks) == 6


def test_bad_arguments_are_named() -> None:
    with pytest.raises(ValueError, match="labels must have one entry per task"):
        run_tasks(_square, [(1,)], [])
    with pytest.raises(ValueError, match="workers must be an int >= 1, actual value: 0"):
        run_tasks(_square, [(1,)], ["a"], workers=0)


def test_a_failed_run_leaves_nan_rows_and_is_reported(monkeypatch, tmp_path: Path) -> None:
    """One scaling run raises: the stage still writes every row (that one NaN), the run is
    listed with its cell in failures.json and the exit status is 1."""
    real = _common.play_config  # the quick run's numpy plays run on the batched engine

    def flaky(p: Play):
        if p.impedance == 4.0:
            raise RuntimeError("the plant caught fire")
        return real(p)

    monkeypatch.setattr(_common, "play_config", flaky)
    argv = ["--quick", "--workers", "1", "--only", "scaling", "--no-progress", "--no-learned",
            "--out", str(tmp_path)]  # fmt: skip
    assert run.main(argv) == 1
    rows = report.read_csv(tmp_path / "scaling.csv")
    assert {r["impedance_factor"] for r in rows} == {1.0, 4.0}
    for r in rows:
        assert math.isnan(r["rms_coordination_error"]) == (r["impedance_factor"] == 4.0)
    found = json.loads((tmp_path / "failures.json").read_text())
    assert found and all("impedance 4 " in f["cell"] for f in found)
    assert all(f["error"] == "RuntimeError: the plant caught fire" for f in found)
    monkeypatch.setattr(_common, "play_config", real)
    assert run.main(argv) == 0
    assert not (tmp_path / "failures.json").exists()  # a clean rerun removes the stale list


# ---------------------------------------------------------------- on Ray


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray", reason=parallel.RAY_MISSING)
    parallel.connect("local", 2)
    yield ray
    ray.shutdown()


def test_workers_are_set_up_by_the_hook(local_ray) -> None:
    """Each worker registers the envs before its first task (Ray's setup hook): a task
    pickled by value that only imports gymnasium finds them."""

    def probe() -> tuple[bool, str | None]:
        import gymnasium as gym

        return "PredPDTeleop-v0" in gym.registry, os.environ.get("OMP_NUM_THREADS")

    assert run_tasks(probe, [()] * 2, ["a", "b"], workers=2, ray="local") == [(True, "1")] * 2
    env = local_ray.get_runtime_context().runtime_env
    assert env["worker_process_setup_hook"] == "teleop_gym.parallel.worker_setup"


def test_a_raising_ray_task_is_reported_with_its_cell(local_ray) -> None:
    plays = [
        Play("case1.1", "pd", 0, 0.05, backend="numpy", duration=0.5),
        Play("case1.1", "no_such_controller", 0, 0.05, backend="numpy", duration=0.5),
    ]
    results, _ = run_plays(plays, 2, progress=False, ray="local")
    assert results[plays[0]]["metrics"]["stable"] is True
    (failure,) = failures(results)
    assert failure.label.startswith("case1.1 / no_such_controller / seed 0 / delay 0.05")
    assert "no_such_controller" in failure.error
    assert math.isnan(results[plays[1]]["metrics"]["rms_coordination_error"])


def test_quick_benchmark_on_ray_is_byte_identical(local_ray, quick_out, quick_args, tmp_path):
    """``paper.py --quick --ray``: every file of every stage that ``--ray`` dispatches, but
    the timings, the same bytes as the process-pool run of the same options (``quick_out``,
    conftest.py). The statistical rows (``stats``) run on the batched engine in this process
    whatever ``--ray`` says, so their stage is left out here (``tests/test_benchmarks.py``
    checks it)."""
    pool, ray_out = quick_out, tmp_path / "ray"
    on_ray = [s for s in run.STAGES if s != "stats"]
    only = [arg for stage in on_ray for arg in ("--only", stage)]
    assert run.main([*quick_args, *only, "--out", str(ray_out), "--ray"]) == 0

    def files(root: Path) -> list[str]:
        return sorted(str(p.relative_to(root)) for p in root.rglob("*")
                      if p.is_file() and p.name != "timing.json"
                      and not p.name.startswith("stats"))  # fmt: skip

    names = files(pool)
    assert any(n.endswith(".png") for n in names) and "paper_cases.csv" in names
    assert any(n.startswith("clips/") for n in names)  # the clips stage is compared too
    assert files(ray_out) == names
    differ = [n for n in names if (pool / n).read_bytes() != (ray_out / n).read_bytes()]
    assert not differ


def test_training_grid_on_ray_then_resumed(local_ray, tmp_path: Path, capsys) -> None:
    pytest.importorskip("stable_baselines3")
    from baselines import train

    argv = ["--algo", "ppo", "--config", "residual", "--seeds", "0", "1", "--timesteps", "128",
            "--set", "n_steps=64", "--set", "batch_size=32", "--eval-freq", "1000000",
            "--env-kwargs", '{"duration": 2.0}', "--log-dir", str(tmp_path), "--no-progress",
            "--ray"]  # fmt: skip
    rows = train.main(argv)
    assert [r["trial"] for r in rows] == ["ppo_residual_seed0", "ppo_residual_seed1"]
    assert [r["status"] for r in rows] == ["done", "done"]
    for seed, r in enumerate(rows):
        card = json.loads((tmp_path / r["trial"] / "model.json").read_text())
        assert card["seed"] == seed and card["n_timesteps"] == 128
        assert card["hyperparams"]["n_steps"] == 64
        assert (tmp_path / r["trial"] / "model.zip").stat().st_size > 0
        assert "--ray" not in card["command"] and f"--seed {seed}" in card["command"]
    grid = report.read_csv(tmp_path / "ppo_residual_grid.csv")
    assert [g["status"] for g in grid] == ["done", "done"]
    capsys.readouterr()
    again = train.main(argv)  # resumed: both trials are already done
    assert [r["status"] for r in again] == ["done (skipped: already run)"] * 2
    assert "0 to run" in capsys.readouterr().out


def test_a_ray_trial_that_died_before_it_started_is_an_error_not_done(tmp_path, monkeypatch):
    """A worker that dies in its setup leaves a result without a config: the run whose model
    card is missing is reported with that error (it used to raise a TypeError instead)."""
    import types

    tune = pytest.importorskip("ray.tune", reason=parallel.RAY_MISSING)
    from baselines import train

    died = types.SimpleNamespace(error=RuntimeError("worker setup failed"), config=None)
    ran = types.SimpleNamespace(error=None, config={"argv": ["--seed", "1"]})

    class FakeTuner:
        def __init__(self, *args, **kwargs):
            pass

        def fit(self):
            return [died, ran]

    monkeypatch.setattr(parallel, "connect", lambda address: None)
    monkeypatch.setattr(tune, "Tuner", FakeTuner)
    (tmp_path / "seed1").mkdir()
    (tmp_path / "seed1" / "model.json").write_text("{}")
    todo = [("seed0", 0, {}), ("seed1", 1, {})]
    args = types.SimpleNamespace(ray="auto", threads=1, name="x", algo="ppo", config="c")
    errors = train._tune(args, tmp_path, todo, [["--seed", "0"], ["--seed", "1"]])
    assert errors == {"seed0": "RuntimeError: worker setup failed (a trial that died before "
                                "it started)"}  # fmt: skip


def test_a_failing_trial_is_reported_and_the_others_run(tmp_path: Path) -> None:
    """Without Ray the grid runs here; a trial that raises is listed, the others finish."""
    pytest.importorskip("stable_baselines3")
    from baselines import train

    argv = [
        "--algo",
        "ppo",
        "--config",
        "residual",
        "--grid",
        "n_steps=64,-5",
        "--timesteps",
        "64",
        "--set",
        "batch_size=32",
        "--eval-freq",
        "1000000",
        "--env-kwargs",
        '{"duration": 2.0}',
        "--log-dir",
        str(tmp_path),
        "--no-progress",
    ]
    rows = train.main(argv)  # fmt: skip
    assert [r["trial"] for r in rows] == ["ppo_residual_n_steps64_seed0",
                                          "ppo_residual_n_steps-5_seed0"]  # fmt: skip
    assert rows[0]["status"] == "done"
    assert rows[1]["status"].startswith("error: ")


def test_shipped_code_excludes_results_and_history() -> None:
    shipped = parallel.shipped_code()
    assert 0 < shipped["bytes"] < 64 * 2**20
    assert parallel._excluded(Path(".git/config"))
    assert parallel._excluded(Path("benchmarks/results/paper_cases.csv"))
    assert not parallel._excluded(Path("benchmarks/paper.py"))


def test_grid_values_are_numbers_and_each_appears_once() -> None:
    from baselines import train

    args = train._parser().parse_args(["--algo", "ppo", "--grid", "learning_rate=3e-4,1e-4",
                                       "--seeds", "0", "1"])  # fmt: skip
    found = train.trials(args)
    assert [seed for _, seed, _ in found] == [0, 1, 0, 1]
    assert [o["learning_rate"] for _, _, o in found] == [3e-4, 3e-4, 1e-4, 1e-4]  # not "3e-4"
    twice = train._parser().parse_args(["--algo", "ppo", "--seeds", "0", "0"])
    with pytest.raises(ValueError, match=r"--seeds: each seed once, actual value: \[0, 0\]"):
        train.trials(twice)
    same = train._parser().parse_args(["--algo", "ppo", "--grid", "n_steps=64,64"])
    with pytest.raises(ValueError, match="--grid n_steps: each value once"):
        train.trials(same)
    with pytest.raises(SystemExit) as exc:  # on the command line: a usage error, status 2
        train.main(["--algo", "ppo", "--seeds", "0", "0"])
    assert exc.value.code == 2


def test_a_failed_sweep_cell_reads_as_degraded() -> None:
    from benchmarks import sweep

    row = {"stable": math.nan, "final_coordination_error": math.nan,
           "rms_delay_free_deviation": math.nan}  # fmt: skip
    assert sweep.is_degraded(row)
    assert not sweep.is_degraded({**row, "stable": True})
