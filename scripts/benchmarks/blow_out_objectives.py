"""Which blow-out policy each learning objective prefers, against the 120 s return the agents are judged by.

The blow-out's episodes end after 120 s, and its best schedule (BENCHMARKS.md §1) blows once,
for the first 40 s, just deep enough that the level stays in the band to the end. An agent that
does not see the time and bootstraps through the time limit learns instead to hold the level for
ever; one that sees the time (``max_time=120``) learns the 120 s task, discounted by γ. This
script rolls out two-threshold policies on ``BlowOut-v0`` (open the valve when the level reaches
``high``, close it when it falls to ``low``) for ``--horizon`` seconds past the time limit, and
gives for each objective the pair it ranks best and what that pair earns in the 120 s episode:

- ``120 s``: the undiscounted return of the episode (the judgement)
- ``hold, γ``: the discounted return of the whole rollout (what bootstrapping through the limit
  estimates)
- ``120 s, γ``: the discounted return of the first 120 s (what a time-aware agent estimates)

The single blows closing at each of ``--close-times`` show how narrow the optimum is: a second
early and the level leaves the band's top before the end, a second or two late and it falls below
the bottom. With ``--models``, each saved model's greedy episode on ``BlowOut-v0`` too: its open intervals
and the return's terms beside the best schedule's, which show where its points go. With
``--action-values`` as well, for a model that observes the time (``max_time=120``): at every
``--action-values``-th second along the best schedule, the expected returns the model learnt for
closing and for opening the valve beside the true ones, each the return of that action and the best
rest of the episode with at most two more switches (discounted by the model's γ; exact for a valve
that stays closed to the end).

    python scripts/benchmarks/blow_out_objectives.py --gammas 0.99 0.995 1.0
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import greedy_actions, load_saved_model, make_env, open_intervals, run_cli
from best_schedule import best_continuation

EPISODE_STEPS = 120
BEST_SCHEDULE_CLOSES = 40  # s, BENCHMARKS.md §1


@dataclass
class Args:
    gammas: tuple[float, ...] = (0.99, 0.995, 0.998, 1.0)
    """the discount factors whose objectives are compared"""
    horizon: int = 1000
    """seconds each threshold policy is rolled out for (the hold objective's horizon; 0.99^1000 is 4e-5)"""
    lows: tuple[float, float, float] = (0.14, 0.30, 0.01)
    """the closing levels tried (m): start, stop, step"""
    highs: tuple[float, float, float] = (0.30, 0.395, 0.005)
    """the opening levels tried (m): start, stop, step"""
    close_times: tuple[int, int] = (36, 45)
    """the single blows compared: closing at each second of [start, stop)"""
    models: tuple[str, ...] = ()
    """saved blow-out models whose greedy episodes to take apart"""
    action_values: int = 0
    """every this many seconds along the best schedule, each time-observing model's learnt and true action values (0: none)"""


def rollout(env, steps: int, policy) -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """Rewards and levels (m, after each step) of `steps` steps of policy(t, level) from the reset, and the first
    120 s's reward terms."""
    obs, info = env.reset(seed=0)
    level, rewards, levels, terms = info["outputs"]["water_level"], [], [], {}
    for t in range(steps):
        _, reward, terminated, _, info = env.step(policy(t, level))
        level = info["outputs"]["water_level"]
        rewards.append(reward)
        levels.append(level)
        if t < EPISODE_STEPS:
            for name, value in info["reward_terms"].items():
                terms[name] = terms.get(name, 0.0) + value
        if terminated:  # an FMU failure
            break
    return np.array(rewards), np.array(levels), terms


def action_values(model, saved: dict, every: int) -> None:
    """The model's learnt expected returns of closing and opening along the best schedule, beside the true ones."""
    if saved["args"].get("env_kwargs", {}).get("max_time") != EPISODE_STEPS or saved["args"].get("action_repeat", 1) != 1:
        raise SystemExit(
            f"error: --action-values needs a model trained with --env-kwargs max_time {EPISODE_STEPS} and one decision a "
            "second: one that does not see the time learns the return of holding the level for ever, not of the episode"
        )
    gamma = saved["args"]["gamma"]
    env = make_env("BlowOut-v0", saved).unwrapped
    obs, info = env.reset(seed=0)
    print("  t (s)   level (m)   learnt close  true close   learnt open  true open   learnt gap  true gap")
    for t in range(EPISODE_STEPS):
        action = int(t < BEST_SCHEDULE_CLOSES)
        if t % every == 0 or BEST_SCHEDULE_CLOSES - 3 <= t <= BEST_SCHEDULE_CLOSES:
            with torch.no_grad():
                learnt = model.q_values(torch.as_tensor(obs[None], dtype=torch.float32))[0].numpy()
            snapshot, true = env.save_state(), []
            for a in (0, 1):
                env.restore_state(snapshot)
                _, reward, terminated, _, _ = env.step(a)
                rest = 0.0 if terminated else best_continuation(env, t + 1, EPISODE_STEPS, a, 2, gamma)[0]
                true.append(reward + gamma * rest)
            env.restore_state(snapshot)
            level = info["outputs"]["water_level"]
            print(
                f"{t:7d}{level:12.4f}{learnt[0]:15.2f}{true[0]:12.2f}{learnt[1]:14.2f}{true[1]:11.2f}"
                f"{learnt[1] - learnt[0]:+13.2f}{true[1] - true[0]:+10.2f}"
            )
        obs, _, _, _, info = env.step(action)
    env.close()


def threshold_policy(low: float, high: float):
    valve = {"open": 0}

    def act(t: int, level: float) -> int:
        if level <= low:
            valve["open"] = 0
        elif level >= high:
            valve["open"] = 1
        return valve["open"]

    return act


def main(args: Args) -> dict:
    if args.horizon < EPISODE_STEPS or not args.gammas or not all(0 < g <= 1 for g in args.gammas):
        raise SystemExit(f"error: --horizon must be at least {EPISODE_STEPS} and each of --gammas in (0, 1]")
    env = gym.make("BlowOut-v0").unwrapped  # no time limit: the rollouts go on past 120 s
    discounts = {gamma: gamma ** np.arange(args.horizon) for gamma in args.gammas}
    rows = []
    for low in np.arange(*args.lows):
        for high in np.arange(*args.highs):
            if high <= low:
                continue
            rewards, _, _ = rollout(env, args.horizon, threshold_policy(low, high))
            if len(rewards) < args.horizon:
                continue
            row = {"low": low, "high": high, "120 s": rewards[:EPISODE_STEPS].sum()}
            for gamma, weights in discounts.items():
                row[f"hold, γ {gamma:g}"] = float(rewards @ weights)
                row[f"120 s, γ {gamma:g}"] = float(rewards[:EPISODE_STEPS] @ weights[:EPISODE_STEPS])
            rows.append(row)
    print(f"{len(rows)} threshold policies, {args.horizon} s each")
    print(f"{'objective':<16}{'close at (m)':>14}{'open at (m)':>13}{'its 120 s return':>18}")
    best = {}
    for objective in [key for key in rows[0] if key not in ("low", "high")]:
        row = max(rows, key=lambda r: r[objective])
        best[objective] = row
        print(f"{objective:<16}{row['low']:14.3f}{row['high']:13.3f}{row['120 s']:18.2f}")

    best_rewards, _, best_terms = rollout(env, EPISODE_STEPS, lambda t, level: int(t < BEST_SCHEDULE_CLOSES))
    print(f"\nthe best schedule: open [0, {BEST_SCHEDULE_CLOSES}), {best_rewards.sum():.2f}: ", end="")
    print(", ".join(f"{name} {value:.2f}" for name, value in best_terms.items()))
    band = env.level_min * env.w_max, env.level_max * env.w_max
    print(f"\nsingle blows (the band: [{band[0]:.3f}, {band[1]:.3f}] m)")
    for closes in range(*args.close_times):
        rewards, levels, _ = rollout(env, EPISODE_STEPS, lambda t, level: int(t < closes))
        print(f"open [0, {closes}): {rewards.sum():.2f}, lowest level {levels.min():.4f} m, at 120 s {levels[-1]:.4f} m")
    env.close()
    for path in args.models:
        model, saved = load_saved_model(path)
        model_env = make_env("BlowOut-v0", saved)
        obs, _ = model_env.reset(seed=0)
        actions, terms, total, done = [], {}, 0.0, False
        while not done:
            action = int(greedy_actions(model, obs[None])[0])
            obs, reward, terminated, truncated, info = model_env.step(action)
            actions.append(action)
            total += reward
            for name, value in info["reward_terms"].items():
                terms[name] = terms.get(name, 0.0) + value
            done = terminated or truncated
        model_env.close()
        seconds = saved["args"].get("action_repeat", 1) * model_env.unwrapped.step_size  # per decision
        opened = ", ".join(f"[{a * seconds:g}, {b * seconds:g})" for a, b in open_intervals(actions))
        print(f"{path}: open {opened}, {total:.2f}: ", end="")
        print(", ".join(f"{name} {value:.2f} ({value - best_terms[name]:+.2f})" for name, value in terms.items()))
        if args.action_values:
            action_values(model, saved, args.action_values)
    return best


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
