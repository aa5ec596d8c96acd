"""Whose return the pump start-up's agents learn: each script and seed trained with the recipe
(``recipes/pump_start_up.toml``) on the Markov plant ``PumpStartUpNoisy-v0``, where the return
distribution of the greedy policy is the fixed point of the distributional backup once the
observation shows how long the flow has held its target, which the recipe's 20 observations do not
(``--extra-flags="--env-kwargs observe_flow_error True observe_flow_target_time True"``), then its
learnt distribution set beside the Monte-Carlo truth of its greedy policy by
``scripts/learnt_vs_true.py``, at the start and ``--state-after`` seconds into the start-up.

Every run is ``benchmark_pump_start_up.py``'s (``python algos/<algo>.py --recipe <recipe>
--env-id PumpStartUpNoisy-v0 [--extra-flags] --seed S --save-model``, judged on 100 noisy plants
that training never saw), so its controller columns and curves land in this folder's
``pump_start_up.csv`` and ``curves.csv``; then the two comparisons, ``--episodes`` greedy
episodes each, the later state's W1 on the start's scale (the range of the true start-state
returns: a late state is not judged on its own narrow range). One row per run in
``pump_learnt_vs_true.csv``; each run's model in ``models/<algo>_<variant>_seed<S>.pt`` and the
JSON of each comparison in ``json/<algo>_<variant>_seed<S>_{start,after_<T>s}.json`` (the
numbers ``learnt_vs_true.py --json`` writes); the run folders (logs, checkpoints, the
comparisons' figures and per-episode CSVs) beside them.

    python scripts/benchmarks/benchmark_pump_learnt_vs_true.py --algos qrdqn --seeds 1 2 3
    python scripts/benchmarks/benchmark_pump_learnt_vs_true.py --algos qrdqn --seeds 1 2 3 \\
        --variant end-e-0 --extra-flags="--end-e 0"
"""

from __future__ import annotations

import json
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import tyro

from envs.recipes import recipe_flags

sys.path.insert(0, str(Path(__file__).resolve().parent))  # scripts/benchmarks/, the pump benchmark
import benchmark_pump_start_up as pump
from analysis_common import in_parallel, run_script

#: the goal of W1 over the start's true range, by the kind of distribution a script learns
W1_GOAL = {"c51": 0.10, "os_c51": 0.10, "qrdqn": 0.05, "iqn": 0.05, "fqf": 0.05}
#: the controller's columns of the pump benchmark's row that this table repeats
CONTROLLER_COLUMNS = [
    "algo",
    "seed",
    "variant",
    "goals_met",
    "final_done",
    "final_trips",
    "final_time_mean",
    "final_air_max_g",
]
COLUMNS = (
    CONTROLLER_COLUMNS
    + ["true_range", "w1_between_halves_over_range"]
    + [f"{where}_{c}" for where in ("start", "later") for c in ("true_mean", "true_std", "learnt_mean", "learnt_std")]
    + ["start_w1_over_range", "later_w1_over_start_range", "w1_goal_met", "later_seconds", "minutes"]
)


@dataclass
class Args:
    algos: list[str] = field(default_factory=lambda: ["qrdqn", "iqn", "fqf"])
    """the scripts to train (c51, os_c51, qrdqn, iqn, fqf)"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3])
    """training seeds"""
    recipe: str = str(pump.RECIPE)
    """the recipe file every run trains from"""
    extra_flags: str = ""
    """flags added to every run after the recipe's and the plant's, e.g. "--n-step-cut off-greedy" """
    variant: str = "recipe"
    """the name of the runs in the tables"""
    episodes: int = 1000
    """greedy Monte-Carlo episodes of each true distribution"""
    state_after: float = 30.0
    """the later state: this many seconds of the greedy policy into the start-up"""
    eval_seed: int = 100_000
    """the first of the controller's evaluation seeds (the Monte-Carlo episodes use seeds 0 on)"""
    eval_episodes: int = 100
    """greedy episodes of the controller's evaluation on the noisy plant"""
    jobs: int = 2
    """runs at a time"""
    out_dir: str = "benchmarks/pump_learnt_vs_true"
    """where the runs, pump_learnt_vs_true.csv and the controller's pump_start_up.csv and curves.csv go"""


def compare(algo: str, model: Path, name: str, args: Args, out_dir: Path, state_after: float | None) -> dict:
    """learnt_vs_true.py's numbers for `model` at the start (`state_after` None) or later, kept as
    json/<name>_<state>.json; its figure and CSV files in the model's folder."""
    where = "start" if state_after is None else f"after_{state_after:g}s"
    json_path = out_dir / "json" / f"{name}_{where}.json"
    flags = ["--model", str(model), "--algo-script", str(pump.ROOT / "algos" / f"{algo}.py")]
    flags += ["--episodes", str(args.episodes), "--json", str(json_path), "--out-dir", str(model.parent / where)]
    if state_after is not None:
        flags += ["--state-after", str(state_after)]
    run_script("learnt_vs_true.py", *flags, env={**os.environ, "OMP_NUM_THREADS": "1"})
    return json.loads(json_path.read_text())


def run_one(algo: str, seed: int, args: Args, out_dir: Path) -> tuple[dict, dict, list[dict]]:
    training = pump.Args(
        algos=[algo],
        seeds=[seed],
        recipe=args.recipe,
        extra_flags=f"--env-id {pump.NOISY_ENV_ID} {args.extra_flags}",
        variant=args.variant,
        eval_seed=args.eval_seed,
        eval_episodes=args.eval_episodes,
        out_dir=str(out_dir),
    )
    controller, curves = pump.run_one(algo, seed, training, out_dir)
    model = out_dir / controller["model"]
    name = f"{algo}_{args.variant}_seed{seed}"
    shutil.copy(model, out_dir / "models" / f"{name}.pt")
    start = compare(algo, model, name, args, out_dir, None)
    later = compare(algo, model, name, args, out_dir, args.state_after)
    scale = start["range"]
    row = {c: controller[c] for c in CONTROLLER_COLUMNS}
    row.update({"true_range": scale, "w1_between_halves_over_range": start["w1_between_halves_over_range"]})
    for where, result in (("start", start), ("later", later)):
        for side in ("true", "learnt"):
            row[f"{where}_{side}_mean"], row[f"{where}_{side}_std"] = result[side]["mean"], result[side]["std"]
    if scale > 0:
        row["start_w1_over_range"], row["later_w1_over_start_range"] = start["w1"] / scale, later["w1"] / scale
        row["w1_goal_met"] = max(row["start_w1_over_range"], row["later_w1_over_start_range"]) <= W1_GOAL[algo]
    else:  # every true return the same (a policy that waits to the time-out): no scale to judge on
        row.update({"start_w1_over_range": None, "later_w1_over_start_range": None, "w1_goal_met": False})
    row.update({"later_seconds": args.state_after, "minutes": controller["minutes"]})
    return row, controller, curves


def fmt(value) -> str:
    """The table's cells: ratios (below 1 in size) to three digits, other numbers to one decimal."""
    if isinstance(value, float) and abs(value) < 1:
        return f"{value:.3g}"
    return pump.fmt(value)


def main(args: Args) -> Path:
    unknown = [a for a in args.algos if a not in W1_GOAL]
    if unknown:
        raise SystemExit(f"error: unknown --algos {unknown}; the scripts are {list(W1_GOAL)}")
    if args.episodes < 2:
        raise SystemExit("error: --episodes must be at least 2 for a distribution")
    if args.state_after <= 0:
        raise SystemExit(f"error: --state-after ({args.state_after}) must be a positive number of seconds")
    for algo in args.algos:  # a bad recipe stops here, before any run
        recipe_flags(args.recipe, algo)
    out_dir = Path(args.out_dir).resolve()
    for folder in ("models", "json"):
        (out_dir / folder).mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "pump_learnt_vs_true.csv"
    jobs = [(algo, seed) for seed in args.seeds for algo in args.algos]
    print(" | ".join(COLUMNS))
    for row, controller, curves in in_parallel(lambda job: run_one(*job, args, out_dir), jobs, args.jobs):
        # every finished run is kept, whatever happens to the next
        pump.append_rows(out_dir / "pump_start_up.csv", pump.COLUMNS, [controller])
        pump.append_rows(out_dir / "curves.csv", pump.CURVE_COLUMNS, curves)
        pump.append_rows(csv_path, COLUMNS, [row])
        print(" | ".join(fmt(row[c]) for c in COLUMNS), flush=True)
    print(f"wrote {csv_path}")
    return csv_path


if __name__ == "__main__":
    main(tyro.cli(Args))
