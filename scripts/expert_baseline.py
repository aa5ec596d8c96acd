"""The manual expert start-up sequence as a policy on ``PumpStartUp-v0``: the baseline
every learnt policy is compared with (the thesis's manual control took about 83 s).

The expert (``envs.pump_start_up.ExpertPolicy``) acts through the environment's own
action space and sees only its observation (the 19 states of Table 6.1), like an agent.
Its rules:

1. open the air valve at the start; close it for good once ``--air-budget`` of air is
   blown in (36 g: about 30 s), enough to keep the runner blown out until synchronization
2. turn the speed switch on once the level switch max closes (runner blown out, ~10 s)
   and leave it on; the converter ramps the unit to 1500 rpm, which synchronizes (~41 s)
3. once synchronized and the runner re-watered by the vent (the level switch max open
   again for ``--rewater-wait`` seconds), open the ball valve (10 s stroke)
4. once the ball valve is fully open, open the guide vanes step by step while the flow is
   more than ``--flow-margin`` below the target (close them while it is that much above)
5. hold until the flow has been at the target for 15 s: done (~82 s)

It prints the return and its terms, the time to done, trips and air used, and writes the
trajectory (the 19 observed outputs, the commands, the reward and its terms after every
step) to ``--csv``: the rotational speed in rpm as in Table 6.1, everything else in SI.

    python scripts/expert_baseline.py                      # one episode, writes the CSV
    python scripts/expert_baseline.py --env-id PumpStartUpStochastic-v0 --episodes 20
    python scripts/expert_baseline.py --benchmark          # median microseconds per env.step
"""

from __future__ import annotations

import csv
import math
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import tyro

import envs  # noqa: F401
from envs.pump_start_up import ACTION_INPUTS, OBSERVATIONS, ExpertPolicy

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


@dataclass
class Args:
    env_id: str = "PumpStartUp-v0"
    """environment (PumpStartUp-v0 or PumpStartUpStochastic-v0)"""
    seed: int = 0
    """seed of the first episode's reset (episode i uses seed + i)"""
    episodes: int = 1
    """episodes to run; the summary gives each one and, for several, their mean"""
    csv: str | None = "expert_trajectory.csv"
    """write the first episode's trajectory here (None: no CSV)"""
    air_budget: float = ExpertPolicy.air_budget
    """kg of air after which the expert closes the air valve"""
    rewater_wait: float = ExpertPolicy.rewater_wait
    """s the level switch max must stay open after synchronization before the ball valve opens"""
    flow_margin: float = ExpertPolicy.flow_margin
    """m3/s below (above) the target at which the expert opens (closes) the guide vanes"""
    benchmark: bool = False
    """instead of reporting, time env.step over --benchmark-episodes expert episodes"""
    benchmark_episodes: int = 50
    """episodes timed by --benchmark (the median over all steps is reported)"""


@dataclass
class Episode:
    episode_return: float
    terms: dict[str, float]
    steps: int
    time: float
    done: bool
    trip: str | None  # "max_pressure", "level_switch_min" or None
    truncated: bool
    air_used: float  # kg
    final: dict[str, float]  # the last step's observed outputs (SI, by our names)
    rows: list[dict[str, float]]


def run_episode(env: gym.Env, policy: ExpertPolicy, seed: int | None = None, record: bool = True) -> Episode:
    task = env.unwrapped
    obs, info = env.reset(seed=seed)
    policy.reset()
    total, terms, rows = 0.0, {}, []
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        action = policy(obs)
        obs, reward, terminated, truncated, info = env.step(action)
        steps += 1
        total += reward
        for k, v in info.get("reward_terms", {}).items():
            terms[k] = terms.get(k, 0.0) + v
        if record and "outputs" in info:
            out = task.task_outputs(info["outputs"])
            row = {name: out[name] for name in OBSERVATIONS}
            row["rotational_speed"] *= RPM_PER_RAD_S
            commands = env.unwrapped.action_values(action)  # the FMU inputs of this step
            row.update({name: float(v) for name, v in zip(ACTION_INPUTS, commands)})
            row["reward"] = reward
            row.update({f"reward_{k}": v for k, v in info["reward_terms"].items()})
            rows.append(row)
    out = task.task_outputs(info.get("outputs", {}))
    trip = (
        "max_pressure"
        if out.get("max_pressure", 0) >= 0.5
        else "level_switch_min"
        if out.get("level_switch_min", 0) >= 0.5
        else None
    )
    return Episode(
        total,
        terms,
        steps,
        out.get("simulation_time", math.nan),
        out.get("episode_done", 0) >= 0.5,
        trip,
        truncated,
        out.get("air_mass_total", math.nan),
        out,
        rows,
    )


def write_csv(path: str | Path, rows: list[dict[str, float]]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def describe(e: Episode) -> str:
    end = "done" if e.done else f"TRIP ({e.trip})" if e.trip else "timeout" if e.truncated else "ended"
    f = e.final
    lines = [
        f"return {e.episode_return:.2f}   end: {end} at t = {e.time:.1f} s ({e.steps} steps)",
        f"time to done: {e.time:.1f} s" if e.done else "time to done: not done",
        f"trips: {e.trip or 'none'}   air used: {1000 * e.air_used:.1f} g",
        f"final: {f.get('rotational_speed', math.nan) * RPM_PER_RAD_S:.0f} rpm, "
        f"Q = {f.get('flow_rate', math.nan):.4f} m3/s, H = {f.get('head', math.nan):.2f} m, "
        f"torque = {f.get('torque', math.nan):.1f} N m, "
        f"guide vanes {1000 * f.get('guide_vane_opening', math.nan):.1f} mm",
        "terms: " + ", ".join(f"{k} {v:.3f}" for k, v in e.terms.items()),
    ]
    return "\n".join(lines)


def benchmark(env: gym.Env, policy: ExpertPolicy, episodes: int) -> float:
    """Median microseconds of one env.step over the steps of expert episodes."""
    step_us = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        policy.reset()
        done = False
        while not done:
            action = policy(obs)
            t0 = time.perf_counter_ns()
            obs, _, terminated, truncated, _ = env.step(action)
            step_us.append((time.perf_counter_ns() - t0) / 1000)
            done = terminated or truncated
    return statistics.median(step_us)


def main(args: Args) -> list[Episode]:
    env = gym.make(args.env_id)
    policy = ExpertPolicy(env.unwrapped, args.air_budget, args.rewater_wait, args.flow_margin)
    if args.benchmark:
        us = benchmark(env, policy, args.benchmark_episodes)
        print(
            f"{args.env_id}: median {us:.1f} us per env.step "
            f"(expert episodes, {args.benchmark_episodes} of them, policy not timed)"
        )
        env.close()
        return []
    results = []
    for i in range(args.episodes):
        e = run_episode(env, policy, seed=args.seed + i, record=(i == 0 and args.csv is not None))
        results.append(e)
        print(f"--- {args.env_id}, episode {i} (seed {args.seed + i})")
        print(describe(e))
        if i == 0 and args.csv:
            write_csv(args.csv, e.rows)
            print(f"trajectory: {args.csv}")
    if len(results) > 1:
        returns = [e.episode_return for e in results]
        done = [e.time for e in results if e.done]
        print(
            f"=== {len(results)} episodes: mean return {np.mean(returns):.2f} "
            f"(min {min(returns):.2f}, max {max(returns):.2f}); done {len(done)}, trips "
            f"{sum(e.trip is not None for e in results)}; mean time to done "
            f"{np.mean(done) if done else math.nan:.1f} s; mean air "
            f"{1000 * np.mean([e.air_used for e in results]):.1f} g"
        )
    env.close()
    return results


if __name__ == "__main__":
    main(tyro.cli(Args))
