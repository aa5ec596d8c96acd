"""Fitted Likelihood Estimation (FLE): the distribution of an evaluation policy's episode
return, estimated off-policy from the episodes of scripts/ope_collect.py:

    python scripts/ope_fle.py --data behaviour.npz --eval.kind threshold --eval.epsilon 0.05 --truth truth.npz

FLE (Wu, Uehara and Sun, 2023; the thesis's Section 5.3.1, finite horizon) learns, backwards
in time, a conditional density f_h(z | x, a) of the return from step h on. For h = H-1 ... 0
every transition (x, a, r, x') logged at step h gets targets z = r + gamma * y, where
a' ~ pi_e(o') and y ~ f_{h+1}(. | x', a'), and y = 0 where the episode ends; f_h is then
the maximum-likelihood fit to these targets. The return distribution of pi_e is f_0 averaged
over the logged initial states with a ~ pi_e. The behaviour policy's probabilities are not
needed, only that it took every action pi_e may take (coverage) and that the model class can
represent the Bellman targets (completeness); neither can be checked from the data, and the
method gives no confidence bound (--bootstrap refits on resampled episodes for a spread).

How this differs from the paper's Algorithm 6:

- the data are pooled by the step at which they were logged, instead of being split at random
  into H parts (the split only serves the proof);
- each transition gets several target samples (--samples-per-transition): the same maximum-
  likelihood problem, with less noise in the targets;
- f_h starts from the parameters of f_{h+1} (one network, trained on for every step), which
  makes the fit seconds instead of minutes, and each step's learning rate falls linearly to a
  tenth of --lr (with a constant rate, the estimated mean of a toy chain whose return has a
  std of 1.2 wandered by up to 0.03 with the seed);
- a discount gamma < 1 is allowed, and the rewards need not lie in [0, 1] (that range only
  matters for the paper's error bound).

The model (--model) is either a mixture density network, K Gaussians per action on each step's
standardised targets (gmm, the default), or a histogram over --bins bins spanning each step's
targets (categorical, whose binning error adds up over the steps). FLE's state x (--fle-state)
is the observation or all FMU outputs; on a plant whose parameters the observation does not
reveal, only the outputs make the returns Markov. pi_e always reads the observation.

Writes ope_fle.csv (the return samples of FLE and of the truth), ope_fle_summary.csv (mean,
std, 5 % quantile, CVaR at 10 %, and W1 and KS against the truth; with --bootstrap a row of
their standard deviations over the refits), ope_fle.png and
fle_values.npz (Q^_t(x_t, a_t) and V^_t(x_t) on every logged step, for the doubly robust
estimators of scripts/ope_is.py --dr-values).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import scipy.stats
import torch
from torch import nn

from analysis_common import out_dir, pyplot, run_cli, wasserstein_1, write_csv
from ope_common import STEP_KEYS, Policy, PolicySpec, episode_returns, load_data, sample_actions

SUMMARY_COLUMNS = ["source", "n", "mean", "std", "q05", "cvar_0.1", "w1", "w1_rel", "ks", "fit_seconds"]

#: the smallest spread a step's targets are standardised by, so that a Dirac stays fittable
MIN_TARGET_SCALE = 1e-3
LOG_SIGMA_RANGE = (-5.0, 3.0)
#: where the learning rate ends, as a share of --lr, at the end of each step's fit
LR_END_SHARE = 0.1


@dataclass
class Args:
    data: str
    """the logged episodes (an .npz of scripts/ope_collect.py)"""
    eval: PolicySpec = field(default_factory=lambda: PolicySpec(kind="greedy"))
    """the evaluation policy pi_e (it must read only the observation: not the expert)"""
    gamma: float = 1.0
    """the discount of the estimated return (1: the plain episode return)"""
    model: Literal["gmm", "categorical"] = "gmm"
    """the conditional density: a Gaussian mixture per action, or a histogram over --bins bins"""
    components: int = 8
    """gmm: the Gaussians per action"""
    bins: int = 101
    """categorical: the bins, spanning each step's targets and 1 % more on either side"""
    hidden: int = 64
    """the units of each of the network's two hidden layers"""
    epochs: int = 10
    """the passes over each step's targets"""
    samples_per_transition: int = 4
    """the target samples drawn for each logged transition"""
    batch_size: int = 256
    """the targets per Adam step"""
    lr: float = 1e-3
    """Adam's learning rate"""
    fle_state: Literal["obs", "outputs"] = "obs"
    """what the density is conditioned on: the observation, or all logged FMU outputs (needed where
    the observation hides the plant's parameters)"""
    samples: int = 20000
    """the return samples drawn from the fit, the same number from each logged initial state"""
    bootstrap: int = 0
    """refit on this many resamples of the episodes and report the spread of the statistics"""
    truth: str | None = None
    """an .npz of scripts/ope_collect.py run with pi_e itself: its returns are the truth to compare with"""
    seed: int = 0
    """seeds the network initialisation, the target and action draws and the bootstrap"""
    out_dir: str | None = None
    """where the CSV, PNG and npz files go (default: beside --data)"""
    tensorboard: bool = False
    """also log the negative log-likelihood of each step's fit (fle/nll) to TensorBoard in {out-dir}/tensorboard"""


# ---------------------------------------------------------------------------- densities


class GaussianMixture:
    """K Gaussians per action in the standardised units of each step's targets: the network gives
    per action K means, K log standard deviations and K weight logits."""

    def __init__(self, components: int):
        self.components = components
        self.scales: dict[int, tuple[float, float]] = {}  # step -> (mean, std) of its targets

    @property
    def outputs_per_action(self) -> int:
        return 3 * self.components

    def targets(self, h: int, z: np.ndarray) -> torch.Tensor:
        """Standardises step h's targets and remembers how."""
        mean, std = float(z.mean()), max(float(z.std()), MIN_TARGET_SCALE)
        self.scales[h] = (mean, std)
        return torch.as_tensor((z - mean) / std, dtype=torch.float32)

    def _parts(self, out: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        mu, log_sigma, logits = out.unflatten(-1, (3, self.components)).unbind(-2)
        return mu, log_sigma.clamp(*LOG_SIGMA_RANGE), logits

    def nll(self, out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        mu, log_sigma, logits = self._parts(out)
        log_normal = -0.5 * ((target[:, None] - mu) / log_sigma.exp()) ** 2 - log_sigma - 0.5 * math.log(2 * math.pi)
        return -torch.logsumexp(torch.log_softmax(logits, -1) + log_normal, -1)

    def sample(self, h: int, out: torch.Tensor, generator: torch.Generator) -> np.ndarray:
        mu, log_sigma, logits = self._parts(out)
        k = torch.multinomial(torch.softmax(logits, -1), 1, generator=generator)
        noise = torch.randn(len(out), 1, generator=generator)
        standardised = (mu.gather(-1, k) + log_sigma.exp().gather(-1, k) * noise)[:, 0]
        mean, std = self.scales[h]
        return mean + std * standardised.double().numpy()

    def mean(self, h: int, out: torch.Tensor) -> np.ndarray:
        mu, _, logits = self._parts(out)
        mean, std = self.scales[h]
        return mean + std * (torch.softmax(logits, -1) * mu).sum(-1).double().numpy()


class Histogram:
    """A histogram per action over bins spanning each step's targets (1 % wider on either side),
    uniform within each bin."""

    def __init__(self, bins: int):
        self.bins = bins
        self.edges: dict[int, tuple[float, float]] = {}  # step -> (lowest edge, bin width)

    @property
    def outputs_per_action(self) -> int:
        return self.bins

    def targets(self, h: int, z: np.ndarray) -> torch.Tensor:
        """The bin of each of step h's targets, on bins laid over them."""
        margin = max(0.01 * float(np.ptp(z)), MIN_TARGET_SCALE)
        low, width = float(z.min()) - margin, (float(np.ptp(z)) + 2 * margin) / self.bins
        self.edges[h] = (low, width)
        return torch.as_tensor(np.clip(((z - low) // width).astype(np.int64), 0, self.bins - 1))

    def nll(self, out: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
        return nn.functional.cross_entropy(out, target, reduction="none")

    def sample(self, h: int, out: torch.Tensor, generator: torch.Generator) -> np.ndarray:
        low, width = self.edges[h]
        b = torch.multinomial(torch.softmax(out, -1), 1, generator=generator)[:, 0]
        within = torch.rand(len(out), generator=generator)
        return low + width * (b.double() + within.double()).numpy()

    def mean(self, h: int, out: torch.Tensor) -> np.ndarray:
        low, width = self.edges[h]
        centres = low + width * (torch.arange(self.bins, dtype=torch.float64) + 0.5)
        return (torch.softmax(out.double(), -1) * centres).sum(-1).numpy()


# ---------------------------------------------------------------------------- the fit


@dataclass
class FleFit:
    samples: np.ndarray  #: return samples of the estimated distribution (equal weights)
    q: np.ndarray  #: Q^_t(x_t, a_t) on every logged step (the mean of f_t)
    v: np.ndarray  #: V^_t(x_t) = sum_a pi_e(a | o_t) Q^_t(x_t, a) on every logged step
    nll: np.ndarray  #: per step h, the mean negative log-likelihood of the last epoch (the model's units)
    seconds: float


def standardise(features: np.ndarray, next_features: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    """Both feature arrays shifted and scaled by the logged features' mean and std (constant ones by 1)."""
    mean, std = features.mean(0), features.std(0)
    std = np.where(std > 1e-8, std, 1.0)
    return (
        torch.as_tensor((features - mean) / std, dtype=torch.float32),
        torch.as_tensor((next_features - mean) / std, dtype=torch.float32),
    )


def maximise_likelihood(
    network: nn.Module,
    optimizer: torch.optim.Optimizer,
    density: GaussianMixture | Histogram,
    x: torch.Tensor,
    a: torch.Tensor,
    targets: torch.Tensor,
    epochs: int,
    batch_size: int,
    lr: float,
    generator: torch.Generator,
) -> float:
    """Adam on the mean negative log-likelihood of one step's targets, continuing from the network's
    parameters; the learning rate falls linearly to LR_END_SHARE of lr, so that the fit ends on an
    average over the noise of the sampled targets rather than on the last few batches. Returns the
    mean negative log-likelihood of the last epoch."""
    updates, update = epochs * math.ceil(len(x) / batch_size), 0
    for _ in range(epochs):
        total = 0.0
        for batch in torch.randperm(len(x), generator=generator).split(batch_size):
            optimizer.param_groups[0]["lr"] = lr * (1 - (1 - LR_END_SHARE) * update / updates)
            update += 1
            loss = density.nll(network(x[batch])[torch.arange(len(batch)), a[batch]], targets[batch]).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            total += loss.item() * len(batch)
    return total / len(x)


def fit(
    data: dict[str, np.ndarray],
    eval_log_probs: Callable[[np.ndarray], np.ndarray],
    *,
    gamma: float = 1.0,
    model: str = "gmm",
    components: int = 8,
    bins: int = 101,
    hidden: int = 64,
    epochs: int = 10,
    samples_per_transition: int = 4,
    batch_size: int = 256,
    lr: float = 1e-3,
    fle_state: str = "obs",
    samples: int = 20000,
    seed: int = 0,
    on_step_fitted: Callable[[int, float], None] | None = None,
) -> FleFit:
    """FLE on the flat step arrays of a logged-data file. ``eval_log_probs(obs)`` gives pi_e's
    [B, A] log-probabilities; ``on_step_fitted(h, nll)`` is told each step's fit as it ends."""
    start_time = time.perf_counter()
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed)
    rng = np.random.default_rng(seed)
    # fle_state names the logged arrays: obs / next_obs or outputs / next_outputs
    features, next_features = standardise(data[fle_state], data[f"next_{fle_state}"])
    n_actions = data["behaviour_probs"].shape[1]
    density = GaussianMixture(components) if model == "gmm" else Histogram(bins)
    network = nn.Sequential(
        nn.Linear(features.shape[1], hidden),
        nn.ReLU(),
        nn.Linear(hidden, hidden),
        nn.ReLU(),
        nn.Linear(hidden, n_actions * density.outputs_per_action),
        nn.Unflatten(1, (n_actions, density.outputs_per_action)),
    )
    optimizer = torch.optim.Adam(network.parameters(), lr=lr)
    eval_logp = eval_log_probs(data["obs"])
    next_eval_logp = eval_log_probs(data["next_obs"])
    step, action, reward = data["t"], data["action"], data["reward"]
    ends = data["terminated"] | data["truncated"]
    horizon = int(step.max()) + 1
    q, v, nll = np.zeros(len(step)), np.zeros(len(step)), np.zeros(horizon)

    for h in range(horizon - 1, -1, -1):
        rows = np.flatnonzero(step == h)
        copies = np.repeat(rows, samples_per_transition)
        # y ~ f_{h+1}(. | x', a') with a' ~ pi_e(o'); the network still holds f_{h+1} here
        future = np.zeros(len(copies))
        going_on = ~ends[copies] if h < horizon - 1 else np.zeros(len(copies), bool)
        if going_on.any():
            later = copies[going_on]
            next_action = sample_actions(next_eval_logp[later], rng.random(len(later)))
            with torch.no_grad():
                out = network(next_features[later])[torch.arange(len(later)), torch.as_tensor(next_action)]
                future[going_on] = density.sample(h + 1, out, generator)
        targets = density.targets(h, reward[copies] + gamma * future)
        nll[h] = maximise_likelihood(
            network,
            optimizer,
            density,
            features[copies],
            torch.as_tensor(action[copies]),
            targets,
            epochs,
            batch_size,
            lr,
            generator,
        )
        if on_step_fitted is not None:
            on_step_fitted(h, nll[h])
        with torch.no_grad():
            means = density.mean(h, network(features[rows]))  # [n_h, A]
        q[rows] = means[np.arange(len(rows)), action[rows]]
        v[rows] = (np.exp(eval_logp[rows]) * means).sum(1)

    # the network now holds f_0: draw from it at the logged initial states, a ~ pi_e
    initial = np.repeat(np.flatnonzero(step == 0), math.ceil(samples / max(1, int((step == 0).sum()))))
    first_action = sample_actions(eval_logp[initial], rng.random(len(initial)))
    with torch.no_grad():
        out = network(features[initial])[torch.arange(len(initial)), torch.as_tensor(first_action)]
        returns = density.sample(0, out, generator)
    return FleFit(returns, q, v, nll, time.perf_counter() - start_time)


# ---------------------------------------------------------------------------- the script


def check_args(args: Args) -> None:
    if args.eval.kind == "expert":
        raise SystemExit(
            "error: --eval.kind expert is stateful (it follows the start-up sequence it has run so far); "
            "FLE's evaluation policy must depend on the observation only"
        )
    for name, value, least in (
        ("components", args.components, 1),
        ("bins", args.bins, 2),
        ("epochs", args.epochs, 1),
        ("samples-per-transition", args.samples_per_transition, 1),
        ("hidden", args.hidden, 1),
        ("batch-size", args.batch_size, 1),
        ("samples", args.samples, 1),
        ("bootstrap", args.bootstrap, 0),
    ):
        if value < least:
            raise SystemExit(f"error: --{name} must be at least {least}, not {value}")
    if not 0 < args.gamma <= 1:
        raise SystemExit(f"error: --gamma must lie in (0, 1], not {args.gamma}")
    if not args.lr > 0:
        raise SystemExit(f"error: --lr must be > 0, not {args.lr}")


def check_data(data: dict[str, np.ndarray], path: str, fle_state: str, env: gym.Env, policy: Policy) -> None:
    if fle_state == "outputs" and not {"outputs", "next_outputs"} <= data.keys():
        raise SystemExit(
            f"error: --fle-state outputs needs the FMU outputs, and {path!r} has none "
            "(collect it with scripts/ope_collect.py --log-outputs)"
        )
    if not (np.isfinite(data[fle_state]).all() and np.isfinite(data[f"next_{fle_state}"]).all()):
        raise SystemExit(f"error: {path!r} logs non-finite {fle_state}: FLE cannot condition on them")
    if data["obs"].shape[1:] != env.observation_space.shape:
        raise SystemExit(
            f"error: {path!r} logs observations of shape {data['obs'].shape[1:]}, "
            f"its environment has {env.observation_space.shape}"
        )
    if data["behaviour_probs"].shape[1] != policy.n_actions:
        raise SystemExit(
            f"error: {path!r} logs {data['behaviour_probs'].shape[1]} actions, the evaluation policy has {policy.n_actions}"
        )


def statistics(values: np.ndarray) -> dict[str, float]:
    """Mean, std, the 5 % quantile and CVaR at 10 % (the mean of the lowest tenth)."""
    ordered = np.sort(values)
    tail = ordered[: max(1, int(math.ceil(0.1 * len(ordered))))]
    return {
        "mean": float(values.mean()),
        "std": float(values.std()),
        "q05": float(np.quantile(values, 0.05)),
        "cvar_0.1": float(tail.mean()),
    }


def comparison(values: np.ndarray, truth: np.ndarray | None) -> dict[str, float]:
    """W1, W1 relative to the truth's max - min, and the Kolmogorov-Smirnov distance (NaN without a truth)."""
    if truth is None:
        return {"w1": math.nan, "w1_rel": math.nan, "ks": math.nan}
    w1 = wasserstein_1(values, None, truth, None)
    spread = float(np.ptp(truth))
    return {
        "w1": w1,
        "w1_rel": w1 / spread if spread > 0 else math.nan,
        "ks": float(scipy.stats.ks_2samp(values, truth).statistic),
    }


def plot(path: Path, estimate: np.ndarray, truth: np.ndarray | None, gamma: float, title: str) -> None:
    plt = pyplot()
    fig, (ax_hist, ax_cdf) = plt.subplots(1, 2, figsize=(12, 4.5))
    sources = [("FLE", estimate, "samples")] + ([("true", truth, "episodes")] if truth is not None else [])
    edges = np.histogram_bin_edges(np.concatenate([values for _, values, _ in sources]), bins=50)
    for name, values, unit in sources:
        ax_hist.hist(
            values, bins=edges, weights=np.full(len(values), 1 / len(values)), alpha=0.6, label=f"{name}, {len(values)} {unit}"
        )
        ax_cdf.step(np.sort(values), np.arange(1, len(values) + 1) / len(values), where="post", label=name)
    ax_hist.set_ylabel("probability")
    ax_cdf.set_ylabel("cumulative probability")
    for ax in (ax_hist, ax_cdf):
        ax.set_xlabel(f"return (gamma {gamma:g})")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(title, fontsize="medium")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def bootstrap_spread(
    data: dict[str, np.ndarray],
    eval_log_probs: Callable[[np.ndarray], np.ndarray],
    settings: dict,
    truth: np.ndarray | None,
    count: int,
    seed: int,
) -> dict[str, float]:
    """The standard deviation of each statistic over ``count`` refits, each on the episodes drawn
    with replacement (NaN for a single refit)."""
    rng = np.random.default_rng((seed, 1))
    _, episode_index = np.unique(data["episode"], return_inverse=True)
    members = [np.flatnonzero(episode_index == i) for i in range(episode_index.max() + 1)]
    refits = []
    for b in range(count):
        chosen = np.concatenate([members[i] for i in rng.integers(0, len(members), len(members))])
        resample = {key: data[key][chosen] for key in (*STEP_KEYS, "outputs", "next_outputs") if key in data}
        samples = fit(resample, eval_log_probs, seed=seed + 1 + b, **settings).samples
        refits.append({**statistics(samples), **comparison(samples, truth)})
    return {key: float(np.std([refit[key] for refit in refits], ddof=1)) if count > 1 else math.nan for key in refits[0]}


def main(args: Args) -> dict[str, float]:
    check_args(args)
    torch.set_num_threads(1)
    data, meta = load_data(args.data)
    env = gym.make(meta["env_id"], **(meta.get("env_kwargs") or {}))
    try:
        policy = Policy(args.eval, meta["env_id"], env, "--eval")
        check_data(data, args.data, args.fle_state, env, policy)
    finally:
        env.close()
    truth = None
    if args.truth:
        truth_data, truth_meta = load_data(args.truth)
        if truth_meta["env_id"] != meta["env_id"]:
            raise SystemExit(f"error: --truth comes from {truth_meta['env_id']}, --data from {meta['env_id']}")
        truth = episode_returns(truth_data, args.gamma)
    folder = out_dir(args.out_dir, args.data)

    writer = None
    if args.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(folder / "tensorboard"))
    settings = dict(
        gamma=args.gamma,
        model=args.model,
        components=args.components,
        bins=args.bins,
        hidden=args.hidden,
        epochs=args.epochs,
        samples_per_transition=args.samples_per_transition,
        batch_size=args.batch_size,
        lr=args.lr,
        fle_state=args.fle_state,
        samples=args.samples,
    )
    result = fit(
        data,
        policy.log_probs,
        seed=args.seed,
        **settings,
        on_step_fitted=(lambda h, nll: writer.add_scalar("fle/nll", nll, h)) if writer else None,
    )
    if writer:
        writer.close()
    estimate = result.samples
    summary = {
        "source": "fle",
        "n": len(estimate),
        **statistics(estimate),
        **comparison(estimate, truth),
        "fit_seconds": result.seconds,
    }
    rows = [summary]
    if truth is not None:
        rows.append(
            {
                "source": "true",
                "n": len(truth),
                **statistics(truth),
                "w1": 0.0,
                "w1_rel": 0.0,
                "ks": 0.0,
                "fit_seconds": math.nan,
            }
        )
    if args.bootstrap:
        rows.append(
            {
                "source": "bootstrap_std",
                "n": args.bootstrap,
                "fit_seconds": math.nan,
                **bootstrap_spread(data, policy.log_probs, settings, truth, args.bootstrap, args.seed),
            }
        )

    csv_rows = [("fle", i, value, 1 / len(estimate)) for i, value in enumerate(estimate)]
    if truth is not None:
        csv_rows += [("true", i, value, 1 / len(truth)) for i, value in enumerate(truth)]
    csv_path = write_csv(folder / "ope_fle.csv", ["source", "index", "value", "weight"], csv_rows)
    summary_path = write_csv(
        folder / "ope_fle_summary.csv", SUMMARY_COLUMNS, [[row[column] for column in SUMMARY_COLUMNS] for row in rows]
    )
    values_path = folder / "fle_values.npz"
    np.savez_compressed(values_path, q=result.q, v=result.v, episode=data["episode"], t=data["t"])
    png = folder / "ope_fle.png"
    versus = (
        f": W1 = {summary['w1']:.4g} ({summary['w1_rel']:.3g} of the true range), KS = {summary['ks']:.3g}"
        if truth is not None
        else ""
    )
    plot(
        png,
        estimate,
        truth,
        args.gamma,
        f"FLE ({args.model}, {args.fle_state}) of {args.eval.describe()} on "
        f"{meta['env_id']} from {len(data['episode_return'])} episodes{versus}",
    )

    print(
        f"FLE of {args.eval.describe()} on {meta['env_id']} from {len(data['episode_return'])} episodes "
        f"({result.seconds:.1f} s): mean {summary['mean']:.4f}, std {summary['std']:.4f}, q05 {summary['q05']:.4f}, "
        f"CVaR_0.1 {summary['cvar_0.1']:.4f}"
    )
    if truth is not None:
        print(
            f"true ({len(truth)} episodes): mean {truth.mean():.4f}, std {truth.std():.4f}; W1 {summary['w1']:.4g} "
            f"(relative {summary['w1_rel']:.3g}), KS {summary['ks']:.3g}"
        )
    print(f"wrote {csv_path}, {summary_path}, {png} and {values_path}")
    return summary


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
