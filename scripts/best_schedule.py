"""The best valve schedule for the deterministic blow-out task, by exhaustive search.

The search covers every open/closed schedule of the 120 one-second steps with at most
``--max-switches`` valve switches, and finds the one with the highest (undiscounted)
return. It is a depth-first branch and bound over the schedule tree: at every step the
schedule either keeps the valve as it is or switches it, the FMU's state is saved at the
branch point and restored for the second branch (``FMUEnv.save_state``), and a branch is
cut when even the maximal reward for every remaining step could not beat the best
schedule found so far. Cutting only what provably cannot win keeps the search exact.

Its best return is the reference every learning result on ``BlowOut-v0`` is compared with.
On ``BlowOutStochastic-v0`` each of ``--seeds`` is the reset seed of one drawn plant, whose
parameters hold for the whole episode, so that each plant has a best schedule of its own
(``scripts/benchmarks/benchmark_blow_out_plants.py`` judges agents against them).

    python scripts/best_schedule.py --max-switches 4
    python scripts/best_schedule.py --env-id BlowOutStochastic-v0 --seeds 10000 10001 --max-switches 3
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass, field

import gymnasium as gym
import tyro

import envs  # noqa: F401
from analysis_common import open_intervals


@dataclass
class Args:
    env_id: str = "BlowOut-v0"
    """a deterministic environment with a Discrete(2) action space"""
    max_switches: int = 4
    """search every schedule with at most this many changes of the action"""
    seeds: list[int] = field(default_factory=lambda: [0])
    """the reset seed of each plant searched (a stochastic id draws its plant from it; a deterministic one has one plant)"""
    json_out: str | None = None
    """also write the results, one entry of `plants` per seed, to this JSON file"""


@dataclass
class Result:
    seed: int
    best_return: float
    schedule: list[int]
    schedules_covered: int
    steps_simulated: int
    seconds: float


def count_schedules(horizon: int, max_switches: int) -> int:
    """Schedules of ``horizon`` binary actions with at most ``max_switches`` changes,
    counting the change from the initial previous action (closed) at the first step."""
    # a schedule is its first action and the set of steps at which it switches
    total = 0
    for switches in range(max_switches + 1):
        for first in (0, 1):
            initial_switch = first  # opening at t = 0 is already a switch from closed
            if switches >= initial_switch:
                total += math.comb(horizon - 1, switches - initial_switch)
    return total


def best_continuation(
    env: envs.FMUEnv,
    t: int,
    horizon: int,
    previous: int,
    max_switches: int,
    gamma: float = 1.0,
    incumbent: tuple[float, list[int]] = (-math.inf, []),
) -> tuple[float, list[int], int]:
    """The best return of steps t, ..., horizon - 1 from the environment's present state (each step's reward
    discounted by gamma per step after t), with at most `max_switches` changes of the action from `previous`: the
    return, its actions and the steps simulated. A known (return, actions) `incumbent` cuts every branch that cannot
    beat it; the environment is left in some state of the search."""
    r_max = env.reward_range[1]
    best = {"return": incumbent[0], "schedule": list(incumbent[1])}
    steps = 0
    schedule: list[int] = []

    def explore(t: int, previous: int, switches: int, gained: float, weight: float) -> None:
        nonlocal steps
        if t == horizon:
            if gained > best["return"]:
                best["return"], best["schedule"] = gained, list(schedule)
            return
        left = horizon - t
        if gained + weight * r_max * (left if gamma == 1 else (1 - gamma**left) / (1 - gamma)) <= best["return"]:
            return  # even a perfect remainder cannot win
        options = [previous] + ([1 - previous] if switches < max_switches else [])
        snapshot = env.save_state() if len(options) > 1 else None
        for i, action in enumerate(options):
            if i > 0:
                env.restore_state(snapshot)
            _, reward, terminated, truncated, _ = env.step(action)
            steps += 1
            schedule.append(action)
            if terminated:  # a failure, or the end of a task that observes the time, ends this branch
                if gained + weight * reward > best["return"]:
                    best["return"], best["schedule"] = gained + weight * reward, list(schedule)
            else:
                explore(t + 1, action, switches + (action != previous), gained + weight * reward, weight * gamma)
            schedule.pop()

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 4 * horizon))
    explore(t, previous, 0, 0.0, 1.0)
    return best["return"], best["schedule"], steps


def search(env: envs.FMUEnv, horizon: int, max_switches: int, seed: int = 0, incumbent: Result | None = None) -> Result:
    """The best schedule with at most `max_switches` switches on the plant of `seed`. A known schedule
    (`incumbent`, e.g. the best with fewer switches) cuts every branch that cannot beat it from the start."""
    env.reset(seed=seed)
    start = time.perf_counter()
    known = (incumbent.best_return, incumbent.schedule) if incumbent is not None else (-math.inf, [])
    best_return, schedule, steps = best_continuation(env, 0, horizon, 0, max_switches, incumbent=known)
    return Result(seed, best_return, schedule, count_schedules(horizon, max_switches), steps, time.perf_counter() - start)


def deepening_search(env: envs.FMUEnv, horizon: int, max_switches: int, seed: int) -> Result:
    """`search` with 0, 1, ... `max_switches` switches in turn, each seeded with the best before it: the search
    grows about 15-fold with each switch, so the smaller ones cost little and their best cuts the larger ones'
    branches early (3 switches on the plant of seed 10,009: 275,000 steps against 434,000; with 2 it about breaks
    even). Steps and seconds add up over the searches."""
    result = None
    steps = seconds = 0.0
    for switches in range(max_switches + 1):
        result = search(env, horizon, switches, seed, incumbent=result)
        steps, seconds = steps + result.steps_simulated, seconds + result.seconds
    return Result(seed, result.best_return, result.schedule, result.schedules_covered, int(steps), seconds)


def main(args: Args) -> list[Result]:
    env = gym.make(args.env_id)
    horizon = env.spec.max_episode_steps
    if not isinstance(env.action_space, gym.spaces.Discrete) or env.action_space.n != 2:
        raise SystemExit(f"{args.env_id}: the search needs a Discrete(2) action space")
    if args.max_switches < 0:
        raise SystemExit("--max-switches must be 0 or more")
    if not args.seeds:
        raise SystemExit("--seeds needs at least one seed")
    results = []
    for seed in args.seeds:
        result = deepening_search(env.unwrapped, horizon, args.max_switches, seed)
        results.append(result)
        plant = f" (plant of seed {seed})" if len(args.seeds) > 1 else ""
        print(
            f"{args.env_id}{plant}: best return {result.best_return:.4f} over all "
            f"{result.schedules_covered:,} schedules with <= {args.max_switches} switches "
            f"({result.steps_simulated:,} steps simulated, {result.seconds:.1f} s)"
        )
        print("valve open during [s): " + ", ".join(f"[{a}, {b})" for a, b in open_intervals(result.schedule)), flush=True)
    env.close()
    if args.json_out:
        plants = [{**result.__dict__, "open_intervals": open_intervals(result.schedule)} for result in results]
        with open(args.json_out, "w") as f:
            json.dump({"env_id": args.env_id, "max_switches": args.max_switches, "plants": plants}, f, indent=1)
    return results


if __name__ == "__main__":
    main(tyro.cli(Args))
