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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis_common import pyplot, run_cli, write_csv
from ope_common import (
    CSV_COLUMNS,
    Episodes,
    EstimateSettings,
    check_settings,
    estimate,
    evaluation_log_probs,
    evaluation_policy,
    load_data,
    mean_return,
    weight_diagnostics,
)


@dataclass(kw_only=True)
class Args(EstimateSettings):
    data: str
    """the logged episodes, a .npz that scripts/ope_collect.py wrote"""
    truth: str | None = None
    """episodes of the evaluation policy itself (ope_collect.py, other seeds): their mean return is the truth"""
    out_dir: str | None = None
    """where ope_is.csv and ope_is.png go (default: beside the data)"""


def main(args: Args) -> list[dict]:
    start = time.time()
    check_settings(args)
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
