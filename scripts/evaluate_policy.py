"""How good a policy is on the plant: greedy episodes of a saved model (or the manual
expert), with what a plant engineer asks of a start-up.

Runs a model saved by ``--save-model`` of any of the five ``algos/`` scripts greedily
(argmax of the expected return, each action held for the model's ``--action-repeat``
steps) on the environment it was trained on or ``--env-id``, or, with ``--expert``, the
manual expert sequence on a pump start-up id. Episode i is reset with seed ``--seed`` + i;
pick seeds that training never used (the scripts train from ``--seed`` 1 to 6 and
evaluate during training on seeds 1 to 15; their expert demonstrations use 1,000,001 on).

One line per episode and a summary. On the pump start-up: done (``episode_done``), trip
(level switch min or max pressure), time to done, air blown in. Elsewhere an episode is done
when it reaches a terminal state of its own without an FMU error; one cut off at the time
limit (a Gymnasium truncation, such as the blow-out's 120 steps: the task has no end of its
own) is not done but ``truncated``, and the summary counts those apart. On the blow-out the
summary adds the steps with the level in the band. ``--json PATH`` writes ``episodes``,
``done``, ``trips``, ``truncated``, ``time_mean``, ``time_p95`` (s, over the done episodes;
null if none), ``air_max`` (kg), ``return_mean``, ``return_p05`` and the per-episode lists
``returns``, ``times``, ``done_flags``, ``trip_flags``, ``truncated_flags`` (and ``air``, and on
the blow-out ``steps_in_band``).

    python scripts/evaluate_policy.py --expert --env-id PumpStartUp-v0
    python scripts/evaluate_policy.py --model models/pump_start_up_qrdqn.pt --env-id PumpStartUpStochastic-v0 --episodes 100
    python scripts/evaluate_policy.py --model runs/.../c51.pt --episodes 20 --json eval.json
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from analysis_common import check_fits, greedy_actions, load_saved_model, make_env, run_cli
from envs.blow_out import BlowOutEnv
from envs.pump_start_up import PumpStartUpEnv
from envs.specs import closest_matches


@dataclass
class PolicyArgs:
    """Which policy runs where: what `policy_and_env` reads (``scripts/tail_anatomy.py`` takes them too)."""

    model: str | None = None
    """a model file written by --save-model of one of the algos/ scripts"""
    expert: bool = False
    """run the manual expert sequence instead of a model (pump start-up ids only)"""
    algo_script: str | None = None
    """the script that trained the model (default: algos/{exp_name}.py by the exp_name saved with it)"""
    env_id: str | None = None
    """the environment (default: the model's; PumpStartUp-v0 for --expert)"""


@dataclass
class Args(PolicyArgs):
    episodes: int = 10
    """the number of episodes"""
    seed: int = 10_000
    """the seed of the first episode's reset; episode i uses seed + i"""
    json: str | None = None
    """write the summary and the per-episode lists to this JSON file"""
    quiet: bool = False
    """print only the summary"""


@dataclass
class Result:
    episode_return: float
    time: float  # s of simulation at the end
    done: bool
    trip: bool
    truncated: bool  # cut off at the time limit (a Gymnasium truncation, not an FMU error), neither done nor a trip
    air: float  # kg blown in (pump start-up), nan elsewhere
    steps_in_band: int  # blow-out: steps with the level in the band, else 0
    end: str


def pump_end(out: dict, info: dict) -> str:
    """How a pump start-up episode ended, read from its last task outputs: done, trip, timeout or ended."""
    if out["episode_done"] >= 0.5:
        return "done"
    if out["level_switch_min"] >= 0.5 or out["max_pressure"] >= 0.5:
        return "trip"
    return "timeout" if info.get("timeout") else "ended"


def run_episode(env: gym.Env, act, seed: int) -> Result:
    """One episode of `act` (observation -> action) from the reset with `seed`."""
    inner = env.unwrapped
    pump, blow_out = isinstance(inner, PumpStartUpEnv), isinstance(inner, BlowOutEnv)
    obs, info = env.reset(seed=seed)
    total, in_band, terminated, truncated = 0.0, 0, False, False
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(act(obs))
        total += float(reward)
        if blow_out and info.get("reward_terms", {}).get("water_level", 0.0) > 0:
            in_band += 1  # the level term is positive only inside the band
    error = "fmu_error" in info
    time = getattr(inner, "time", math.nan)
    if pump and not error:
        out = inner.task_outputs(info["outputs"])
        done = out["episode_done"] >= 0.5
        trip = out["level_switch_min"] >= 0.5 or out["max_pressure"] >= 0.5
        air = out["air_mass_total"]
        end = pump_end(out, info)
    else:  # the blow-out has no end of its own: its episodes run to the time limit, truncated, not done
        done, trip, air = (terminated and not error and not pump), False, math.nan
        end = f"FMU error: {info['fmu_error']}" if error else "terminated" if terminated else "truncated at the time limit"
    cut_off = bool(truncated and not error and not done and not trip)
    return Result(total, time, bool(done), bool(trip), cut_off, float(air), in_band, end)


def summarize(results: list[Result], blow_out: bool) -> dict:
    returns = [r.episode_return for r in results]
    done_times = [r.time for r in results if r.done]
    air = [r.air for r in results if not math.isnan(r.air)]
    summary = {
        "episodes": len(results),
        "done": sum(r.done for r in results),
        "trips": sum(r.trip for r in results),
        "truncated": sum(r.truncated for r in results),
        "time_mean": float(np.mean(done_times)) if done_times else None,
        "time_p95": float(np.percentile(done_times, 95)) if done_times else None,
        "air_max": max(air) if air else None,
        "return_mean": float(np.mean(returns)),
        "return_p05": float(np.percentile(returns, 5)),
        "returns": returns,
        "times": [r.time for r in results],
        "done_flags": [r.done for r in results],
        "trip_flags": [r.trip for r in results],
        "truncated_flags": [r.truncated for r in results],
        "air": [None if math.isnan(r.air) else r.air for r in results],
    }
    if blow_out:
        summary["steps_in_band"] = [r.steps_in_band for r in results]
    return summary


def describe(summary: dict, blow_out: bool) -> str:
    def seconds(x):
        return "-" if x is None else f"{x:.1f} s"

    line = (
        f"{summary['episodes']} episodes: done {summary['done']}, trips {summary['trips']}, "
        f"time to done mean {seconds(summary['time_mean'])} (p95 {seconds(summary['time_p95'])}), "
        f"truncated at the time limit {summary['truncated']}, return mean {summary['return_mean']:.2f} (p05 {summary['return_p05']:.2f})"
    )
    if summary["air_max"] is not None:
        line += f", air max {1000 * summary['air_max']:.1f} g"
    if blow_out:
        line += f", steps in the band mean {np.mean(summary['steps_in_band']):.1f}"
    return line


def policy_and_env(args: PolicyArgs):
    """The policy (observation -> action), its environment, and how to name it."""
    if args.expert == (args.model is not None):
        raise SystemExit("error: give either --model PATH or --expert")
    if args.expert:
        env_id = args.env_id or "PumpStartUp-v0"
        if env_id not in gym.registry:
            raise SystemExit(f"error: unknown environment id {env_id!r}{closest_matches(env_id, list(gym.registry))}")
        env = gym.make(env_id)
        if not hasattr(env.unwrapped, "expert_policy"):
            env.close()
            raise SystemExit(
                f"error: --expert needs an environment with an expert policy (the pump start-up ids); {env_id} has none"
            )
        expert = env.unwrapped.expert_policy()
        return expert, expert.reset, env, f"the expert on {env_id}"
    model, saved = load_saved_model(args.model, args.algo_script)
    env_id = args.env_id or saved["args"]["env_id"]
    env = make_env(env_id, saved)
    check_fits(env, saved, env_id)

    def act(obs):
        return int(greedy_actions(model, np.asarray(obs, dtype=np.float32)[None])[0])

    return act, lambda: None, env, f"{args.model} greedy on {env_id}"


def main(args: Args) -> dict:
    if args.episodes < 1:
        raise SystemExit("error: --episodes must be at least 1")
    if args.json is not None and not Path(args.json).resolve().parent.is_dir():
        raise SystemExit(f"error: --json {args.json!r}: its folder does not exist")
    act, reset_policy, env, name = policy_and_env(args)
    blow_out = isinstance(env.unwrapped, BlowOutEnv)
    print(name)
    results = []
    for i in range(args.episodes):
        reset_policy()
        r = run_episode(env, act, args.seed + i)
        results.append(r)
        if not args.quiet:
            air = "" if math.isnan(r.air) else f", air {1000 * r.air:.1f} g"
            band = f", {r.steps_in_band} steps in the band" if blow_out else ""
            print(
                f"episode {i} (seed {args.seed + i}): return {r.episode_return:.2f}, {r.end} at t = {r.time:.1f} s{air}{band}"
            )
    env.close()
    summary = summarize(results, blow_out)
    print(describe(summary, blow_out))
    if args.json is not None:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
        print(f"wrote {args.json}")
    return summary


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
