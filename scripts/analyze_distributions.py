"""What a trained agent's return distributions say about its starting states (thesis
Section 7.2, Figures 7.4-7.6).

An initial state is the observation at reset with one FMU parameter set for the episode,
by default the blow-out's initial water level ``w_start``, given here as a fraction of
w_max (a normalized level: 0 empty, 1 the full runner the training starts from); the air
blown in is 0 at reset, as the thesis assumes, and the previous-action component
(observation 2 of the blow-out) is set to ``--previous-action`` (the thesis's 1) in the
observation itself. For such states the script draws, from the model's
``return_distribution`` (C51/OS-C51: atoms with their probabilities; QR-DQN/IQN: quantiles
with equal weights; FQF: quantiles with their fraction widths):

- ``distributions.png``: the distribution of every action at the ``--levels``, as CDFs
- ``pair.png``: two distributions side by side (``--pair``, at ``--action``; Fig. 7.5),
  with their 1-Wasserstein distance
- ``w1_heatmap.png``: the pairwise 1-Wasserstein distances over a grid of initial levels at
  ``--action`` (Fig. 7.4), the training start state marked by a red dot
- ``variance.png``: the variance of the distribution over that grid (Fig. 7.6)

with the numbers in ``distributions.csv`` (``level``, ``action``, ``atom``, ``value``,
``weight``), ``w1_heatmap.csv`` (``level_a``, ``level_b``, ``w1``) and ``variance.csv``
(``level``, ``mean``, ``variance``, ``std``), beside the model or in ``--out-dir``. W1 is
``scipy.stats.wasserstein_distance`` on the values with their weights.

For another FMU parameter (``--parameter``) give ``--scale``, its value at grid point 1;
for another environment also check ``--previous-action-index`` (or pass
``--previous-action None`` to keep the observation as the reset gives it).

    python scripts/analyze_distributions.py --model runs/BlowOut-v0__qrdqn__1__1700000000/qrdqn.pt
    python scripts/analyze_distributions.py --model runs/.../c51.pt --action 0 --previous-action 0 --grid-points 51
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
    start_observation,
    wasserstein_1,
    write_csv,
)


@dataclass
class Args:
    model: str
    """a model file written by --save-model of one of the algos/ scripts (runs/{run_name}/{exp_name}.pt)"""
    algo_script: str | None = None
    """the script that trained the model (default: algos/{exp_name}.py by the exp_name saved with it)"""
    env_id: str | None = None
    """the environment whose reset gives the initial states (default: the one the model was trained on)"""
    parameter: str = "w_start"
    """the FMU parameter that the grid varies (the blow-out's initial water level, in metres)"""
    scale: float | None = None
    """the parameter's value at grid point 1 (default: the environment's w_max, so the grid is the normalized level)"""
    grid_points: int = 21
    """the number of initial levels, evenly spaced from --grid-min to --grid-max, of the heatmap and variance"""
    grid_min: float = 0.0
    """the lowest initial level of the grid, as a fraction of --scale"""
    grid_max: float = 1.0
    """the highest initial level of the grid, as a fraction of --scale"""
    action: int = 1
    """the first action a_0 of the heatmap, the variance and the pair (the thesis's a = 1: blow air)"""
    previous_action: int | None = 1
    """the previous-action component of the initial observation (None: as the reset gives it, 0)"""
    previous_action_index: int = 2
    """the index of the previous-action component in the observation (2 on the blow-out)"""
    levels: tuple[float, ...] = (0.43, 1.0)
    """initial levels (fractions of --scale) whose distributions of every action distributions.png shows"""
    pair: tuple[float, float] = (0.43, 1.0)
    """the two initial levels whose distributions at --action pair.png shows side by side"""
    out_dir: str | None = None
    """where the figures and CSV files go (default: beside the model)"""


def cdf(values: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(values)
    return values[order], np.cumsum(weights[order]) / weights.sum()


def main(args: Args) -> dict[str, Path]:
    plt = pyplot()
    model, saved = load_saved_model(args.model, args.algo_script)
    run_args = saved["args"]
    env_id = args.env_id or run_args["env_id"]
    env = make_env(env_id, saved)
    check_fits(env, saved, env_id)
    inner = fmu_env(env, env_id)
    fmu_parameter_default(inner, args.parameter)  # says so if the FMU has no such parameter
    scale = args.scale if args.scale is not None else getattr(inner, "w_max", None)
    if scale is None:
        raise SystemExit(f"error: {env_id} has no w_max; give --scale, the value of {args.parameter} at grid point 1")
    n_actions = saved["n_actions"]
    if not 0 <= args.action < n_actions:
        raise SystemExit(f"error: --action {args.action} is not an action of {env_id} (0 .. {n_actions - 1})")
    if args.previous_action is not None and not 0 <= args.previous_action_index < saved["obs_dim"]:
        raise SystemExit(
            f"error: --previous-action-index {args.previous_action_index} is not an observation "
            f"index of {env_id} (0 .. {saved['obs_dim'] - 1})"
        )
    if args.grid_points < 2 or not args.grid_min < args.grid_max:
        raise SystemExit("error: the grid needs --grid-points >= 2 and --grid-min < --grid-max")

    def distributions(levels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        obs = np.stack([start_observation(env, {args.parameter: level * scale}) for level in levels])
        if args.previous_action is not None:
            obs[:, args.previous_action_index] = args.previous_action
        return (*return_distributions(model, obs), greedy_actions(model, obs))

    # the training start: the parameter as the training environment sets it, else the FMU's default
    setting = inner.parameters.get(args.parameter, fmu_parameter_default(inner, args.parameter))
    start = None if callable(setting) else float(setting) / scale
    folder = out_dir(args.out_dir, args.model)
    name = f"{label(run_args['exp_name'])} (seed {run_args['seed']}) on {env_id}"
    state = (
        f"{args.parameter} = level x {scale:g}, previous action "
        f"{'as reset' if args.previous_action is None else args.previous_action}, air blown in 0"
    )
    axis = f"{args.parameter} / w_max" if args.scale is None else f"{args.parameter} / {scale:g}"
    print(f"{name}; initial states: {state}; training start level {'drawn at every reset' if start is None else f'{start:g}'}")
    paths: dict[str, Path] = {}

    # --- the distributions at chosen levels, and the pair
    chosen = np.array(sorted(set(args.levels) | set(args.pair)), dtype=float)
    values, weights, greedy = distributions(chosen)
    paths["distributions.csv"] = write_csv(
        folder / "distributions.csv",
        ["level", "action", "atom", "value", "weight"],
        (
            (level, a, k, values[i, a, k], weights[i, a, k])
            for i, level in enumerate(chosen)
            for a in range(n_actions)
            for k in range(values.shape[2])
        ),
    )
    index = {level: i for i, level in enumerate(chosen)}
    fig, axes = plt.subplots(1, len(args.levels), figsize=(5 * len(args.levels), 4), squeeze=False, sharey=True)
    for ax, level in zip(axes[0], args.levels):
        i = index[level]
        for a in range(n_actions):
            ax.step(
                *cdf(values[i, a], weights[i, a]), where="post", label=f"action {a}" + (" (greedy)" if a == greedy[i] else "")
            )
        ax.set_title(f"{axis} = {level:g}")
        ax.set_xlabel("return")
        ax.grid(alpha=0.3)
        if n_actions <= 8:
            ax.legend(fontsize="small")
    axes[0, 0].set_ylabel("cumulative probability")
    fig.suptitle(f"{name}: learnt return distributions ({state})", fontsize="medium")
    fig.tight_layout()
    paths["distributions.png"] = folder / "distributions.png"
    fig.savefig(paths["distributions.png"], dpi=110)
    plt.close(fig)

    a = args.action
    (i, j) = (index[args.pair[0]], index[args.pair[1]])
    w1_pair = wasserstein_1(values[i, a], weights[i, a], values[j, a], weights[j, a])
    edges = np.histogram_bin_edges(np.concatenate([values[i, a], values[j, a]]), bins=30)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True, sharey=True)
    for ax, k, level in zip(axes, (i, j), args.pair):
        mean, variance = mean_and_variance(values[k, a], weights[k, a])
        ax.hist(values[k, a], bins=edges, weights=weights[k, a] / weights[k, a].sum(), color="tab:blue", alpha=0.8)
        ax.axvline(mean, color="black", linestyle="--", linewidth=1, label=f"mean {mean:.3g}")
        ax.set_title(f"{axis} = {level:g}, action {a}: std {np.sqrt(variance):.3g}")
        ax.set_xlabel("return")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    axes[0].set_ylabel("probability")
    fig.suptitle(f"{name}: W1 = {w1_pair:.4g} ({state})", fontsize="medium")
    fig.tight_layout()
    paths["pair.png"] = folder / "pair.png"
    fig.savefig(paths["pair.png"], dpi=110)
    plt.close(fig)
    print(f"W1 between initial levels {args.pair[0]:g} and {args.pair[1]:g} at action {a}: {w1_pair:.6g}")

    # --- the grid: pairwise W1 and variance
    grid = np.linspace(args.grid_min, args.grid_max, args.grid_points)
    values, weights, _ = distributions(grid)
    values, weights = values[:, a], weights[:, a]
    w1 = np.zeros((len(grid), len(grid)))
    for p in range(len(grid)):
        for q in range(p + 1, len(grid)):
            w1[p, q] = w1[q, p] = wasserstein_1(values[p], weights[p], values[q], weights[q])
    paths["w1_heatmap.csv"] = write_csv(
        folder / "w1_heatmap.csv",
        ["level_a", "level_b", "w1"],
        ((grid[p], grid[q], w1[p, q]) for p in range(len(grid)) for q in range(len(grid))),
    )
    step = grid[1] - grid[0]
    extent = (grid[0] - step / 2, grid[-1] + step / 2, grid[0] - step / 2, grid[-1] + step / 2)
    fig, ax = plt.subplots(figsize=(6.5, 5.5))
    image = ax.imshow(w1, origin="lower", extent=extent, cmap="viridis")
    fig.colorbar(image, ax=ax, label="1-Wasserstein distance")
    if start is not None:
        ax.plot([start], [start], "o", color="red", markersize=8, label=f"training start ({start:g})")
        ax.legend(fontsize="small", loc="lower right")
    ax.set_xlabel(axis)
    ax.set_ylabel(axis)
    ax.set_title(f"{name}\npairwise W1 at action {a} ({state})", fontsize="small")
    fig.tight_layout()
    paths["w1_heatmap.png"] = folder / "w1_heatmap.png"
    fig.savefig(paths["w1_heatmap.png"], dpi=110)
    plt.close(fig)
    p, q = np.unravel_index(np.argmax(w1), w1.shape)
    print(f"largest W1 over the grid: {w1[p, q]:.6g} between initial levels {grid[p]:g} and {grid[q]:g}")

    mean, variance = mean_and_variance(values, weights)
    paths["variance.csv"] = write_csv(
        folder / "variance.csv", ["level", "mean", "variance", "std"], zip(grid, mean, variance, np.sqrt(variance))
    )
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.plot(grid, variance, marker="o", markersize=3)
    if start is not None:
        ax.axvline(start, color="red", linestyle="--", linewidth=1, label=f"training start ({start:g})")
    if hasattr(inner, "level_min") and args.parameter == "w_start" and args.scale is None:
        ax.axvspan(
            inner.level_min,
            inner.level_max,
            color="tab:green",
            alpha=0.12,
            label=f"band [{inner.level_min:g}, {inner.level_max:g}]",
        )
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small")
    ax.set_xlabel(axis)
    ax.set_ylabel("variance of the return distribution")
    ax.set_title(f"{name}\nvariance at action {a} ({state})", fontsize="small")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    paths["variance.png"] = folder / "variance.png"
    fig.savefig(paths["variance.png"], dpi=110)
    plt.close(fig)
    env.close()
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return paths


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
