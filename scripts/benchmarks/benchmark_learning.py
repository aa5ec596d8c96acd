"""Learning quality: how many environment steps each algorithm needs, on ``BlowOut-v0`` or CartPole-v1.

Trains the five scripts for several seeds, each run logging the mean return of greedy
episodes every ``--eval-interval`` steps (``eval/greedy_return``; the deterministic
blow-out model needs one episode, CartPole-v1 gets 10), and reports per run the first
step at which that greedy return reaches ``--fraction`` of ``--reference``, the best
return known, and the final greedy return (the mean of the saved model's evaluation
episodes). The blow-out's reference, 97.3848, is the best schedule found by
``scripts/best_schedule.py`` (every schedule with up to 4 valve switches: open the valve
for the first 40 s); CartPole-v1's is its maximum, 500.

Settings: ``--settings table`` runs each script with the thesis's Table 7.1 for 305,000
steps (``reproduce_thesis.py``'s flags), ``--settings fast`` with ours for the
blow-out (`FAST_FLAGS`), ``--settings cartpole`` with ours for a fixed CartPole-v1 budget
of 50,000 steps (`CARTPOLE_FLAGS`); ``--extra-flags`` go to every run after them. Runs go
``--jobs`` at a time, one torch thread each; the runs' TensorBoard files stay in
``--out-dir``.

    python scripts/benchmarks/benchmark_learning.py --settings fast --seeds 1 2 3 --jobs 2
    python scripts/benchmarks/benchmark_learning.py --settings cartpole --env-id CartPole-v1 --eval-interval 5000
"""

from __future__ import annotations

import csv
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from benchmark_common import ALGORITHMS, THESIS_TIMESTEPS, as_flags, settings

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import in_parallel, run_logged

ROOT = Path(__file__).resolve().parents[2]
TABLE_FLAGS = {algo: as_flags(settings(algo, THESIS_TIMESTEPS, fqf_table_settings=True)) for algo in ALGORITHMS}
#: shared by all five: a smaller batch trained every 4 steps from step 1000, a shorter horizon
#: (gamma 0.99: about 100 steps, the scale of the task's 40 s blow), a faster target
FAST_COMMON = [
    "--total-timesteps",
    "60000",
    "--learning-starts",
    "1000",
    "--batch-size",
    "128",
    "--train-frequency",
    "4",
    "--target-network-frequency",
    "1000",
    "--gamma",
    "0.99",
    "--start-e",
    "1",
    "--end-e",
    "0.0",
    "--exploration-fraction",
    "0.3",
    "--learning-rate",
    "1e-3",
]
FAST_FLAGS = {
    "c51": FAST_COMMON + ["--n-atoms", "101"],
    "os_c51": FAST_COMMON + ["--n-atoms", "101"],
    "qrdqn": FAST_COMMON + ["--n-quantiles", "50"],
    "iqn": FAST_COMMON + ["--num-tau-samples", "32", "--num-quantile-samples", "32"],  # N' = N = 32
    "fqf": FAST_COMMON + ["--num-fractions", "32"],
}
#: CartPole-v1 for a fixed budget of 50,000 steps, after RL Zoo's CartPole settings (the learning tests' flags)
CARTPOLE_COMMON = [
    "--total-timesteps",
    "50000",
    "--learning-starts",
    "1000",
    "--buffer-size",
    "50000",
    "--gamma",
    "0.99",
    "--start-e",
    "1",
    "--end-e",
    "0.04",
    "--exploration-fraction",
    "0.16",
]
CARTPOLE_DQN = [
    "--batch-size",
    "64",
    "--train-frequency",
    "2",
    "--target-network-frequency",
    "250",
    "--learning-rate",
    "2.3e-3",
]
#: IQN and FQF trained in bursts until issue 47 took --gradient-steps (128 and 64 updates every 256 steps, BENCHMARKS.md
#: §4's CartPole rows); now an update every 2 and 4 steps, the same number of updates, spread out
CARTPOLE_IMPLICIT = ["--target-network-frequency", "256", "--learning-rate", "1e-3"]
CARTPOLE_FLAGS = {
    "c51": CARTPOLE_COMMON + CARTPOLE_DQN + ["--n-atoms", "51"],
    "os_c51": CARTPOLE_COMMON + CARTPOLE_DQN + ["--n-atoms", "51"],
    "qrdqn": CARTPOLE_COMMON + CARTPOLE_DQN + ["--n-quantiles", "10"],
    "iqn": CARTPOLE_COMMON
    + CARTPOLE_IMPLICIT
    + ["--batch-size", "64", "--train-frequency", "2", "--num-tau-samples", "8", "--num-quantile-samples", "8"],
    "fqf": CARTPOLE_COMMON + CARTPOLE_IMPLICIT + ["--batch-size", "128", "--train-frequency", "4", "--num-fractions", "8"],
}
SETTINGS = {"table": TABLE_FLAGS, "fast": FAST_FLAGS, "cartpole": CARTPOLE_FLAGS}
#: the best return known for each environment: BlowOut-v0's best schedule, CartPole-v1's maximum
REFERENCES = {"BlowOut-v0": 97.3848, "CartPole-v1": 500.0}


@dataclass
class Args:
    settings: Literal["table", "fast", "cartpole"] = "fast"
    """the hyperparameters: the thesis's Table 7.1, ours for the blow-out (FAST_FLAGS), or ours for CartPole-v1"""
    env_id: str = "BlowOut-v0"
    """the environment (the cartpole settings are for CartPole-v1)"""
    algos: list[str] = field(default_factory=lambda: list(ALGORITHMS))
    """the scripts to train"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """one run per seed and script"""
    extra_flags: str = ""
    """more flags for every run, after the settings' (e.g. --extra-flags="--total-timesteps 30000 --gamma 0.99")"""
    eval_interval: int = 2_000
    """steps between the greedy evaluations"""
    reference: float | None = None
    """the best known return (default: BlowOut-v0's best schedule 97.3848 from scripts/best_schedule.py, CartPole-v1's 500)"""
    eval_episodes: int | None = None
    """greedy episodes per evaluation (default: 1 on the deterministic BlowOut-v0, else 10)"""
    fraction: float = 0.95
    """a run has learnt when its greedy return reaches this fraction of the reference"""
    final_fraction: float = 0.99
    """a run ends at the optimum when its final greedy return reaches this fraction of the reference"""
    kept_fraction: float = 0.90
    """a run keeps what it learnt when no evaluation after the first at --fraction falls below this fraction of the reference"""
    jobs: int = 2
    """runs at a time"""
    out_dir: str = "runs/benchmark_learning"
    """where the runs' TensorBoard files and results.csv go"""


def train(algo: str, seed: int, args: Args, out: Path) -> Path | None:
    """One run of algos/{algo}.py; returns its run folder, or None when it failed (the others go on)."""
    folder = out / f"{args.env_id}__{args.settings}" / f"{algo}__{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    command = [
        sys.executable,
        str(ROOT / "algos" / f"{algo}.py"),
        "--env-id",
        args.env_id,
        "--seed",
        str(seed),
        *SETTINGS[args.settings].get(algo, []),
        *shlex.split(args.extra_flags),
        "--eval-interval",
        str(args.eval_interval),
        "--eval-episodes",
        str(args.eval_episodes),
        "--save-model",
    ]
    code, _ = run_logged(command, folder, folder / "stdout.txt")
    if code != 0:
        print(f"run failed (exit status {code}): {' '.join(command)}; see {folder / 'stdout.txt'}", flush=True)
        return None
    return max((folder / "runs").iterdir())  # the latest run, should the folder hold older ones


def summarize(run: Path, args: Args) -> dict:
    events = EventAccumulator(str(run))
    events.Reload()
    greedy = events.Scalars("eval/greedy_return")
    target = args.fraction * args.reference
    reached = next((e.step for e in greedy if e.value >= target), None)
    after = [e.value for e in greedy if reached is not None and e.step > reached]
    final = float(np.mean([e.value for e in events.Scalars("eval/episodic_return")]))
    sps = events.Scalars("charts/SPS")[-1].value
    return {
        "steps_to_target": reached,
        "final_greedy_return": final,
        "best_greedy_return": max(e.value for e in greedy),
        "lowest_after_target": min(after) if after else None,
        "sps": sps,
    }


def print_table(rows: list[dict], args: Args) -> None:
    """Per run, then per script: reached (--fraction), final at the optimum (--final-fraction), kept (--kept-fraction)."""
    at_optimum = args.final_fraction * args.reference
    floor = args.kept_fraction * args.reference
    print(
        f"\n{'script':<10}{'seed':>6}{'steps to target':>17}{'final greedy':>14}{'best greedy':>13}"
        f"{'lowest after':>14}{'SPS':>7}"
    )
    for row in rows:
        reached = "not reached" if row["steps_to_target"] is None else f"{row['steps_to_target']:d}"
        lowest = "-" if row["lowest_after_target"] is None else f"{row['lowest_after_target']:.2f}"
        print(
            f"{row['algo']:<10}{row['seed']:>6}{reached:>17}{row['final_greedy_return']:14.2f}"
            f"{row['best_greedy_return']:13.2f}{lowest:>14}{row['sps']:7.0f}"
        )
    print(
        f"\n{'script':<10}{'reached':>9}{'median steps':>14}{'final mean ± std':>20}"
        f"{f'final >= {at_optimum:.2f}':>18}{f'kept >= {floor:.2f}':>16}"
    )
    for algo in args.algos:
        mine = [row for row in rows if row["algo"] == algo]
        if not mine:
            continue
        steps = [row["steps_to_target"] for row in mine if row["steps_to_target"] is not None]
        finals = [row["final_greedy_return"] for row in mine]
        optimal = sum(final >= at_optimum for final in finals)
        kept = sum(
            row["steps_to_target"] is not None and (row["lowest_after_target"] is None or row["lowest_after_target"] >= floor)
            for row in mine
        )
        median = f"{np.median(steps):.0f}" if steps else "-"
        print(
            f"{algo:<10}{len(steps):>4}/{len(mine):<4}{median:>14}{np.mean(finals):12.2f} ± {np.std(finals):.2f}"
            f"{f'{optimal}/{len(mine)}':>18}{f'{kept}/{len(mine)}':>16}"
        )


def main(args: Args) -> None:
    unknown = sorted(set(args.algos) - set(ALGORITHMS))
    if unknown:
        raise SystemExit(f"error: unknown --algos {unknown}; the scripts are {ALGORITHMS}")
    if args.jobs < 1 or args.eval_interval < 1:
        raise SystemExit("error: --jobs and --eval-interval must be >= 1")
    if args.reference is None:
        if args.env_id not in REFERENCES:
            raise SystemExit(f"error: no best return known for {args.env_id}: give --reference")
        args.reference = REFERENCES[args.env_id]
    if args.eval_episodes is None:
        args.eval_episodes = 1 if args.env_id == "BlowOut-v0" else 10
    out = Path(args.out_dir)
    runs = [(algo, seed) for algo in args.algos for seed in args.seeds]
    print(
        f"{len(runs)} runs of {args.env_id} with the {args.settings} settings, {args.jobs} at a time; "
        f"target {args.fraction:g} x {args.reference:g} = {args.fraction * args.reference:.2f}",
        flush=True,
    )
    start = time.time()
    folders = dict(zip(runs, in_parallel(lambda run: train(*run, args, out), runs, args.jobs)))
    failed = [run for run, folder in folders.items() if folder is None]
    rows = [{"algo": algo, "seed": seed, **summarize(folder, args)} for (algo, seed), folder in folders.items() if folder]
    if not rows:
        raise SystemExit("error: every run failed")
    results = out / f"results_{args.env_id}__{args.settings}.csv"
    with open(results, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)

    print_table(rows, args)
    print(f"\n{time.time() - start:.0f} s; results in {results}")
    if failed:
        raise SystemExit(f"error: {len(failed)} runs failed: {failed}")


if __name__ == "__main__":
    main(tyro.cli(Args, description=__doc__))
