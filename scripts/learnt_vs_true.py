"""The learnt return distribution beside the true one: the Monte-Carlo distribution of the
discounted return of the same greedy policy from the same initial state.

The thesis could not make this check (the support of its Fig. 7.5 did not match the true
returns). Here:

- the true distribution: ``--episodes`` greedy episodes (argmax of ``model.q_values``) on
  the stochastic variant of the model's environment (``BlowOutStochastic-v0`` for a
  ``BlowOut-v0`` model, or ``--env-id``), reset with the seeds seed, seed + 1, ..., each
  return discounted with the run's gamma, ``sum_t gamma^t r_t``, all episodes weighted
  equally (an episode that an FMU error cut short is left out, and counted)
- the learnt distribution: the model's ``return_distribution`` at the initial observation
  the episodes share, for the greedy action (C51/OS-C51: atoms with their probabilities;
  QR-DQN/IQN: quantiles with equal weights; FQF: quantiles with their fraction widths)

"The same initial state" on a stochastic plant: the initial observation is fixed, not the
plant. ``BlowOutStochastic-v0`` draws the initial water level with the plant parameters
(leakage, valve conductance, vessel pressure, submergence) at every reset; the script
fixes the level (``--level``, a fraction of w_max; default the training start, the FMU's
default ``w_start``: the full runner) for every episode, so every episode starts from the
one observation (level, no air blown in, valve closed) the learnt distribution is read
at, and the spread of the true returns comes from the plant parameters alone: the
policy is deterministic. The script checks that the initial observations agree and says
what was fixed and what was drawn.

How long an episode runs: the agents treat the time limit as a truncation, not an end, and
bootstrap through it, so what they learn is the discounted return of running on. The
Monte-Carlo episodes therefore run past the time limit by default, for ``--steps`` =
the first N with gamma^N <= 1e-3 (13,813 steps at gamma 0.9995), so that the rest of the
return is bounded by 1e-3 max|r| / (1 - gamma), which is printed; ``--steps 120`` gives
the training episode's returns instead. On a plant that ends by itself, such as
``BlowOutNoisy-v0`` with ``--env-kwargs max_time 120`` (the time observed and the end terminal),
every episode stops at its end and the truth is the return of the seconds left, which is
what such an agent learns. The episodes run side by side, one batched forward pass per step
for all of them.

It prints the 1-Wasserstein distance between the two (``scipy.stats.wasserstein_distance``
with the weights above) and that distance relative to the range (max - min) of the true
returns, with the mean and standard deviation of each.

``--state-after T`` compares at the state the greedy policy reaches T seconds into the
episode instead (the start state alone can be fitted by luck): every episode is reset with
the same seed and follows the policy for T seconds, so that all reach the same state, and
from there each draws its own disturbances (seed, seed + 1, ...); the true return is
discounted from T on. This is the truth on a Markov plant such as ``BlowOutNoisy-v0``; on a
plant with hidden parameters drawn at reset, every episode keeps the first one's.

``--mixture`` leaves every episode's plant and start drawn (nothing fixed) and compares the
mixture of the learnt distributions at the episodes' own start observations, in equal
shares, with their returns: the check for a model that observes the plant it was drawn
(``--env-kwargs observe_parameters True`` on ``BlowOutStochastic-v0``), where each start
observation names one plant.

How finely the check can see: two Monte-Carlo estimates of one truth are themselves some W1
apart, so the script also prints the W1 between the true returns of the first and the second
half of the episodes. A learnt distribution nearer the truth than that cannot be told from
it with these episodes; take more (``--episodes``) to resolve a smaller W1.

``--json PATH`` writes the numbers: ``w1``, ``w1_over_range``, ``range``,
``w1_between_halves`` and ``w1_between_halves_over_range``, and ``true`` and ``learnt`` each
with ``mean``, ``std`` and ``quantiles`` (5, 25, 50, 75 and 95 %); the two ratios are
``null`` where every true return is the same.

Writes ``learnt_vs_true.png``, ``learnt_vs_true.csv`` (``source`` true/learnt, ``index``
episode or atom, ``seed``, ``value`` the discounted return, ``weight``,
``undiscounted_return``) and ``learnt_vs_true_summary.csv`` (one row of the numbers
printed) beside the model, or in ``--out-dir``.

    python scripts/learnt_vs_true.py --model runs/BlowOut-v0__qrdqn__1__1700000000/qrdqn.pt --episodes 200
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from analysis_common import (
    check_fits,
    fmu_env,
    fmu_parameter_default,
    greedy_actions,
    label,
    load_saved_model,
    make_env,
    mean_and_variance,
    out_dir,
    pyplot,
    return_distributions,
    run_cli,
    wasserstein_1,
    weighted_quantiles,
    write_csv,
)

SUMMARY_COLUMNS = [
    "env_id",
    "initial_observation",
    "fixed",
    "drawn",
    "action",
    "gamma",
    "episodes",
    "left_out",
    "w1",
    "return_range",
    "w1_relative",
    "mean_true",
    "std_true",
    "mean_learnt",
    "std_learnt",
]


@dataclass
class Args:
    model: str
    """a model file written by --save-model of one of the algos/ scripts (runs/{run_name}/{exp_name}.pt)"""
    algo_script: str | None = None
    """the script that trained the model (default: algos/{exp_name}.py by the exp_name saved with it)"""
    env_id: str | None = None
    """the stochastic environment of the true returns (default: the model's environment's Stochastic variant)"""
    level: float | None = None
    """the initial water level, a fraction of w_max, fixed for every episode (default: the FMU's w_start, a full runner)"""
    parameter: str = "w_start"
    """the FMU parameter that sets the initial level (in metres)"""
    episodes: int = 100
    """the number of seeded greedy episodes of the Monte-Carlo distribution"""
    steps: int | None = None
    """the steps of each episode (default: until gamma^t <= 1e-3, since the agents bootstrap through the time limit)"""
    seed: int = 0
    """the seed of the first episode's reset"""
    gamma: float | None = None
    """the discount of the returns (default: the run's gamma, the one the distribution was learnt with)"""
    out_dir: str | None = None
    """where the figure and CSV files go (default: beside the model)"""
    state_after: float | None = None
    """compare at the state the greedy policy reaches after this many seconds (default: the start state)"""
    json: str | None = None
    """also write the numbers to this JSON file"""
    mixture: bool = False
    """every episode draws its own plant and start (nothing fixed): compare the mixture of the learnt distributions
    at the episodes' start observations with their Monte-Carlo returns (for a model that observes the plant)"""


def stochastic_variant(env_id: str) -> str:
    """The registered ``{name}Stochastic-v{version}`` of an environment id; a stochastic or noisy id is its own."""
    name, _, version = env_id.rpartition("-v")
    if name.endswith(("Stochastic", "Noisy")):
        return env_id
    variant = f"{name}Stochastic-v{version}"
    if not name or variant not in gym.registry:
        raise SystemExit(
            f"error: {env_id} has no registered stochastic variant {variant}; "
            "name the environment of the true returns with --env-id"
        )
    return variant


def monte_carlo_steps(gamma: float, env: gym.Env) -> int:
    """The first N with gamma^N <= 1e-3, or the time limit for gamma 1."""
    if gamma < 1:
        return int(np.ceil(np.log(1e-3) / np.log(gamma)))
    if env.spec is None or env.spec.max_episode_steps is None:
        raise SystemExit("error: gamma is 1 and the environment has no time limit: set --steps")
    return env.spec.max_episode_steps


def main(args: Args) -> dict:
    plt = pyplot()
    if args.episodes < 2:
        raise SystemExit("error: --episodes must be at least 2 for a distribution")
    if args.steps is not None and args.steps < 1:
        raise SystemExit("error: --steps must be at least 1")
    if args.state_after is not None and args.state_after <= 0:
        raise SystemExit(f"error: --state-after ({args.state_after}) must be a positive number of seconds")
    if args.mixture and (args.level is not None or args.state_after is not None):
        raise SystemExit("error: --mixture draws every episode's start: it takes neither --level nor --state-after")
    model, saved = load_saved_model(args.model, args.algo_script)
    run_args = saved["args"]
    env_id = args.env_id or stochastic_variant(run_args["env_id"])
    gamma = run_args["gamma"] if args.gamma is None else args.gamma
    env = make_env(env_id, saved)
    check_fits(env, saved, env_id)
    inner = fmu_env(env, env_id)
    if args.mixture:
        level_si = None
    elif args.level is None:
        level_si = fmu_parameter_default(inner, args.parameter)
    elif hasattr(inner, "w_max"):
        fmu_parameter_default(inner, args.parameter)  # says so if the FMU has no such parameter
        level_si = args.level * inner.w_max
    else:
        raise SystemExit(f"error: {env_id} has no w_max to scale --level by; leave --level out")
    fixed = {} if args.mixture else {args.parameter: level_si}
    drawn = sorted(name for name, value in inner.parameters.items() if callable(value) and name not in fixed)
    noise = sorted(name for name, value in getattr(inner, "disturbances", {}).items() if callable(value))
    decision_seconds = inner.step_size * run_args.get("action_repeat", 1)
    before = 0 if args.state_after is None else int(round(args.state_after / decision_seconds))

    steps = args.steps or monte_carlo_steps(gamma, env)
    env.close()
    episode_envs = [make_env(env_id, saved, max_episode_steps=before + steps) for _ in range(args.episodes)]
    observations, prefix = [], []  # prefix: the greedy actions of the first --state-after seconds
    for i, episode_env in enumerate(episode_envs):
        # every episode runs the same first T s (same seed, same actions), then draws its own noise
        obs, _ = episode_env.reset(seed=args.seed + (0 if before else i), options={"parameters": fixed})
        for t in range(before):
            if i == 0:
                prefix.append(int(greedy_actions(model, obs[None])[0]))
            obs, _, terminated, truncated, _ = episode_env.step(prefix[t])
            if terminated or truncated:
                raise SystemExit(f"error: the greedy episode ended before --state-after {args.state_after} s")
        if before:
            episode_env.unwrapped.np_random = np.random.default_rng(args.seed + i)
        if observations and not args.mixture and not np.allclose(obs, observations[0], atol=1e-6):
            raise SystemExit(
                f"error: episode {i} starts from {obs}, not {observations[0]}: the reset of {env_id} "
                "draws more of the initial observation than --parameter fixes"
                + (" (or the policy's first steps differ)" if before else "")
            )
        observations.append(np.asarray(obs, dtype=np.float32))
    start_obs, observations = observations[0], np.stack(observations)
    start_observations = observations.copy()
    rewards = np.zeros((args.episodes, steps))
    running, failed = np.ones(args.episodes, dtype=bool), np.zeros(args.episodes, dtype=bool)
    terminal = np.zeros(args.episodes, dtype=bool)  # ended in a terminal state, not cut by the step count
    for t in range(steps):
        # all running episodes in one forward pass: the policy is deterministic, so batching changes nothing
        actions = greedy_actions(model, observations[running])
        for i, action in zip(np.flatnonzero(running), actions):
            obs, rewards[i, t], terminated, truncated, info = episode_envs[i].step(int(action))
            observations[i] = obs
            if terminated or truncated:
                running[i], failed[i], terminal[i] = False, "fmu_error" in info, terminated
                if failed[i]:
                    print(
                        f"warning: episode {i} (seed {args.seed + i}) was cut short by an FMU error and is left "
                        f"out: {info['fmu_error']}"
                    )
        if not running.any():
            break
    for episode_env in episode_envs:
        episode_env.close()
    left_out = int(failed.sum())
    if args.episodes - left_out < 2:
        raise SystemExit(f"error: only {args.episodes - left_out} of {args.episodes} episodes ended without an FMU error")
    kept = ~failed
    # e.g. a plant with a terminal max_time: no return is left after the episodes
    ended_by_themselves = bool(terminal[kept].all())
    returns = rewards[kept] @ gamma ** np.arange(steps)
    undiscounted = rewards[kept].sum(1)
    seeds = list(args.seed + np.flatnonzero(kept))
    declared = getattr(inner, "reward_range", None)
    if declared is not None and np.all(np.isfinite(declared)):
        reward_bound, bound_source = float(np.abs(declared).max()), "declared"
    else:
        reward_bound, bound_source = float(np.abs(rewards[kept]).max()), "seen"
    tail = gamma**steps * reward_bound / (1 - gamma) if gamma < 1 else float("inf")
    # two Monte-Carlo estimates of the same truth differ by about this much: the resolution of the check
    half = len(returns) // 2
    w1_halves = wasserstein_1(returns[:half], None, returns[half : 2 * half], None)

    if args.mixture:  # each kept episode's learnt distribution at its own start, in equal shares
        starts = start_observations[kept]
        per_start, per_start_weights = return_distributions(model, starts)
        chosen = greedy_actions(model, starts)
        rows_of = np.arange(len(starts))
        values = per_start[rows_of, chosen].ravel()
        weights = (per_start_weights[rows_of, chosen] / per_start_weights[rows_of, chosen].sum(1, keepdims=True)).ravel()
        weights = weights / len(starts)
        action = "greedy at each start"
    else:
        values, weights = return_distributions(model, start_obs[None])
        action = int(greedy_actions(model, start_obs[None])[0])
        values, weights = values[0, action], weights[0, action]
    mean_learnt, var_learnt = mean_and_variance(values, weights)
    w1 = wasserstein_1(values, weights, returns, None)
    spread = float(returns.max() - returns.min())
    relative = w1 / spread if spread > 0 else float("nan")
    summary = dict(
        zip(
            SUMMARY_COLUMNS,
            [
                env_id,
                f"mixture over {int(kept.sum())} drawn starts" if args.mixture else " ".join(f"{x:.6g}" for x in start_obs),
                " ".join(f"{k}={v:g}" for k, v in fixed.items()),
                " ".join(drawn),
                action,
                gamma,
                len(returns),
                left_out,
                w1,
                spread,
                relative,
                float(returns.mean()),
                float(returns.std()),
                float(mean_learnt),
                float(np.sqrt(var_learnt)),
            ],
        )
    )

    name = f"{label(run_args['exp_name'])} (seed {run_args['seed']}, trained on {run_args['env_id']})"
    print(f"{name}, greedy action {action} at the initial observation {summary['initial_observation']}")
    seeds_text = f"seeds {args.seed}..{args.seed + args.episodes - 1}"
    if before:
        where, reset_seeds = f"state after {before * decision_seconds:g} s of the greedy policy", f"seed {args.seed}"
    else:
        where, reset_seeds = "initial state", seeds_text
    if args.mixture:
        print(
            f"{len(returns)} episodes of {env_id}, each from its own plant and start ({seeds_text}): drawn anew at "
            f"every reset: {', '.join(drawn) or 'nothing'}; drawn at every step: {', '.join(noise) or 'nothing'}"
        )
    else:
        print(
            f"the same {where}: {summary['fixed']} fixed at every reset of {env_id}; drawn anew at every reset "
            f"({reset_seeds}): {', '.join(drawn) or 'nothing'}; drawn at every step ({seeds_text}"
            + (f" from {before * decision_seconds:g} s" if before else "")
            + f"): {', '.join(noise) or 'nothing'}"
        )
    if ended_by_themselves:
        length = f"episodes, each of which ended in a terminal state within {t + 1} steps"
    else:
        length = (
            f"episodes of {steps} steps; the return after them is at most {tail:.3g} in size, "
            f"with |r| <= {reward_bound:.3g} {bound_source}"
        )
    print(
        f"true (Monte Carlo, {len(returns)} {length}; gamma {gamma:g}): mean {returns.mean():.4f}, "
        f"std {returns.std():.4f}, range [{returns.min():.4f}, {returns.max():.4f}]"
    )
    print(f"learnt ({len(values)} atoms): mean {mean_learnt:.4f}, std {np.sqrt(var_learnt):.4f}")
    print(
        f"W1(learnt, true) = {w1:.6g}; relative to the range of the true returns ({spread:.6g}): "
        + (f"{relative:.4g}" if spread > 0 else "n/a (the true returns are all equal)")
    )
    print(
        f"the resolution of this check: the true returns of the first and the second {half} episodes are "
        f"W1 = {w1_halves:.6g} apart" + (f" ({w1_halves / spread:.4g} of the range)" if spread > 0 else "")
    )

    fig, (ax_hist, ax_cdf) = plt.subplots(1, 2, figsize=(12, 4.5))
    edges = np.histogram_bin_edges(np.concatenate([returns, values]), bins=40)
    ax_hist.hist(
        returns, bins=edges, weights=np.full(len(returns), 1 / len(returns)), alpha=0.6, label=f"true, {len(returns)} episodes"
    )
    ax_hist.hist(values, bins=edges, weights=weights / weights.sum(), alpha=0.6, label=f"learnt, {len(values)} atoms")
    ax_hist.set_ylabel("probability")
    for source, v, w in (("true", returns, np.full(len(returns), 1 / len(returns))), ("learnt", values, weights)):
        order = np.argsort(v)
        ax_cdf.step(v[order], np.cumsum(w[order]) / w.sum(), where="post", label=source)
    ax_cdf.set_ylabel("cumulative probability")
    for ax in (ax_hist, ax_cdf):
        ax.set_xlabel(f"discounted return (gamma {gamma:g})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    relative_text = f"{relative:.3g} of the true range" if spread > 0 else "true returns all equal"
    fig.suptitle(
        f"{name} on {env_id}, action {action}, {summary['fixed']}: W1 = {w1:.4g} ({relative_text})", fontsize="medium"
    )
    fig.tight_layout()
    folder = out_dir(args.out_dir, args.model)
    png = folder / "learnt_vs_true.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)
    rows = [("true", i, s, g, 1 / len(returns), u) for i, (s, g, u) in enumerate(zip(seeds, returns, undiscounted))]
    rows += [("learnt", k, "", v, w, "") for k, (v, w) in enumerate(zip(values, weights))]
    csv_path = write_csv(
        folder / "learnt_vs_true.csv", ["source", "index", "seed", "value", "weight", "undiscounted_return"], rows
    )
    summary_path = write_csv(folder / "learnt_vs_true_summary.csv", SUMMARY_COLUMNS, [summary.values()])
    print(f"wrote {png}, {csv_path} and {summary_path}")
    if args.json:
        levels = [0.05, 0.25, 0.5, 0.75, 0.95]
        numbers = {
            "w1": w1,
            # null where every true return is the same (no range to divide by): JSON has no NaN
            "w1_over_range": relative if spread > 0 else None,
            "range": spread,
            "w1_between_halves": w1_halves,
            "w1_between_halves_over_range": w1_halves / spread if spread > 0 else None,
            "state_after": before * decision_seconds,
            "true": {
                "mean": float(returns.mean()),
                "std": float(returns.std()),
                "quantiles": dict(zip(map(str, levels), np.quantile(returns, levels).tolist())),
            },
            "learnt": {
                "mean": float(mean_learnt),
                "std": float(np.sqrt(var_learnt)),
                "quantiles": dict(zip(map(str, levels), weighted_quantiles(values, weights, levels))),
            },
        }
        Path(args.json).write_text(json.dumps(numbers, indent=2, allow_nan=False))
        print(f"wrote {args.json}")
    return summary


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
