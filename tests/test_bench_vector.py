# benchmarks/bench_vector.py's decomposition of the Gymnasium layer's share of the engine.
"""``bench_vector`` prints ``make_vec``'s rate beside the bare engine's (issue 32's target) and,
to say where the difference goes, the same engine ``make_vec`` builds stepped by hand: one
kernel call per agent step, and one call for all the ticks. These check that the measure
steps that engine as the env does and that the Speed page's row is written from the run."""

from __future__ import annotations

import math

from benchmarks import bench_vector


def test_the_env_engine_is_stepped_in_agent_steps_and_in_one_call() -> None:
    per_step, one_call, n_sub = bench_vector.engine_as_the_env_steps_it(4, 3)
    assert n_sub == 10  # the env's 10 ms agent step of 1 ms ticks
    assert all(math.isfinite(v) and v > 0 for v in (per_step, one_call))


def test_the_speed_table_shows_where_the_layer_cost_goes() -> None:
    out = {"per_env_numpy_ticks_per_s": 1e4, "per_env_compiled_numpy_ticks_per_s": 5e4,
           "raw_pybullet_plant_ticks_per_s": 4e4, "per_env_compiled_pybullet_ticks_per_s": 3e4,
           "per_env_pybullet_ticks_per_s": 1e4, "vector_env_agent_steps_per_s_N256": 4e4,
           "single_env_agent_steps_per_s": 2e3,
           "batched": [{"N": 1024, "env_ticks_per_s": 2e6, "speedup_vs_per_env": 200.0,
                        "bytes_per_env": 2**20}],
           "gym_layer": {"vector_env_ticks_per_s_N1024": 6e5,
                         "bare_engine_ticks_per_s_N1024": 2e6, "vector_over_bare": 0.3,
                         "single_env_ticks_per_s": 2e4, "compiled_tick_ticks_per_s": 5e4,
                         "single_over_tick": 0.4,
                         "env_engine_per_agent_step_ticks_per_s_N1024": 7.5e5,
                         "env_engine_one_call_ticks_per_s_N1024": 1.5e6}}  # fmt: skip
    table = bench_vector.table(out)
    row = next(line for line in table.splitlines() if line.startswith("| where it goes"))
    assert "0.75 M env-ticks/s" in row and "keeps 80%" in row  # 6e5 / 7.5e5
    assert "1.50 M" in row and "keeps 50%" in row  # 7.5e5 / 1.5e6
