# Env-ticks per second of the batched engine against N, beside the per-env path of the same run.
"""Throughput of the batched engine: ``python -m benchmarks.bench_vector [--quick]``.

Every figure is printed beside its baseline measured in the same run, on this machine, each
the best of :data:`REPEATS` timed windows (baselines too; a shared host's load comes and goes):

1. env-ticks/s of case 1.1 with predictive PD, its channel (``0.25 + 0.1 sin t``) and the
   scripted operator, for N = 1, 16, 256, 1024, 4096 envs (:class:`teleop_gym.batch.BatchEngine`,
   one kernel call per 1024 ticks), beside the per-env path on its Python objects
   (``TeleopSystem.tick``, ``compiled=False``, on the numpy plant), and the memory the batch
   holds per env;
2. the per-env tick on PyBullet, compiled (the env's path) and on the Python objects, beside
   the raw PyBullet plant tick (``bench_plant``), with the 1.5x target's verdict;
3. ``gym.make_vec(..., vectorization_mode="vector_entry_point")`` at a 10 ms agent step and
   N = 256: agent steps/s, and the share of SB3 PPO's wall time spent in the env; what the
   Gymnasium layer keeps of the engine: ``make_vec`` at N = 1024 in env-ticks/s against the
   bare engine's N = 1024 row (target >= 80 %), one ``gym.make`` numpy env against the
   compiled per-env tick (target >= 60 %);
4. the JIT: a fresh interpreter that builds an engine and runs one tick, with an empty numba
   cache (cold) and with the cache (warm);
5. two learned agents: agent steps/s (per agent, summed over envs, residual actions, 10 ms
   agent step) of ``teleop_gym.multiagent.engine_parallel_vector_env`` (the engine,
   ``side="both"``) beside ``parallel_vector_env`` (the per-env Python path) at N = 256 and
   1024, and their ratio (``--two-agents``: this row alone).

Writes ``benchmarks/results/vector.json`` and the engine table of ``docs/speed.md`` (between
its ``vector-table`` markers; ``--render-only`` rewrites it from the shipped JSON).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from teleop_gym.batch import BatchEngine
from teleop_gym.config import TeleopConfig, build_system

RESULTS = Path(__file__).resolve().parent / "results"
SIZES = (1, 16, 256, 1024, 4096)
REPEATS = 3  # timed windows per figure, the best kept: this shared host's load comes and goes


def _config(backend: str = "numpy") -> TeleopConfig:
    return TeleopConfig.make("case1.1", backend=backend, operator_noise=0.1)


def per_env(ticks: int, backend: str, compiled: bool = False) -> float:
    """Env-ticks/s of one per-env system: on its Python objects (a user's controller's path,
    and before issue 14 every run's), or on the compiled tick (the env's and the runner's)."""
    config = _config(backend)
    system = build_system(config, compiled=compiled)
    sc = config.scenario
    system.reset(np.random.default_rng(0), sc.q0_master, sc.q0_slave)
    for _ in range(100):
        system.tick()
    best = 0.0
    for _ in range(REPEATS):
        start = time.perf_counter()
        for _ in range(ticks):
            system.tick()
        best = max(best, ticks / (time.perf_counter() - start))
    system.close()
    return best


def raw_pybullet(ticks: int) -> float:
    from .bench_plant import measure_plant_tick

    return 1.0 / min(measure_plant_tick(ticks) for _ in range(REPEATS))


def batched(n: int, ticks: int) -> tuple[float, float]:
    """Env-ticks/s of ``n`` envs over ``ticks`` ticks, and the batch's bytes per env."""
    engine = BatchEngine(_config(), n)
    engine.reset(range(n), [np.random.default_rng(s) for s in range(n)])
    # one pass over the histories' ring first: its pages are zeroed by the OS on first touch
    # (1.2 GB at N = 1024), once per engine like the JIT, so the timed ticks are the steady
    # state of a long run; 50 ticks left most of it to the timed ticks
    engine.step(engine.history)
    best = 0.0
    for _ in range(REPEATS):
        start = time.perf_counter()
        engine.step(ticks)
        best = max(best, n * ticks / (time.perf_counter() - start))
    assert (engine.status == 0).all(), engine.reasons()
    arrays = (engine.F, engine.I, engine.PF, engine.PI, engine.hist, engine.rstamp, engine.buf,
              engine.ub, engine.lmat, engine.noise, engine.trace_table)  # fmt: skip
    return best, sum(a.nbytes for a in arrays) / n


def vector_env(n: int, steps: int) -> float:
    """Agent steps/s (summed over envs) of gym.make_vec at a 10 ms agent step."""
    import gymnasium as gym

    venv = gym.make_vec("PredPDTeleop-v0", num_envs=n, vectorization_mode="vector_entry_point")
    return n * _steps_per_s(venv, np.zeros((n, 2)), steps)


def single_env(steps: int, backend: str = "numpy") -> float:
    """Agent steps/s of one ``gym.make`` env at a 10 ms agent step (the per-env baseline)."""
    import gymnasium as gym

    env = gym.make("PredPDTeleop-v0", backend=backend)
    return _steps_per_s(env, np.zeros(2, dtype=np.float32), steps)


def engine_as_the_env_steps_it(n: int, steps: int) -> tuple[float, float, int]:
    """Env-ticks/s of the engine ``gym.make_vec`` builds (its config, role and reward sums),
    stepped without the Gymnasium layer: one kernel call per agent step of ``n_sub`` ticks,
    and one call for all ``steps * n_sub`` ticks; and ``n_sub``. Their ratio is what a kernel
    call costs beyond its ticks, which the vector env pays once per agent step."""
    import gymnasium as gym

    venv = gym.make_vec("PredPDTeleop-v0", num_envs=n, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    engine, n_sub = venv.unwrapped.engine, venv.unwrapped.n_sub
    actions = np.zeros((n, engine.action_width))
    engine.step(n_sub, actions)
    per_step = long = 0.0
    for _ in range(REPEATS):
        start = time.perf_counter()
        for _ in range(steps):
            engine.step(n_sub, actions)
        per_step = max(per_step, n * n_sub * steps / (time.perf_counter() - start))
        start = time.perf_counter()
        engine.step(n_sub * steps, actions)
        long = max(long, n * n_sub * steps / (time.perf_counter() - start))
    assert (engine.status == 0).all(), engine.reasons()
    venv.close()
    return per_step, long, n_sub


def gym_layer(out: dict, quick: bool) -> dict:
    """What the Gymnasium layer keeps of the engine's rate (issue 32's targets): ``make_vec``
    at N = 1024 and a 10 ms agent step (10 ticks) in env-ticks/s against the bare engine's
    N = 1024 row, and one ``gym.make`` numpy env against the compiled per-env tick."""
    from teleop_gym.env import PredPDTeleopEnv

    n_sub = PredPDTeleopEnv(backend="numpy").n_sub
    bare = next(row["env_ticks_per_s"] for row in out["batched"] if row["N"] == 1024)
    vec = n_sub * vector_env(1024, 20 if quick else 100)
    single = n_sub * out["single_env_agent_steps_per_s"]
    tick = out["per_env_compiled_numpy_ticks_per_s"]
    per_step, long, _ = engine_as_the_env_steps_it(1024, 20 if quick else 100)
    row = {"vector_env_ticks_per_s_N1024": vec, "bare_engine_ticks_per_s_N1024": bare,
           "vector_over_bare": vec / bare, "single_env_ticks_per_s": single,
           "compiled_tick_ticks_per_s": tick, "single_over_tick": single / tick,
           "env_engine_per_agent_step_ticks_per_s_N1024": per_step,
           "env_engine_one_call_ticks_per_s_N1024": long}  # fmt: skip
    print(f"gym.make_vec, N = 1024, 10 ms agent step: {vec:,.0f} env-ticks/s, the bare engine "
          f"{bare:,.0f}: {vec / bare:.0%} (target >= 80 %)")  # fmt: skip
    print(f"  where it goes: make_vec's own engine, one kernel call per agent step without the "
          f"Gymnasium layer {per_step:,.0f} (the layer keeps {vec / per_step:.0%} of it), in "
          f"one call {long:,.0f} (a call per agent step keeps {per_step / long:.0%})")  # fmt: skip
    print(f"gym.make, numpy plant, 10 ms agent step: {single:,.0f} env-ticks/s, the compiled "
          f"per-env tick {tick:,.0f}: {single / tick:.0%} (target >= 60 %)")  # fmt: skip
    return row


def _steps_per_s(env, action, steps: int) -> float:
    """Calls of ``env.step(action)`` per second after a reset and one step; closes ``env``."""
    env.reset(seed=0)
    env.step(action)
    start = time.perf_counter()
    for _ in range(steps):
        env.step(action)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def two_agent_steps(form: str, n: int, steps: int) -> float:
    """Agent steps/s of each agent (env steps x ``n``) of a two-agent vector form, residual
    actions of 0.1 for both agents: ``"engine"`` (the batched engine) or ``"per_env"``
    (``parallel_vector_env``, one two-agent env after another on its Python halves)."""
    from teleop_gym import multiagent

    if form == "engine":
        venv = multiagent.engine_parallel_vector_env(n, operator_noise=0.02)
    else:
        venv = multiagent.parallel_vector_env(n, backend="numpy", operator_noise=0.02)
    actions = {a: np.full((n, 2), 0.1) for a in multiagent.AGENTS}
    venv.reset(seed=0)
    venv.step(actions)
    best = 0.0
    for _ in range(REPEATS):
        start = time.perf_counter()
        for _ in range(steps):
            venv.step(actions)
        best = max(best, n * steps / (time.perf_counter() - start))
    venv.close()
    return best


def two_agents(sizes=(256, 1024), quick: bool = False) -> list[dict]:
    """The engine's two-agent form against ``parallel_vector_env``, same N, same run."""
    rows = []
    print(f"{'N':>6} {'engine agent steps/s':>21} {'per-env':>10} {'ratio':>7}  (two agents)")
    for n in sizes:
        engine = two_agent_steps("engine", n, 20 if quick else 100)
        per = two_agent_steps("per_env", n, 1 if quick else 3)
        rows.append({"N": n, "engine_agent_steps_per_s": engine,
                     "per_env_agent_steps_per_s": per, "ratio": engine / per})  # fmt: skip
        print(f"{n:>6} {engine:>21,.0f} {per:>10,.0f} {engine / per:>6.0f}x")
    return rows


def ppo_share(n: int, rollouts: int) -> dict[str, float]:
    """SB3 PPO on the adapter: total wall time, time inside the env, agent steps/s."""
    from stable_baselines3 import PPO

    from teleop_gym.sb3 import SB3VecEnv

    venv = SB3VecEnv(n, seed=0)
    spent = [0.0]
    step_wait = venv.step_wait

    def timed():
        start = time.perf_counter()
        out = step_wait()
        spent[0] += time.perf_counter() - start
        return out

    venv.step_wait = timed
    model = PPO("MlpPolicy", venv, n_steps=64, batch_size=4096, n_epochs=4, device="cpu", seed=0)
    steps = n * 64 * rollouts
    start = time.perf_counter()
    model.learn(steps)
    total = time.perf_counter() - start
    return {"agent_steps": steps, "seconds": total, "env_seconds": spent[0],
            "env_share": spent[0] / total, "agent_steps_per_s": steps / total}  # fmt: skip


ENGINE_TICK = (
    "import time; t = time.perf_counter(); import numpy as np; "
    "from teleop_gym.batch import BatchEngine; from teleop_gym.config import TeleopConfig; "
    "e = BatchEngine(TeleopConfig.make('case1.1', backend='numpy'), 2); "
    "e.reset([0, 1], [np.random.default_rng(0)] * 2); e.step(1); "
    "print(time.perf_counter() - t)"
)


def jit_seconds(cold: bool) -> float:
    """A fresh interpreter: build an engine and run one tick (cold: an empty numba cache)."""
    from .bench_batch_plant import import_seconds

    return import_seconds(cold, ENGINE_TICK)


PAGE = Path(__file__).resolve().parents[1] / "docs" / "speed.md"
TABLE_MARKERS = ("<!-- vector-table:start -->", "<!-- vector-table:end -->")


def table(out: dict) -> str:
    """The Speed page's engine table, from a run's ``vector.json``."""
    base = out["per_env_numpy_ticks_per_s"]
    rows = ["| what | figure | baseline in the same run |", "|---|---:|---|"]
    for i, row in enumerate(out["batched"]):
        what = f"batched engine, N = {row['N']}" if i == 0 else f"N = {row['N']}"
        baseline = (f"per-env numpy path on the Python objects {base / 1e3:.1f}k env-ticks/s "
                    f"({row['speedup_vs_per_env']:.0f}x)" if i == 0
                    else f"{row['speedup_vs_per_env']:.0f}x")  # fmt: skip
        rows.append(f"| {what} | {row['env_ticks_per_s'] / 1e6:.2f} M env-ticks/s | {baseline} |")
    tick = out["per_env_compiled_numpy_ticks_per_s"]
    rows.append(f"| per-env numpy path, compiled tick | {tick / 1e3:.0f}k env-ticks/s | Python "
                f"objects {base / 1e3:.1f}k ({tick / base:.1f}x) |")  # fmt: skip
    raw = out["raw_pybullet_plant_ticks_per_s"]
    bullet = out["per_env_compiled_pybullet_ticks_per_s"]
    py_bullet = out["per_env_pybullet_ticks_per_s"]
    rows.append(f"| per-env PyBullet path, compiled tick (`gym.make`'s) | {1e6 / bullet:.1f} us a "
                f"tick | raw PyBullet plant tick {1e6 / raw:.1f} us ({raw / bullet:.2f}x); Python "
                f"objects {1e6 / py_bullet:.1f} us ({bullet / py_bullet:.1f}x) |")  # fmt: skip
    per = out["batched"][-1]["bytes_per_env"] / 2**20
    rows.append(f"| memory per env | {per:.2f} MiB | - |")
    rows.append(
        f"| `gym.make_vec`, N = 256, 10 ms agent step | "
        f"{out['vector_env_agent_steps_per_s_N256'] / 1e3:.0f}k agent steps/s | one "
        f"`gym.make` env, numpy plant: {out['single_env_agent_steps_per_s'] / 1e3:.1f}k |"
    )
    g = out.get("gym_layer")
    if g:
        rows.append(f"| `gym.make_vec`, N = 1024, 10 ms agent step | "
                    f"{g['vector_env_ticks_per_s_N1024'] / 1e6:.2f} M env-ticks/s | the bare "
                    f"engine, N = 1024: {g['bare_engine_ticks_per_s_N1024'] / 1e6:.2f} M "
                    f"({g['vector_over_bare']:.0%}; target >= 80 %) |")  # fmt: skip
        if "env_engine_per_agent_step_ticks_per_s_N1024" in g:
            step_rate = g["env_engine_per_agent_step_ticks_per_s_N1024"]
            one = g["env_engine_one_call_ticks_per_s_N1024"]
            rows.append(f"| where it goes: `make_vec`'s engine stepped by hand, one kernel call "
                        f"per agent step | {step_rate / 1e6:.2f} M env-ticks/s (the Gymnasium "
                        f"layer keeps {g['vector_env_ticks_per_s_N1024'] / step_rate:.0%}) | the "
                        f"same engine in one call {one / 1e6:.2f} M (a call per agent step "
                        f"keeps {step_rate / one:.0%}) |")  # fmt: skip
        rows.append(f"| one `gym.make` env, numpy plant, 10 ms agent step | "
                    f"{g['single_env_ticks_per_s'] / 1e3:.0f}k env-ticks/s | the compiled "
                    f"per-env tick {g['compiled_tick_ticks_per_s'] / 1e3:.0f}k "
                    f"({g['single_over_tick']:.0%}; target >= 60 %) |")  # fmt: skip
    ppo = out.get("ppo_N256")
    if ppo:
        rows.append(f"| SB3 PPO on `SB3VecEnv`, N = 256, {ppo['agent_steps'] / 1e3:.0f}k agent "
                    f"steps | {ppo['agent_steps_per_s'] / 1e3:.1f}k agent steps/s; the env "
                    f"{ppo['env_share']:.0%} of the wall time | - |")  # fmt: skip
    for row in out.get("two_agents") or ():
        rows.append(f"| two agents on the engine, N = {row['N']} | "
                    f"{row['engine_agent_steps_per_s'] / 1e3:.0f}k agent steps/s | "
                    f"`parallel_vector_env` {row['per_env_agent_steps_per_s'] / 1e3:.1f}k "
                    f"({row['ratio']:.0f}x) |")  # fmt: skip
    if "jit_cold_s" in out:
        rows.append(
            f"| JIT: first engine tick in a fresh interpreter | {out['jit_cold_s']:.1f} s "
            f"with an empty numba cache, {out['jit_warm_s']:.1f} s cached | - |"
        )
    return "\n".join(rows) + "\n"


def _render(out: dict) -> None:
    from .report import update_readme_section

    update_readme_section(PAGE, TABLE_MARKERS, table(out), "vector-table")


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer ticks, no PPO run")
    parser.add_argument("--no-jit", action="store_true", help="skip the cold/warm JIT figures")
    parser.add_argument(
        "--two-agents", action="store_true", help="only the two-agent row (figure 5)"
    )
    parser.add_argument(
        "--render-only", action="store_true",
        help="rewrite the Speed page's table from the shipped vector.json",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if args.render_only:
        out = json.loads((RESULTS / "vector.json").read_text())
        _render(out)
        return out
    quick = args.quick
    if args.two_agents:
        return {"two_agents": two_agents(quick=quick)}
    base_ticks = 2000 if quick else 5000
    out: dict = {"machine": f"{os.cpu_count()} cores", "scenario": "case1.1 predictive_pd",
                 "date": time.strftime("%Y-%m-%d")}  # fmt: skip
    out["per_env_numpy_ticks_per_s"] = per_env(base_ticks, "numpy")
    out["per_env_compiled_numpy_ticks_per_s"] = per_env(base_ticks, "numpy", compiled=True)
    out["per_env_pybullet_ticks_per_s"] = per_env(base_ticks, "pybullet")
    out["per_env_compiled_pybullet_ticks_per_s"] = per_env(base_ticks, "pybullet", compiled=True)
    out["raw_pybullet_plant_ticks_per_s"] = raw_pybullet(base_ticks)
    base = out["per_env_numpy_ticks_per_s"]
    raw = out["raw_pybullet_plant_ticks_per_s"]
    print(f"per-env path, Python objects, numpy plant: {base:12,.0f} env-ticks/s")
    print(f"per-env path, compiled tick, numpy plant:  "
          f"{out['per_env_compiled_numpy_ticks_per_s']:12,.0f} env-ticks/s")  # fmt: skip
    for name, key in (("Python objects", "per_env_pybullet_ticks_per_s"),
                      ("compiled tick", "per_env_compiled_pybullet_ticks_per_s")):  # fmt: skip
        rate = out[key]
        print(f"per-env path, {name}, PyBullet: {rate:10,.0f} env-ticks/s (closed-loop tick "
              f"{1e6 / rate:.1f} us, raw PyBullet plant tick {1e6 / raw:.1f} us: "
              f"{raw / rate:.2f}x)")  # fmt: skip
    ratio = raw / out["per_env_compiled_pybullet_ticks_per_s"]
    out["compiled_pybullet_over_raw_plant"] = ratio
    print(f"target: the compiled PyBullet tick <= 1.5x the raw plant tick: "
          f"{'met' if ratio <= 1.5 else 'NOT met'} ({ratio:.2f}x)")  # fmt: skip
    rows = []
    print(f"{'N':>6} {'env-ticks/s':>14} {'x per-env':>10} {'MiB/env':>8}")
    for n in SIZES:
        ticks = max(200, min(4000, 4_000_000 // n)) if not quick else max(100, 400_000 // n)
        rate, per = batched(n, ticks)
        rows.append({"N": n, "ticks": ticks, "env_ticks_per_s": rate, "bytes_per_env": per,
                     "speedup_vs_per_env": rate / base})  # fmt: skip
        print(f"{n:>6} {rate:>14,.0f} {rate / base:>9.0f}x {per / 2**20:>8.2f}")
    out["batched"] = rows
    out["vector_env_agent_steps_per_s_N256"] = vector_env(256, 20 if quick else 100)
    out["single_env_agent_steps_per_s"] = single_env(100 if quick else 500)
    print(f"gym.make_vec, N = 256, 10 ms agent step: "
          f"{out['vector_env_agent_steps_per_s_N256']:,.0f} agent steps/s (one gym.make env, "
          f"numpy plant: {out['single_env_agent_steps_per_s']:,.0f})")  # fmt: skip
    out["gym_layer"] = gym_layer(out, quick)
    if not quick:
        ppo = ppo_share(256, 3)
        out["ppo_N256"] = ppo
        print(f"SB3 PPO on the adapter, N = 256, {ppo['agent_steps']} steps: "
              f"{ppo['agent_steps_per_s']:,.0f} agent steps/s, env {ppo['env_share']:.0%} of "
              f"the wall time")  # fmt: skip
    out["two_agents"] = two_agents(quick=quick)
    if not args.no_jit:
        out["jit_cold_s"] = jit_seconds(cold=True)
        out["jit_warm_s"] = jit_seconds(cold=False)
        print(f"JIT: cold (empty cache) {out['jit_cold_s']:.1f} s, warm {out['jit_warm_s']:.2f} s")
    if not quick:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "vector.json").write_text(json.dumps(out, indent=2) + "\n")
        _render(out)
    return out


if __name__ == "__main__":
    main()
