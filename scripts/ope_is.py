"""How good is an evaluation policy, from episodes another policy logged: importance sampling
estimates and lower confidence bounds on its expected return.

    python scripts/ope_is.py --data runs/ope/BlowOut-v0__threshold_0.6_eps0.1__0.npz \\
        --eval.kind threshold --eval.epsilon 0.05 --truth runs/ope/BlowOut-v0__threshold_0.6_eps0.05__1000000.npz

Each logged episode i is reweighted by rho_i = prod_t pi_e(a_t|o_t) / pi_b(a_t|o_t), computed in
log space from the behaviour's logged log-probabilities and the evaluation policy's over the
logged observations. Point estimates: IS (ordinary importance sampling, the thesis's §5.1),
WIS (self-normalised), PDIS (per-decision: each reward weighted by the ratio up to its step),
WPDIS, and with ``--dr-values`` (Q^ and V^ that ``scripts/ope_fle.py`` wrote) the doubly robust DR
and WDR and the direct estimate DM. IS, PDIS and DR are unbiased when pi_b gives every action
pi_e can take a positive probability; the weighted ones are biased by O(1/n) but have far less
variance.

Lower bounds at 1 - delta on J(pi_e) (``--bounds``):
- ``ch``: Thomas, Theocharous and Ghavamzadeh's (AAAI 2015) concentration inequality (the
  thesis's Theorem 4), on IS's X_i = rho_i (G_i - G_min)/(G_max - G_min) and on PDIS's
  X_i = sum_t gamma^t rho_{0:t} (r_t - r_min)/(G_max - G_min). The threshold c is chosen on a
  held-out ``--hcope-split`` of the episodes and the bound computed on the rest, so it holds
  with probability at least 1 - delta whatever the weights' tails;
- ``t`` and ``bca``: a Student-t bound and a BCa bootstrap bound on the same X, approximate:
  heavy-tailed weights make them hold less often than 1 - delta.
The bounds on a return (G_min, G_max) come from the environment's ``return_range``, else its
``reward_range`` times the horizon; ``--return-min``/``--return-max`` override them.

Writes ``ope_is.csv`` (one row per estimator) and ``ope_is.png`` (the log10 weights, and the
estimates and bounds against the truth).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np

from analysis_common import pyplot, run_cli, write_csv
from ope_common import (
    Episodes,
    Policy,
    PolicySpec,
    bca_lower_bound,
    ch_confidence,
    ch_lower_bound,
    discounts,
    episode_returns,
    episodes,
    epsilon_mixture,
    load_data,
    point_estimates,
    return_bounds,
    returns,
    t_lower_bound,
    weight_diagnostics,
)

CSV_COLUMNS = [
    "estimator",
    "estimate",
    "se",
    "lower_bound_ch",
    "lower_bound_t",
    "lower_bound_bca",
    "delta",
    "ess",
    "max_weight",
    "n",
    "truth",
    "truth_se",
    "clip",
]


@dataclass
class Args:
    data: str
    """the logged episodes, a .npz that scripts/ope_collect.py wrote"""
    eval: PolicySpec = field(default_factory=PolicySpec)
    """the policy to evaluate"""
    gamma: float = 1.0
    """the discount of the estimated return (1: the plain episode return)"""
    delta: float = 0.05
    """the bounds hold with probability at least 1 - delta"""
    bounds: tuple[Literal["ch", "t", "bca"], ...] = ("ch", "t", "bca")
    """which lower bounds: ch (exact), t and bca (approximate)"""
    hcope_split: float = 0.05
    """the share of the episodes (at least 2) held out to choose the concentration bound's threshold c"""
    return_min: float | None = None
    """the lowest return an episode can have (default: from the environment's return or reward range)"""
    return_max: float | None = None
    """the highest return an episode can have (default: likewise)"""
    clip: float | None = None
    """truncate every weight at this value (truncated IS: lower variance, biased; the CSV says so)"""
    dr_values: str | None = None
    """Q^ and V^ of the logged steps (fle_values.npz of scripts/ope_fle.py) for DR, WDR and DM"""
    truth: str | None = None
    """episodes of the evaluation policy itself (ope_collect.py, other seeds): their mean return is the truth"""
    threshold_return: float | None = None
    """also print the confidence with which the ch bound says J(pi_e) >= this return"""
    seed: int = 0
    """the seed of the held-out split and the bootstraps"""
    out_dir: str | None = None
    """where ope_is.csv and ope_is.png go (default: beside the data)"""


@dataclass
class Bounded:
    """One estimator's per-episode terms in [0, 1] units, whose mean is (J - G_min) / (G_max - G_min)."""

    name: str
    x: np.ndarray
    g_min: float
    g_max: float

    def in_return_units(self, normalised: float) -> float:
        return self.g_min + (self.g_max - self.g_min) * normalised


def concentration_terms(
    e: Episodes, gamma: float, g_range: tuple[float, float], reward_range: tuple[float, float] | None
) -> list[Bounded]:
    """IS's X = rho (G - G_min)/(G_max - G_min) and, given per-step reward bounds, PDIS's
    X = sum_t gamma^t rho_{0:t} (r_t - r_min)/(G_max - G_min), with G_min = r_min sum_t gamma^t."""
    low, high = g_range
    log_w = np.cumsum(e.log_ratios, axis=1)
    terms = [Bounded("IS", np.exp(log_w[:, -1]) * (returns(e, gamma) - low) / (high - low), low, high)]
    if reward_range is not None:
        discount = discounts(e.rewards.shape[1], gamma)
        r_min = reward_range[0]
        g_min, g_max = r_min * discount.sum(), reward_range[1] * discount.sum()
        # past an episode's end r = 0 and rho stays: r - r_min >= 0 there too, and E X stays exact
        x = (np.exp(log_w) * (e.rewards - r_min)) @ discount / (g_max - g_min)
        terms.append(Bounded("PDIS", x, g_min, g_max))
    return terms


def check_args(args: Args) -> None:
    if args.clip is not None and args.clip <= 0:
        raise SystemExit(f"error: --clip must be > 0, not {args.clip}")
    if not 0 < args.hcope_split < 1:
        raise SystemExit(f"error: --hcope-split must lie in (0, 1), not {args.hcope_split}")
    if not 0 < args.gamma <= 1:
        raise SystemExit(f"error: --gamma must lie in (0, 1], not {args.gamma}")
    if not 0 < args.delta < 1:
        raise SystemExit(f"error: --delta must lie in (0, 1), not {args.delta}")


def evaluation_policy(spec: PolicySpec, meta: dict, obs_shape: tuple) -> Policy:
    """The policy to evaluate, made for the data's environment, which it must fit."""
    env = gym.make(meta["env_id"], **meta.get("env_kwargs", {}))
    policy = Policy(spec, meta["env_id"], env, "--eval")
    if policy.stateful and not (meta["policy"]["kind"] == "expert" and meta["policy"]["epsilon"] < 1):
        raise SystemExit(
            "error: --eval.kind expert acts on its whole history, which the log holds only where the "
            "expert itself logged the data (with epsilon < 1)"
        )
    if obs_shape != env.observation_space.shape:
        raise SystemExit(
            f"error: the data's observations have shape {obs_shape}, {meta['env_id']}'s {env.observation_space.shape}"
        )
    env.close()
    return policy


def mean_return(data: dict[str, np.ndarray], gamma: float) -> tuple[float, float]:
    """The mean discounted return of logged episodes and its standard error."""
    values = episode_returns(data, gamma)
    return float(values.mean()), float(values.std(ddof=1) / math.sqrt(len(values)))


def evaluation_log_probs(policy: Policy, data: dict[str, np.ndarray]) -> np.ndarray:
    """log pi_e(.|o) [N, A] of the logged steps. The expert's choice depends on its history, not
    the observation; in data it logged itself, its choice is each step's most likely action."""
    if policy.stateful:
        return epsilon_mixture(data["behaviour_probs"].argmax(1), policy.n_actions, policy.spec.epsilon)
    return policy.log_probs(data["obs"])


def estimate(
    data: dict[str, np.ndarray],
    meta: dict,
    eval_log_probs: np.ndarray,
    args: Args,
    truth: tuple[float, float] = (math.nan, math.nan),
) -> tuple[list[dict], Episodes]:
    """One row per estimator (the CSV's columns) and the episodes' matrices, given log pi_e [N, A]
    of the logged steps (`evaluation_log_probs`)."""
    # importance sampling sees only what the behaviour could do: where the evaluation policy may take an
    # action the behaviour could not, every estimator here is biased, by an amount the log cannot tell
    uncovered = int(((eval_log_probs > -np.inf) & (data["behaviour_probs"] <= 0)).any(1).sum())
    if uncovered:
        raise SystemExit(
            f"error: at {uncovered} of the {len(data['action'])} logged steps the evaluation policy "
            f"({args.eval.describe()}) may take an action that the behaviour ({meta['policy']['kind']}) could not "
            "(probability 0): no importance-sampling estimate or bound from this log is valid; log with a "
            "behaviour that can take every action the evaluation policy can (e.g. --policy.epsilon > 0)"
        )
    e = episodes(data, eval_log_probs[np.arange(len(data["action"])), data["action"]], meta.get("max_episode_steps"))
    if args.clip is not None:
        # truncate each episode's cumulative weight, step by step, at the clip
        e.log_ratios = np.diff(np.minimum(np.cumsum(e.log_ratios, axis=1), math.log(args.clip)), axis=1, prepend=0.0)
    g_range, reward_range = return_bounds(meta, e.rewards.shape[1], args.gamma, args.return_min, args.return_max)
    g = returns(e, args.gamma)
    if g.min() < g_range[0] - 1e-9 or g.max() > g_range[1] + 1e-9:
        raise SystemExit(
            f"error: logged returns lie in [{g.min():.3f}, {g.max():.3f}], outside the bounds "
            f"[{g_range[0]:.3f}, {g_range[1]:.3f}]: give --return-min/--return-max that hold"
        )
    dr_q = dr_v = None
    if args.dr_values:
        with np.load(args.dr_values) as values:
            if "q" not in values or "v" not in values or len(values["q"]) != len(data["action"]):
                raise SystemExit(f"error: {args.dr_values} holds no q and v for the {len(data['action'])} logged steps")
            take = np.where(e.mask, e.rows, 0)
            dr_q, dr_v = values["q"][take], values["v"][take]
    estimates = point_estimates(e, args.gamma, dr_q, dr_v, seed=args.seed)
    diagnostics = weight_diagnostics(e)
    rng = np.random.default_rng(args.seed)
    bounds: dict[str, dict[str, float]] = {}
    for terms in concentration_terms(e, args.gamma, g_range, reward_range):
        found = {}
        if "ch" in args.bounds:
            hc = ch_lower_bound(terms.x, args.delta, args.hcope_split, rng)
            found["ch"] = terms.in_return_units(max(hc.lower, 0.0))
            if args.threshold_return is not None:
                threshold = (args.threshold_return - terms.g_min) / (terms.g_max - terms.g_min)
                confidence = ch_confidence(hc.post, hc.c, threshold)
                print(f"{terms.name}-CH: J(pi_e) >= {args.threshold_return:g} with confidence {confidence:.4f}")
        if "t" in args.bounds:
            found["t"] = terms.in_return_units(t_lower_bound(terms.x, args.delta))
        if "bca" in args.bounds:
            found["bca"] = terms.in_return_units(bca_lower_bound(terms.x, args.delta, args.seed))
        bounds[terms.name] = found
    rows = []
    for name, (value, se) in estimates.items():
        found = bounds.get(name, {})
        rows.append(
            {
                "estimator": name,
                "estimate": value,
                "se": se,
                "lower_bound_ch": found.get("ch", math.nan),
                "lower_bound_t": found.get("t", math.nan),
                "lower_bound_bca": found.get("bca", math.nan),
                "delta": args.delta,
                "ess": diagnostics["ess"],
                "max_weight": diagnostics["max_weight"],
                "n": e.n,
                "truth": truth[0],
                "truth_se": truth[1],
                "clip": "" if args.clip is None else f"{args.clip:g} (truncated: biased)",
            }
        )
    return rows, e


def main(args: Args) -> list[dict]:
    start = time.time()
    check_args(args)
    data, meta = load_data(args.data)
    policy = evaluation_policy(args.eval, meta, data["obs"].shape[1:])
    truth = mean_return(load_data(args.truth)[0], args.gamma) if args.truth else (math.nan, math.nan)
    eval_log_probs = evaluation_log_probs(policy, data)
    rows, e = estimate(data, meta, eval_log_probs, args, truth)
    folder = Path(args.out_dir) if args.out_dir else Path(args.data).resolve().parent
    folder.mkdir(parents=True, exist_ok=True)
    write_csv(folder / "ope_is.csv", CSV_COLUMNS, ([row[c] for c in CSV_COLUMNS] for row in rows))
    diagnostics = weight_diagnostics(e)
    agreement = float((eval_log_probs.argmax(1) == data["behaviour_probs"].argmax(1)).mean())
    print(
        f"{meta['env_id']}: {e.n} episodes of {meta['policy']['kind']}, evaluating {args.eval.describe()}; "
        f"ESS {diagnostics['ess']:.1f}, max weight {diagnostics['max_weight']:.3g}, top 1 % hold "
        f"{100 * diagnostics['top1_share']:.1f} % of the weight, most likely actions agree on {100 * agreement:.1f} % "
        f"of the steps, {policy.near_ties(data['obs'])} near ties"
    )
    for row in rows:
        bound_text = ", ".join(
            f"{k} LB {row[f'lower_bound_{k}']:.3f}" for k in args.bounds if not math.isnan(row[f"lower_bound_{k}"])
        )
        print(
            f"  {row['estimator']:5s} {row['estimate']:10.3f} ± {row['se']:.3f}" + (f"   ({bound_text})" if bound_text else "")
        )
    if args.truth:
        print(f"  truth {truth[0]:10.3f} ± {truth[1]:.3f} ({args.truth})")
    plot(folder / "ope_is.png", e, rows, truth[0], args)
    print(f"wrote {folder / 'ope_is.csv'} and {folder / 'ope_is.png'} in {time.time() - start:.1f} s")
    return rows


def plot(path: Path, e: Episodes, rows: list[dict], truth: float, args: Args) -> None:
    plt = pyplot()
    figure, (weights_axis, estimates_axis) = plt.subplots(1, 2, figsize=(11, 4))
    log10_w = np.cumsum(e.log_ratios, axis=1)[:, -1] / math.log(10)
    weights_axis.hist(log10_w, bins=40, color="tab:blue")
    weights_axis.set_xlabel("log10 importance weight of an episode")
    weights_axis.set_ylabel("episodes")
    weights_axis.set_title(f"ESS {weight_diagnostics(e)['ess']:.1f} of {e.n}")
    for i, row in enumerate(rows):
        estimates_axis.errorbar(
            i, row["estimate"], yerr=row["se"] if math.isfinite(row["se"]) else None, fmt="o", color="black", capsize=3
        )
        for kind, marker, color in (("ch", "v", "tab:blue"), ("t", "^", "tab:orange"), ("bca", "s", "tab:purple")):
            value = row[f"lower_bound_{kind}"]
            if math.isfinite(value):
                estimates_axis.scatter(
                    i, value, marker=marker, s=40, color=color, label=f"{kind} lower bound" if i == 0 else None
                )
    if math.isfinite(truth):
        estimates_axis.axhline(truth, color="tab:green", label="truth (on-policy Monte Carlo)")
    estimates_axis.set_xticks(range(len(rows)), [row["estimator"] for row in rows])
    estimates_axis.set_ylabel(f"return (gamma {args.gamma:g})")
    estimates_axis.set_title(f"{args.eval.describe()}, delta {args.delta:g}")
    estimates_axis.legend(fontsize=8)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
