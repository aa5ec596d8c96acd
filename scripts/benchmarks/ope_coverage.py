"""A benchmark of the off-policy estimators and bounds: many independent logged datasets against
the Monte-Carlo truth, giving each estimator's bias and RMSE and each lower bound's coverage.

    python scripts/benchmarks/ope_coverage.py --env-id BlowOut-v0 --behaviour.kind threshold --behaviour.epsilon 0.1 \\
        --eval.kind threshold --eval.epsilon 0.05 --trials 100 --episodes-per-trial 200

The truth is ``--truth-episodes`` on-policy episodes of the evaluation policy from seed 1,000,000;
trial k logs ``--episodes-per-trial`` behaviour episodes from seed 10,000,000 + k n, so no two
datasets share an episode. A bound at 1 - delta may fail (lie above the truth) in a share delta
of the trials at most; the coverage is given with its Clopper-Pearson 95 % interval, and the
failures are also counted against truth + 2 standard errors of the truth (the truth is itself
an estimate). Writes ``ope_coverage.csv`` (per trial and estimator), ``ope_coverage_summary.csv``
and ``ope_coverage.png``, and prints the table that BENCHMARKS.md §8 holds.
"""

from __future__ import annotations

import math
import multiprocessing
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import scipy.stats
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import pyplot, run_cli, write_csv
from ope_common import (
    CSV_COLUMNS,
    EstimateSettings,
    PolicySpec,
    check_settings,
    collect,
    estimate,
    evaluation_log_probs,
    evaluation_policy,
    load_data,
    mean_return,
    policy_metadata,
    resolve_env,
    save,
)

TRUTH_SEED = 1_000_000
TRIAL_SEED = 10_000_000
BOUNDS = ("ch", "t", "bca")
SUMMARY_COLUMNS = [
    "estimator",
    "trials",
    "mean_estimate",
    "truth",
    "truth_se",
    "bias",
    "bias_se",
    "bias_z",
    "rmse",
    "mean_ess",
] + [
    f"{column}_{bound}"
    for bound in BOUNDS
    for column in ("failures", "failures_vs_truth_plus_2se", "coverage", "coverage_low", "coverage_high", "mean_gap")
]


@dataclass
class Args:
    env_id: str | None = None
    """the environment (default: the evaluation policy's model's)"""
    behaviour: PolicySpec = field(default_factory=lambda: PolicySpec(kind="threshold", epsilon=0.1))
    """the policy that logs the data"""
    eval: PolicySpec = field(default_factory=lambda: PolicySpec(kind="threshold", epsilon=0.05))
    """the policy to evaluate"""
    trials: int = 100
    """independent logged datasets"""
    episodes_per_trial: int = 200
    """episodes in each dataset"""
    truth_episodes: int = 10000
    """on-policy episodes of the evaluation policy that give the truth"""
    gamma: float = 1.0
    """the discount of the estimated return"""
    delta: float = 0.05
    """the bounds hold with probability at least 1 - delta"""
    bounds: tuple[Literal["ch", "t", "bca"], ...] = BOUNDS
    """which lower bounds"""
    hcope_split: float = 0.05
    """the share of each dataset held out to choose the concentration bound's threshold"""
    jobs: int = 2
    """worker processes for the trials"""
    out_dir: str = "runs/ope_coverage"
    """where the CSV files, the figure and the truth's data go"""


def run_trial(job: tuple[int, Args, str]) -> list[dict]:
    trial, args, env_id = job
    torch.set_num_threads(1)
    arrays, meta = collect(
        env_id, args.behaviour, args.episodes_per_trial, TRIAL_SEED + trial * args.episodes_per_trial, log_outputs=False
    )
    settings = EstimateSettings(
        eval=args.eval,
        gamma=args.gamma,
        delta=args.delta,
        bounds=args.bounds,
        hcope_split=args.hcope_split,
        seed=trial,
    )
    policy = evaluation_policy(args.eval, meta, arrays["obs"].shape[1:])
    rows, _ = estimate(arrays, meta, evaluation_log_probs(policy, arrays), settings)
    return [dict(row, trial=trial) for row in rows]


def cached_truth(path: Path, env_id: str, args: Args) -> dict[str, np.ndarray]:
    """The truth's episodes, collected once per environment, evaluation policy and size: a
    second behaviour policy in the same --out-dir reuses them."""
    if path.is_file():
        arrays, meta = load_data(path)
        if (meta["env_id"], meta["policy"], len(arrays["episode_return"])) == (
            env_id,
            policy_metadata(args.eval),
            args.truth_episodes,
        ):
            return arrays
    arrays, meta = collect(env_id, args.eval, args.truth_episodes, TRUTH_SEED, log_outputs=False)
    save(path, arrays, meta)
    return arrays


def clopper_pearson(successes: int, n: int, level: float = 0.95) -> tuple[float, float]:
    alpha = 1 - level
    low = scipy.stats.beta.ppf(alpha / 2, successes, n - successes + 1) if successes > 0 else 0.0
    high = scipy.stats.beta.ppf(1 - alpha / 2, successes + 1, n - successes) if successes < n else 1.0
    return float(low), float(high)


def summarise(rows: list[dict], truth: float, truth_se: float, bounds: tuple[str, ...]) -> list[dict]:
    summary = []
    for name in dict.fromkeys(row["estimator"] for row in rows):
        mine = [row for row in rows if row["estimator"] == name]
        values = np.array([row["estimate"] for row in mine])
        entry = {
            "estimator": name,
            "trials": len(mine),
            "mean_estimate": values.mean(),
            "truth": truth,
            "truth_se": truth_se,
            "bias": values.mean() - truth,
            "bias_se": values.std(ddof=1) / math.sqrt(len(mine)),
            "rmse": math.sqrt(((values - truth) ** 2).mean()),
            "mean_ess": np.mean([row["ess"] for row in mine]),
        }
        # the bias in standard errors of itself, which has the truth's error in it too
        error = math.hypot(entry["bias_se"], truth_se)
        entry["bias_z"] = entry["bias"] / error if error > 0 else 0.0
        for bound in BOUNDS:
            lower = np.array([row[f"lower_bound_{bound}"] for row in mine])
            if bound not in bounds or np.isnan(lower).all():
                entry.update(
                    {
                        f"{c}_{bound}": math.nan
                        for c in (
                            "failures",
                            "failures_vs_truth_plus_2se",
                            "coverage",
                            "coverage_low",
                            "coverage_high",
                            "mean_gap",
                        )
                    }
                )
                continue
            failures = int((lower > truth).sum())
            low, high = clopper_pearson(len(mine) - failures, len(mine))
            entry.update(
                {
                    f"failures_{bound}": failures,
                    f"failures_vs_truth_plus_2se_{bound}": int((lower > truth + 2 * truth_se).sum()),
                    f"coverage_{bound}": 1 - failures / len(mine),
                    f"coverage_low_{bound}": low,
                    f"coverage_high_{bound}": high,
                    f"mean_gap_{bound}": float((truth - lower).mean()),
                }
            )
        summary.append(entry)
    return summary


def markdown_table(summary: list[dict], bounds: tuple[str, ...]) -> str:
    header = (
        "| estimator | mean ± SE over trials | bias / SE (with the truth's) | RMSE | "
        + " | ".join(f"{b} failures (vs J+2SE) / coverage [95 % CI] / gap" for b in bounds)
        + " |"
    )
    lines = [header, "|" + "---|" * (4 + len(bounds))]
    for s in summary:
        cells = [
            s["estimator"],
            f"{s['mean_estimate']:.2f} ± {s['bias_se']:.2f}",
            f"{s['bias_z']:+.1f}",
            f"{s['rmse']:.2f}",
        ]
        for b in bounds:
            if math.isnan(s[f"coverage_{b}"]):
                cells.append("")
            else:
                cells.append(
                    f"{s[f'failures_{b}']} ({s[f'failures_vs_truth_plus_2se_{b}']}) / {s[f'coverage_{b}']:.2f} "
                    f"[{s[f'coverage_low_{b}']:.2f}, {s[f'coverage_high_{b}']:.2f}] / {s[f'mean_gap_{b}']:.1f}"
                )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(args: Args) -> list[dict]:
    start = time.time()
    if args.trials < 2 or args.episodes_per_trial < 2 or args.truth_episodes < 2 or args.jobs < 1:
        raise SystemExit("error: --trials, --episodes-per-trial and --truth-episodes must be >= 2 and --jobs >= 1")
    check_settings(EstimateSettings(eval=args.eval, gamma=args.gamma, delta=args.delta, hcope_split=args.hcope_split))
    args.behaviour.check("--behaviour")
    env_id, _, _ = resolve_env(args.eval if args.eval.model else args.behaviour, args.env_id, None)
    folder = Path(args.out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    truth_arrays = cached_truth(folder / "truth.npz", env_id, args)
    truth, truth_se = mean_return(truth_arrays, args.gamma)
    print(
        f"truth: {args.eval.describe()} on {env_id}, {args.truth_episodes} episodes: {truth:.3f} ± {truth_se:.3f} "
        f"({time.time() - start:.0f} s)",
        flush=True,
    )
    jobs = [(k, args, env_id) for k in range(args.trials)]
    if args.jobs == 1:
        per_trial = [run_trial(job) for job in jobs]
    else:
        with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
            per_trial = pool.map(run_trial, jobs)
    rows = [row for trial_rows in per_trial for row in trial_rows]
    columns = ["trial", *CSV_COLUMNS]
    write_csv(folder / "ope_coverage.csv", columns, ([row[c] for c in columns] for row in rows))
    summary = summarise(rows, truth, truth_se, args.bounds)
    write_csv(folder / "ope_coverage_summary.csv", SUMMARY_COLUMNS, ([s[c] for c in SUMMARY_COLUMNS] for s in summary))
    plot(folder / "ope_coverage.png", rows, summary, truth, args)
    print(
        f"{env_id}: behaviour {args.behaviour.describe()}, evaluation {args.eval.describe()}, {args.trials} trials of "
        f"{args.episodes_per_trial} episodes, delta {args.delta:g}, truth {truth:.3f} ± {truth_se:.3f}"
    )
    print(markdown_table(summary, args.bounds))
    print(f"wrote {folder / 'ope_coverage_summary.csv'} and {folder / 'ope_coverage.png'} in {time.time() - start:.0f} s")
    return summary


def plot(path: Path, rows: list[dict], summary: list[dict], truth: float, args: Args) -> None:
    plt = pyplot()
    figure, (strips, bars) = plt.subplots(1, 2, figsize=(12, 4.5))
    labels, position = [], 0
    for s in summary:
        for bound in args.bounds:
            lower = np.array([r[f"lower_bound_{bound}"] for r in rows if r["estimator"] == s["estimator"]])
            if np.isnan(lower).all():
                continue
            jitter = np.random.default_rng(position).uniform(-0.2, 0.2, len(lower))
            strips.scatter(position + jitter, lower - truth, s=6, alpha=0.6)
            bars.bar(
                position,
                s[f"coverage_{bound}"],
                yerr=[
                    [s[f"coverage_{bound}"] - s[f"coverage_low_{bound}"]],
                    [s[f"coverage_high_{bound}"] - s[f"coverage_{bound}"]],
                ],
                capsize=3,
                color="tab:blue" if bound == "ch" else "tab:gray",
            )
            labels.append(f"{s['estimator']}-{bound}")
            position += 1
    strips.axhline(0, color="tab:green")
    strips.set_ylabel("lower bound - truth")
    strips.set_title(f"{args.trials} trials of {args.episodes_per_trial} episodes")
    bars.axhline(1 - args.delta, color="tab:red", linestyle="--", label=f"1 - delta = {1 - args.delta:g}")
    bars.set_ylim(0, 1.05)
    bars.set_ylabel("coverage (Clopper-Pearson 95 %)")
    bars.legend(loc="lower right")
    for axis in (strips, bars):
        axis.set_xticks(range(len(labels)), labels, rotation=45, fontsize=8)
    figure.suptitle(f"behaviour {args.behaviour.describe()}, evaluation {args.eval.describe()}")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
