"""Risk-averse control, measured: IQN or FQF trained risk-neutral and with risk-averse distortions
on a plant with Markov noise, each greedy policy then judged by many Monte-Carlo episodes.

    python scripts/benchmarks/benchmark_risk.py --env-id BlowOutNoisy-v0 --seeds 1 2 3 --jobs 2
    python scripts/benchmarks/benchmark_risk.py --algo fqf --env-id PumpStartUpNoisy-v0 --total-timesteps 200000 \
        --extra-flags="--recipe recipes/pump_start_up.toml" --out-dir benchmarks/risk/pump_fqf

For each risk measure (``--risks``, ``measure`` or ``measure:eta``, passed as the script's
``--risk``) and seed, ``algos/<algo>.py`` trains with its default settings and ``--extra-flags``,
saving its model; the measure is saved with the model, so
the greedy policy that is evaluated (and ``scripts/evaluate_policy.py``) acts on the same
distorted expectation as in training. Each final model then runs ``--episodes`` greedy
episodes from seeds kept apart from training's, judged by ``scripts/evaluate_policy.py`` in the
same job as its training (so that both cores stay busy). The table gives, per run and pooled
over the seeds of a measure, the mean return, its standard deviation, the 5 % quantile, the
5 % lower-tail mean CVaR_0.05 (the mean of the worst 5 % of the episodes), the episodes that
ended in a trip (the pump start-up's level switch or maximum pressure; the blow-out has no
trips), the episodes done and the mean time to done, the episodes cut off at the time limit
(``truncated``, as ``scripts/evaluate_policy.py`` counts them: every blow-out episode, since that
task has no end of its own and so none is done there), and what the worst 5 % are:
``tail_trips``, ``tail_not_done`` (trips and time-outs) and ``tail_time_mean`` (their mean
simulated time: slow start-ups). Beside the
neutral run of the same seed (where ``neutral`` is among ``--risks``), ``mean_cost_pct`` is how
much lower the mean return is, in per cent of the neutral's, and ``cvar_gain`` how much higher
CVaR_0.05 is. A model already in ``--models-dir`` is evaluated without training again
(``--retrain`` trains anew).

Writes ``risk.csv`` (per run), ``risk_returns.csv`` (every episode's return, whether it was done
or ended in a trip, and its simulated time) and ``risk.png`` (the pooled return distributions
overlaid, each CVaR_0.05 marked).
"""

from __future__ import annotations

import math
import shlex
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import ALGOS_DIR, in_parallel, pyplot, run_cli, run_logged, run_script_json, write_csv

COLUMNS = [
    "risk",
    "seed",
    "episodes",
    "mean",
    "std",
    "q05",
    "cvar_0.05",
    "min",
    "trips",
    "done",
    "time_mean",
    "truncated",
    "mean_cost_pct",
    "cvar_gain",
    "tail_trips",
    "tail_not_done",
    "tail_time_mean",
    "model",
]


@dataclass
class Args:
    algo: Literal["iqn", "fqf"] = "iqn"
    """the script that trains: algos/iqn.py or algos/fqf.py (both take --risk measure:eta)"""
    env_id: str = "BlowOutNoisy-v0"
    """the environment, trained on and evaluated on"""
    risks: tuple[str, ...] = ("neutral", "cvar:0.1", "cvar:0.25", "wang:-0.75")
    """the risk measures, each as the script's --risk takes it: a measure, with an optional :eta"""
    seeds: tuple[int, ...] = (1, 2, 3)
    """one run per seed and risk measure"""
    total_timesteps: int = 60000
    """the environment steps of each run"""
    extra_flags: str = ""
    """more flags for every run of the script (e.g. --extra-flags="--gamma 0.995", or a recipe file)"""
    episodes: int = 500
    """greedy Monte-Carlo episodes of each final model"""
    eval_seed: int = 100_000
    """episode i of the evaluation resets with eval_seed + i (training's evaluations use seeds below 100,000)"""
    jobs: int = 2
    """training runs at a time, one torch thread each"""
    retrain: bool = False
    """train again even where a model of the run is already there"""
    out_dir: str = "runs/benchmark_risk"
    """where the runs, the CSV files and the figure go"""
    models_dir: str | None = None
    """where each run's final model is looked for and copied to, as {risk}__seed{seed}.pt (default: --out-dir);
    benchmarks/risk/models and benchmarks/risk/timed/models hold the ones of BENCHMARKS.md §9"""


def parse_risk(risk: str) -> tuple[str, float | None]:
    """The measure and η of a --risks entry, checked before any run (the script checks η's range)."""
    measure, _, eta = risk.partition(":")
    if measure not in ("neutral", "cvar", "wang", "cpw", "pow"):
        raise SystemExit(f"error: --risks {risk!r}: the measure must be one of neutral, cvar, wang, cpw, pow")
    try:
        return measure, float(eta) if eta else None
    except ValueError:
        raise SystemExit(f"error: --risks {risk!r}: {eta!r} after the colon is not a number") from None


def train(risk: str, seed: int, args: Args, folder: Path) -> Path:
    """The saved model of one run, ``{models-dir}/{risk}__seed{seed}.pt``: trained here (in
    ``{out-dir}/{risk}__seed{seed}/``) unless it is already there."""
    parse_risk(risk)
    name = f"{risk.replace(':', '_')}__seed{seed}"
    model_path = Path(args.models_dir or folder) / f"{name}.pt"
    if model_path.is_file() and not args.retrain:
        return model_path
    run_dir = folder / name
    run_dir.mkdir(parents=True, exist_ok=True)
    command = [
        sys.executable,
        str(ALGOS_DIR / f"{args.algo}.py"),
        "--env-id",
        args.env_id,
        "--seed",
        str(seed),
        "--total-timesteps",
        str(args.total_timesteps),
        "--risk",
        risk,
        "--save-model",
        *shlex.split(args.extra_flags),
    ]
    print(f"{risk} seed {seed}: {shlex.join(command[1:])}\n", end="", flush=True)  # one write: runs start in parallel
    code, _ = run_logged(command, run_dir, run_dir / "log.txt")
    models = sorted(run_dir.glob(f"runs/*/{args.algo}.pt"))
    if code != 0 or not models:
        tail = (run_dir / "log.txt").read_text()[-2000:]
        raise SystemExit(f"error: {risk} seed {seed} failed (exit status {code}); the end of its log:\n{tail}")
    model_path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(models[-1], model_path)
    return model_path


def worst_episodes(returns: np.ndarray) -> np.ndarray:
    """The indices of the worst ceil(5 %) of the episodes, those CVaR_0.05 averages."""
    return np.argsort(returns, kind="stable")[: max(1, math.ceil(0.05 * len(returns)))]


def tail_statistics(returns: np.ndarray) -> dict[str, float]:
    """Mean, std, the 5 % quantile, CVaR_0.05 (the mean of the worst ceil(5 %) of the episodes) and the minimum."""
    return {
        "mean": float(returns.mean()),
        "std": float(returns.std(ddof=1)),
        "q05": float(np.quantile(returns, 0.05)),
        "cvar_0.05": float(returns[worst_episodes(returns)].mean()),
        "min": float(returns.min()),
    }


def evaluate(model: Path, args: Args) -> dict:
    """The summary that ``scripts/evaluate_policy.py --json`` writes for `model`: its returns and trips."""
    flags = ["--model", str(model), "--env-id", args.env_id, "--episodes", str(args.episodes)]
    return run_script_json("evaluate_policy.py", "--json", *flags, "--seed", str(args.eval_seed), "--quiet")[1]


def statistics(summaries: list[dict]) -> dict:
    """The table's numbers of one run's evaluation summary, or of several pooled; ``tail_*`` describe the
    worst episodes, those CVaR_0.05 averages: how many tripped, how many were not done (trips and time-outs),
    and their mean simulated time."""
    returns = np.concatenate([summary["returns"] for summary in summaries])
    done = np.concatenate([summary["done_flags"] for summary in summaries]).astype(bool)
    tripped = np.concatenate([summary["trip_flags"] for summary in summaries]).astype(bool)
    truncated = np.concatenate([summary["truncated_flags"] for summary in summaries]).astype(bool)
    times = np.concatenate([summary["times"] for summary in summaries]).astype(float)
    worst = worst_episodes(returns)
    return {
        "episodes": len(returns),
        **tail_statistics(returns),
        "trips": int(tripped.sum()),
        "done": int(done.sum()),
        "time_mean": float(times[done].mean()) if done.any() else math.nan,
        "truncated": int(truncated.sum()),
        "tail_trips": int(tripped[worst].sum()),
        "tail_not_done": int((~done[worst]).sum()),
        "tail_time_mean": float(times[worst].mean()),
    }


def beside_neutral(row: dict, neutral: dict | None) -> dict:
    """mean_cost_pct and cvar_gain of a row against the neutral row of its seed (blank without one)."""
    if neutral is None:
        return {"mean_cost_pct": "", "cvar_gain": ""}
    return {
        "mean_cost_pct": 100 * (neutral["mean"] - row["mean"]) / abs(neutral["mean"]),
        "cvar_gain": row["cvar_0.05"] - neutral["cvar_0.05"],
    }


def main(args: Args) -> list[dict]:
    start = time.time()
    for risk in args.risks:
        parse_risk(risk)
    if args.episodes < 2 or args.jobs < 1 or args.total_timesteps < 1:
        raise SystemExit("error: --episodes must be >= 2, --jobs and --total-timesteps >= 1")
    folder = Path(args.out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    runs = [(risk, seed) for risk in args.risks for seed in args.seeds]

    def train_and_evaluate(run: tuple[str, int]) -> tuple[Path, dict]:
        model = train(*run, args, folder)
        return model, evaluate(model, args)

    judged = dict(zip(runs, in_parallel(train_and_evaluate, runs, args.jobs)))
    rows = [
        {"risk": risk, "seed": seed, **statistics([summary]), "model": str(model)}
        for (risk, seed), (model, summary) in judged.items()
    ]
    rows += [
        {"risk": risk, "seed": "all", **statistics([judged[risk, seed][1] for seed in args.seeds]), "model": ""}
        for risk in args.risks
    ]
    neutral = {row["seed"]: row for row in rows if row["risk"] == "neutral"}
    for row in rows:
        row.update(beside_neutral(row, neutral.get(row["seed"])))
    write_csv(folder / "risk.csv", COLUMNS, ([row[c] for c in COLUMNS] for row in rows))
    returns = {run: np.array(summary["returns"]) for run, (_, summary) in judged.items()}
    write_csv(
        folder / "risk_returns.csv",
        ["risk", "seed", "episode", "return", "done", "trip", "time"],
        (
            (risk, seed, i, *episode)
            for (risk, seed), (_, summary) in judged.items()
            for i, episode in enumerate(
                zip(summary["returns"], summary["done_flags"], summary["trip_flags"], summary["times"])
            )
        ),
    )
    plot(folder / "risk.png", args, returns)
    print(
        f"{args.env_id}: {args.algo.upper()}, {args.total_timesteps} steps, {args.episodes} greedy episodes per model "
        f"from seed {args.eval_seed}"
    )
    print(
        "| risk measure | seed | mean | std | q05 | CVaR 0.05 | min | trips | done | time to done (s) | truncated "
        "| mean cost (%) | CVaR gain |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    )
    for row in rows:
        compared = "| - | - |" if row["cvar_gain"] == "" else f"| {row['mean_cost_pct']:.2f} | {row['cvar_gain']:+.2f} |"
        time_mean = "-" if math.isnan(row["time_mean"]) else f"{row['time_mean']:.1f}"
        print(
            f"| {row['risk']} | {row['seed']} | {row['mean']:.2f} | {row['std']:.2f} | {row['q05']:.2f} | "
            f"{row['cvar_0.05']:.2f} | {row['min']:.2f} | {row['trips']} | {row['done']} | {time_mean} "
            f"| {row['truncated']} " + compared
        )
    print(f"wrote {folder / 'risk.csv'} and {folder / 'risk.png'} in {time.time() - start:.0f} s")
    return rows


def plot(path: Path, args: Args, returns: dict) -> None:
    plt = pyplot()
    figure, (histogram, cdf) = plt.subplots(1, 2, figsize=(12, 4.5))
    everything = np.concatenate(list(returns.values()))
    edges = np.histogram_bin_edges(everything, bins=60)
    for i, risk in enumerate(args.risks):
        pooled = np.concatenate([returns[risk, seed] for seed in args.seeds])
        color = f"C{i}"
        cvar = tail_statistics(pooled)["cvar_0.05"]
        histogram.hist(pooled, bins=edges, histtype="step", color=color, density=True, label=risk)
        histogram.axvline(cvar, color=color, linestyle="--")
        cdf.step(
            np.sort(pooled),
            np.arange(1, len(pooled) + 1) / len(pooled),
            where="post",
            color=color,
            label=f"{risk}: CVaR 0.05 = {cvar:.2f}",
        )
        cdf.axvline(cvar, color=color, linestyle="--")
    histogram.set_ylabel("density")
    cdf.set_ylabel("cumulative probability")
    for axis in (histogram, cdf):
        axis.set_xlabel("return (undiscounted)")
        axis.legend(fontsize=8)
    figure.suptitle(
        f"{args.algo.upper()} greedy policies on {args.env_id}, {len(args.seeds)} seeds x {args.episodes} episodes each; dashed: CVaR 0.05"
    )
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
