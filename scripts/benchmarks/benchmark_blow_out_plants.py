"""Blow-out agents against the best schedule of every plant they meet.

On ``BlowOutStochastic-v0`` each reset draws a plant (leakage, valve, vessel charge,
submergence, initial level) that holds for the episode, so each plant has a best valve
schedule of its own, and an agent's greedy return is judged as the share of it:

    python scripts/benchmarks/benchmark_blow_out_plants.py --models runs/BlowOutStochastic-v0__qrdqn__1__*/qrdqn.pt

The best schedules come from ``scripts/best_schedule.py`` (every schedule with at most
``--max-switches`` valve switches, on the plants of seeds ``--seed`` to ``--seed`` +
``--episodes`` - 1), searched once and kept in ``--out-dir`` for the next call; the agents'
episodes from ``scripts/evaluate_policy.py`` on the same seeds (episode i resets with
``--seed`` + i). A schedule with more switches could beat the searched one, so a share is an
upper bound where a plant would need more: the table says how many plants' best schedules used
every switch allowed, and on how many plants a model did better than the search (``> 100 %``);
raise ``--max-switches`` until both are 0.

Writes ``best_schedules.json`` (the search) and ``plants.csv`` (per model and plant: the
agent's return, the best return, their ratio) in ``--out-dir``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import in_parallel, run_cli, run_script_json, write_csv

COLUMNS = ["model", "seed", "return", "best_return", "ratio"]
SEARCH_BATCH = 5  # plants per search process: each batch is saved as it finishes


@dataclass
class Args:
    models: tuple[str, ...] = ()
    """saved models (``--save-model`` of the algos/ scripts) to judge, each on the same plants"""
    env_id: str = "BlowOutStochastic-v0"
    """the blow-out id whose plants are drawn (the models must fit its observation)"""
    episodes: int = 100
    """plants, one greedy episode each"""
    seed: int = 10_000
    """plant i is drawn with reset seed seed + i (training and its evaluations use seeds below 10,000)"""
    max_switches: int = 3
    """the best schedule of each plant among those with at most this many valve switches"""
    jobs: int = 2
    """searches at a time (each a process of scripts/best_schedule.py on a share of the plants)"""
    out_dir: str = "runs/benchmark_blow_out_plants"
    """where best_schedules.json and plants.csv go; the plants a best_schedules.json there holds with the same settings are reused"""


def best_schedules(args: Args, out: Path) -> dict[int, dict]:
    """The best schedule of every plant, by seed. Those ``out/best_schedules.json`` holds for the same id and
    ``--max-switches`` are reused; the rest are searched, ``--jobs`` processes at a time on batches of a few plants,
    and each batch is added to the file as it finishes, so that a search stopped midway keeps what it found."""
    seeds = list(range(args.seed, args.seed + args.episodes))
    path = out / "best_schedules.json"
    known = {}
    if path.exists():
        saved = json.loads(path.read_text())
        if (saved["env_id"], saved["max_switches"]) == (args.env_id, args.max_switches):
            known = {plant["seed"]: plant for plant in saved["plants"]}

    def search(batch: list[int]) -> list[dict]:
        flags = ["--env-id", args.env_id, "--max-switches", str(args.max_switches), "--seeds", *map(str, batch)]
        return run_script_json("best_schedule.py", "--json-out", *flags)[1]["plants"]

    missing = [seed for seed in seeds if seed not in known]
    batches = [missing[i : i + SEARCH_BATCH] for i in range(0, len(missing), SEARCH_BATCH)]
    for plants in in_parallel(search, batches, args.jobs):
        known.update((plant["seed"], plant) for plant in plants)
        everything = [known[seed] for seed in sorted(known)]
        path.write_text(json.dumps({"env_id": args.env_id, "max_switches": args.max_switches, "plants": everything}))
    return {seed: known[seed] for seed in seeds}


def greedy_returns(model: str, args: Args) -> list[float]:
    """The model's greedy return on each plant, in the order of the seeds (``scripts/evaluate_policy.py``)."""
    flags = ["--model", model, "--env-id", args.env_id, "--episodes", str(args.episodes), "--seed", str(args.seed)]
    return run_script_json("evaluate_policy.py", "--json", *flags, "--quiet")[1]["returns"]


def main(args: Args) -> list[dict]:
    if not args.models:
        raise SystemExit("error: give --models, one or more files saved by --save-model")
    missing = [model for model in args.models if not Path(model).is_file()]
    if missing:
        raise SystemExit(f"error: --models {missing}: no such file")
    if args.episodes < 1 or args.jobs < 1 or args.max_switches < 0:
        raise SystemExit("error: --episodes and --jobs must be >= 1, --max-switches >= 0")
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    best = best_schedules(args, out)
    if min(plant["best_return"] for plant in best.values()) <= 0:
        raise SystemExit("error: a plant's best return is not positive, so a share of it means nothing")
    # a plant whose best used every switch allowed might do better with more
    at_limit = sum(sum(a != b for a, b in zip([0] + p["schedule"], p["schedule"])) == args.max_switches for p in best.values())
    rows = []
    print(f"{args.episodes} plants of {args.env_id} (seeds {args.seed}-{args.seed + args.episodes - 1}), ", end="")
    print(f"best schedules with <= {args.max_switches} switches ({at_limit} of them use all {args.max_switches})")
    print(f"{'mean ratio':>11}{'lowest':>9}{'>= 99 %':>9}{'> 100 %':>9}{'mean return':>13}{'mean best':>11}  model")
    for model in args.models:
        returns = greedy_returns(model, args)
        ratios = [r / plant["best_return"] for r, plant in zip(returns, best.values())]
        rows += [
            [model, seed, r, plant["best_return"], ratio] for (seed, plant), r, ratio in zip(best.items(), returns, ratios)
        ]
        print(
            f"{np.mean(ratios):11.2%}{np.min(ratios):9.2%}{np.mean(np.array(ratios) >= 0.99):9.0%}{np.sum(np.array(ratios) > 1):9d}"
            f"{np.mean(returns):13.2f}{np.mean([p['best_return'] for p in best.values()]):11.2f}  {model}",
            flush=True,
        )
    print(f"wrote {write_csv(out / 'plants.csv', COLUMNS, rows)}")
    return [dict(zip(COLUMNS, row)) for row in rows]


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
