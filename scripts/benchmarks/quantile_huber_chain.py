"""How the quantile Huber loss's threshold kappa narrows a learnt return distribution, on a chain
whose true return distribution is known exactly.

The chain has ``--length`` decisions, each rewarded ``-cost + sigma * N(0, 1)``, and then ends in
a terminal state; its discounted return from the start is normal, with mean
``-cost * sum_t gamma^t`` and variance ``sigma^2 * sum_t gamma^(2t)``. Every state keeps a row of
``--n-quantiles`` quantiles (a table, no network), learnt with QR-DQN's own loss
(``quantile_huber_loss`` of ``algos/qrdqn.py``) from ``--n-step`` targets
``R + gamma^k theta(s_t+k)``, R the k rewards' discounted sum: at every iteration every state
draws ``--samples`` such targets, and Adam takes one step on all states at once, its learning
rate falling linearly to 0 over ``--iterations``. Each row starts at its state's true mean with no
spread, so that the spread at the end is what the backups built.

The defaults are the pump start-up's scale on ``PumpStartUpNoisy-v0`` (BENCHMARKS.md §5): about
100 decisions to the end, -0.7 a decision, gamma 0.998, 10-step returns, 50 quantiles, and a
true start-state std of 4.1 (the pump's 3.4-5.0), so that one target's ten rewards spread about
as far as kappa 1 (std 1.4).
Inside kappa the loss is quadratic and a quantile there moves like an expectile, which lies
nearer the mean; one backup narrows the distribution a little, and the next backup starts from
the narrowed one, so the shortfall adds up along the chain.

Prints, for each ``--kappas``, the learnt start distribution's mean and std, the width between
its 5 and 95 % quantiles over the truth's, and its 1-Wasserstein distance to the truth over the
truth's 5-95 % width.

    python scripts/benchmarks/quantile_huber_chain.py --kappas 1 0.3 0.1
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.stats
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import import_script, run_cli

QRDQN = Path(__file__).resolve().parents[2] / "algos" / "qrdqn.py"


@dataclass
class Args:
    kappas: list[float] = field(default_factory=lambda: [1.0, 0.3, 0.1])
    """the thresholds of the quantile Huber loss to learn the chain with, one table each"""
    length: int = 100
    """decisions from the start to the terminal state"""
    cost: float = 0.7
    """the mean reward of a decision is -cost"""
    sigma: float = 0.45
    """the standard deviation of a decision's reward (independent from decision to decision)"""
    gamma: float = 0.998
    """the discount factor"""
    n_step: int = 10
    """the steps of reward in one target before it bootstraps (fewer where the chain ends first)"""
    n_quantiles: int = 50
    """quantiles per state, at the midpoints (2i + 1) / 2N"""
    samples: int = 4
    """targets drawn for every state at every iteration"""
    iterations: int = 2000
    """Adam steps, each on every state at once"""
    learning_rate: float = 0.1
    """Adam's learning rate at the first step; it falls linearly to 0"""
    seed: int = 1
    """seed of the rewards drawn"""


def check(args: Args) -> None:
    errors = []
    if not args.kappas or min(args.kappas) <= 0:
        errors.append(f"--kappas ({args.kappas}) must be one or more positive numbers")
    for name in ("length", "n_step", "n_quantiles", "samples", "iterations"):
        if getattr(args, name) < 1:
            errors.append(f"--{name.replace('_', '-')} ({getattr(args, name)}) must be at least 1")
    if not 0 < args.gamma <= 1:
        errors.append(f"--gamma ({args.gamma}) must be in (0, 1]")
    if args.sigma <= 0 or args.learning_rate <= 0:
        errors.append(f"--sigma ({args.sigma}) and --learning-rate ({args.learning_rate}) must be positive")
    if errors:
        raise SystemExit("error: " + "; ".join(errors))


def learn_chain(args: Args, kappa: float) -> np.ndarray:
    """The start state's learnt quantiles after --iterations of n-step quantile TD with this kappa."""
    loss_of = import_script(QRDQN).quantile_huber_loss
    generator = torch.Generator().manual_seed(args.seed)
    # every row starts at its state's true mean with no spread: the spread at the end is what the backups build
    sums = torch.cumsum(args.gamma ** torch.arange(args.length, dtype=torch.float64), 0)  # k decisions: sums[k - 1]
    mean_to_go = torch.cat([-args.cost * sums.flip(0), torch.zeros(1, dtype=torch.float64)])  # state s: length - s left
    theta = mean_to_go[:, None].repeat(1, args.n_quantiles).requires_grad_()
    optimizer = torch.optim.Adam([theta], lr=args.learning_rate)
    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda i: 1 - i / args.iterations)
    states = torch.arange(args.length).repeat_interleave(args.samples)
    steps = torch.clamp(args.length - states, max=args.n_step)  # k: the chain's end cuts the last targets short
    discounts = args.gamma ** torch.arange(args.n_step + 1, dtype=torch.float64)
    reward_mean = -args.cost * torch.cumsum(discounts, 0)[steps - 1]
    reward_std = args.sigma * torch.sqrt(torch.cumsum(discounts**2, 0)[steps - 1])
    for _ in range(args.iterations):
        rewards = reward_mean + reward_std * torch.randn(len(states), generator=generator, dtype=torch.float64)
        with torch.no_grad():  # the terminal row stays 0: nothing is left to earn there
            target = rewards[:, None] + discounts[steps, None] * theta[states + steps]
        loss = loss_of(theta[states], target, kappa)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        schedule.step()
        with torch.no_grad():
            theta[args.length].zero_()
    return theta[0].detach().numpy()


def main(args: Args) -> list[dict]:
    check(args)
    discounts = args.gamma ** np.arange(args.length)
    true = scipy.stats.norm(-args.cost * discounts.sum(), args.sigma * np.sqrt((discounts**2).sum()))
    true_width = true.ppf(0.95) - true.ppf(0.05)
    levels = (np.arange(100_000) + 0.5) / 100_000  # W1 = the integral over u of |learnt⁻¹(u) - true⁻¹(u)|
    print(f"true start distribution: {true.mean():.2f} ± {true.std():.2f}, 5-95 % width {true_width:.2f}")
    print("kappa | learnt mean | learnt std | 5-95 % width / true | W1 / true 5-95 % width")
    rows = []
    for kappa in args.kappas:
        quantiles = np.sort(learn_chain(args, kappa))
        learnt_at = quantiles[np.minimum((levels * args.n_quantiles).astype(int), args.n_quantiles - 1)]
        w1 = float(np.abs(learnt_at - true.ppf(levels)).mean())
        width = np.quantile(learnt_at, 0.95) - np.quantile(learnt_at, 0.05)
        row = dict(kappa=kappa, mean=quantiles.mean(), std=quantiles.std(), width_ratio=width / true_width)
        row["w1_over_width"] = w1 / true_width
        print(f"{kappa:g} | {row['mean']:.2f} | {row['std']:.2f} | {row['width_ratio']:.2f} | {row['w1_over_width']:.3f}")
        rows.append(row)
    return rows


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
