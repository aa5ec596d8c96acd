"""The pump start-up learnt: each algorithm and seed trained with one recipe on
``PumpStartUpStochastic-v0``, then judged greedily on 100 plants that training never saw.

The recipe (`RECIPE`, shared by the five scripts, with each script's own sizes in
`SIZES`): a decision every 0.6 s (``--action-repeat 3``), the flow's deviation from its target observed
(``--env-kwargs observe_flow_error True``), γ 0.995 a decision (a horizon
of about two minutes), 10-step returns, 50 episodes of the manual expert in the replay
buffer with DQfD's large-margin loss on them (margin 1, a second of production), ε from
0.1 to 0.01, learning rate 5e-4, a target network every 250 decisions, 200,000
decisions (600,000 environment steps), a greedy evaluation of 10 episodes every 10,000
decisions whose best snapshot is kept (``best.pt``). ``--ablate NAME`` runs the recipe
with one lever undone (`ABLATIONS`).

For every run: the greedy evaluation by ``scripts/evaluate_policy.py`` on seeds
``--eval-seed`` ... + 99 of the best snapshot (the recipe's policy) and of the final
model (done, trips, time to done mean and p95, air max, return mean), and the
environment steps and minutes until the first greedy evaluation during training (seeds
--seed ... + 9) that beat the expert's return on the same plants. One CSV row per run in ``--out-dir``
(``pump_start_up.csv``), a table on stdout. Runs go ``--jobs`` at a time, one torch
thread each.

    python scripts/benchmark_pump_start_up.py --algos qrdqn iqn --seeds 1 2 3 4 5 6 --jobs 2
    python scripts/benchmark_pump_start_up.py --algos qrdqn --seeds 1 2 --ablate no-demos
"""

from __future__ import annotations

import csv
import json
import os
import shlex
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import envs  # noqa: F401  (registers the project's environments)

ROOT = Path(__file__).resolve().parents[1]
ENV_ID = "PumpStartUpStochastic-v0"
ACTION_REPEAT = 3
RECIPE = {
    "--env-id": ENV_ID,
    "--env-kwargs": ["observe_flow_error", "True"],
    "--action-repeat": ACTION_REPEAT,
    "--gamma": 0.995,
    "--n-step": 10,
    "--demo-episodes": 50,
    "--demo-margin": 1.0,
    "--learning-rate": 5e-4,
    "--batch-size": 128,
    "--train-frequency": 4,
    "--buffer-size": 300_000,
    "--learning-starts": 1000,
    "--target-network-frequency": 250,
    "--start-e": 0.1,
    "--end-e": 0.01,
    "--exploration-fraction": 0.5,
    "--total-timesteps": 200_000,
    "--eval-interval": 10_000,
    "--eval-episodes": 10,
}
#: each script's own sizes (C51's support: the returns of start-ups that do not trip lie in it)
SIZES = {
    "c51": {"--n-atoms": 101, "--v-min": -400.0, "--v-max": 0.0},
    "os_c51": {"--n-atoms": 101, "--v-min": -400.0, "--v-max": 0.0},
    "qrdqn": {"--n-quantiles": 50},
    "iqn": {"--num-tau-samples": 32, "--num-tau-prime-samples": 32, "--num-quantile-samples": 32},
    "fqf": {"--num-fractions": 32},
}
#: one lever undone at a time (None: the flag left out)
ABLATIONS = {
    "no-flow-error": {"--env-kwargs": None},
    "no-demos": {
        "--demo-episodes": 0,
        "--demo-margin": 0.0,
        "--start-e": 1.0,
        "--end-e": 0.01,
        "--exploration-fraction": 0.3,
        "--learning-starts": 5000,
    },
    "no-margin": {"--demo-margin": 0.0},
    "one-step": {"--n-step": 1},
    "no-repeat": {"--action-repeat": 1, "--gamma": 0.999, "--n-step": 30, "--total-timesteps": 600_000},
}
EVALUATED = ["done", "trips", "time_mean", "time_p95", "air_max_g", "return_mean", "return_p05"]
COLUMNS = (
    ["algo", "seed", "ablation"]
    + EVALUATED
    + [f"final_{c}" for c in EVALUATED]
    + ["steps_to_beat_expert", "minutes_to_beat_expert", "minutes", "env_steps", "model"]
)


@dataclass
class Args:
    algos: list[str] = field(default_factory=lambda: ["qrdqn", "iqn"])
    """the scripts to train (c51, os_c51, qrdqn, iqn, fqf)"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5, 6])
    """training seeds"""
    ablate: str | None = None
    """undo one lever of the recipe: no-flow-error, no-demos, no-margin, one-step, no-repeat"""
    eval_seed: int = 100_000
    """the first of the 100 evaluation seeds (training uses seeds near --seed, demonstrations 1,000,001 on)"""
    eval_episodes: int = 100
    """greedy episodes of the final model"""
    jobs: int = 2
    """runs at a time"""
    out_dir: str = "benchmarks/pump_start_up"
    """where the runs, their evaluations and pump_start_up.csv go"""


def flags_of(algo: str, seed: int, ablation: str | None) -> list[str]:
    flags = {**RECIPE, **SIZES[algo], **(ABLATIONS[ablation] if ablation else {}), "--seed": seed}
    words = []
    for key, value in flags.items():
        if value is not None:
            words += [key, *map(str, value if isinstance(value, list) else [value])]
    return words + ["--save-model"]


def flag_value(flags: list[str], name: str) -> str:
    return flags[flags.index(name) + 1]


def expert_returns(seeds: list[int]) -> float:
    """The expert's mean return on the plants of the given reset seeds."""
    env = gym.make(ENV_ID)
    expert = env.unwrapped.expert_policy()
    returns = []
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        expert.reset()
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(expert(obs))
            total, done = total + reward, terminated or truncated
        returns.append(total)
    env.close()
    return float(np.mean(returns))


def run_one(algo: str, seed: int, args: Args, out_dir: Path) -> dict:
    run_dir = out_dir / f"{algo}_{args.ablate or 'recipe'}_{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    command = [sys.executable, str(ROOT / "algos" / f"{algo}.py"), *flags_of(algo, seed, args.ablate)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    print("+ " + shlex.join(command), flush=True)
    start = time.time()
    with open(run_dir / "train.log", "w") as log:
        subprocess.run(command, cwd=run_dir, env=env, stdout=log, stderr=subprocess.STDOUT, check=True)
    minutes = (time.time() - start) / 60
    (model,) = (run_dir / "runs").glob(f"*/{algo}.pt")
    events = EventAccumulator(str(model.parent), size_guidance={"scalars": 0})
    events.Reload()
    greedy = events.Scalars("eval/greedy_return")
    reference = expert_returns(list(range(seed, seed + int(RECIPE["--eval-episodes"]))))
    beat = next((e for e in greedy if e.value > reference), None)
    first_wall = events.Scalars("charts/SPS")[0].wall_time if beat else None
    flags = flags_of(algo, seed, args.ablate)
    row = {"algo": algo, "seed": seed, "ablation": args.ablate or ""}
    for prefix, path in (("", model.parent / "best.pt"), ("final_", model)):
        json_path = run_dir / f"{prefix}evaluation.json"
        subprocess.run(
            [
                sys.executable,
                str(ROOT / "scripts" / "evaluate_policy.py"),
                "--model",
                str(path),
                "--algo-script",
                str(ROOT / "algos" / f"{algo}.py"),
                "--env-id",
                ENV_ID,
                "--episodes",
                str(args.eval_episodes),
                "--seed",
                str(args.eval_seed),
                "--quiet",
                "--json",
                str(json_path),
            ],
            env=env,
            check=True,
            stdout=subprocess.DEVNULL,
        )
        result = json.loads(json_path.read_text())
        result["air_max_g"] = None if result["air_max"] is None else 1000 * result["air_max"]
        row.update({prefix + c: result[c] for c in EVALUATED})
    repeat, decisions = int(flag_value(flags, "--action-repeat")), int(flag_value(flags, "--total-timesteps"))
    return {
        **row,
        "steps_to_beat_expert": beat.step * repeat if beat else None,
        "minutes_to_beat_expert": (beat.wall_time - first_wall) / 60 if beat else None,
        "minutes": minutes,
        "env_steps": decisions * repeat,
        "model": str(model.parent / "best.pt"),
    }


def fmt(value) -> str:
    if value is None:
        return "-"
    return f"{value:.1f}" if isinstance(value, float) else str(value)


def main(args: Args) -> Path:
    unknown = [a for a in args.algos if a not in SIZES]
    if unknown:
        raise SystemExit(f"error: unknown --algos {unknown}; the scripts are {list(SIZES)}")
    if args.ablate is not None and args.ablate not in ABLATIONS:
        raise SystemExit(f"error: unknown --ablate {args.ablate!r}; choose from {list(ABLATIONS)}")
    out_dir = Path(args.out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "pump_start_up.csv"
    new_file = not csv_path.exists()
    jobs = [(algo, seed) for seed in args.seeds for algo in args.algos]
    with ThreadPoolExecutor(args.jobs) as pool, open(csv_path, "a", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        if new_file:
            writer.writeheader()
        print(" | ".join(COLUMNS[:-1]))
        for row in pool.map(lambda job: run_one(*job, args, out_dir), jobs):
            writer.writerow(row)
            f.flush()  # every finished run is kept, whatever happens to the next
            print(" | ".join(fmt(row[c]) for c in COLUMNS[:-1]), flush=True)
    print(f"wrote {csv_path}")
    return csv_path


if __name__ == "__main__":
    main(tyro.cli(Args))
