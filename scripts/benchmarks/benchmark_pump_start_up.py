"""The pump start-up learnt: each algorithm and seed trained with the recipe
(``recipes/pump_start_up.toml``) on ``PumpStartUpStochastic-v0``, then judged greedily on 100
plants that training never saw, and on 100 of ``PumpStartUpNoisy-v0``.

Every run is ``python algos/<algo>.py --recipe <recipe> [ablation] [--extra-flags] --seed S
--save-model``. ``--ablate NAME`` undoes one lever of the recipe (`ABLATIONS`);
``--extra-flags "--demo-margin 1.0"`` with ``--variant NAME`` tries another one.

For every run: the greedy evaluation by ``scripts/evaluate_policy.py`` on seeds
``--eval-seed`` ... + 99 of the final model (what a user gets when the run ends) and of
``best.pt`` (done, trips, time to done mean and p95, air max, return mean and p05), the
final model on the noisy plant (done, trips), the environment steps and minutes until the
first greedy evaluation during training (seeds --seed ... + 9) that beat the expert's
return on the same plants, and the lowest share of finished start-ups in the evaluations
after it ("kept" when it stays at 90 % or more). One CSV row per run in ``--out-dir``
(``pump_start_up.csv``), the greedy evaluations and the training diagnostics of every run
in ``curves.csv``, a table on stdout. Runs go ``--jobs`` at a time, one torch thread each.

    python scripts/benchmarks/benchmark_pump_start_up.py --algos qrdqn iqn --seeds 1 2 3 4 5 6 --jobs 2
    python scripts/benchmarks/benchmark_pump_start_up.py --algos qrdqn --seeds 1 2 --ablate no-demos
    python scripts/benchmarks/benchmark_pump_start_up.py --algos iqn --seeds 2 --variant margin-fade-0.5 \
        --extra-flags="--demo-margin 1.0 --demo-margin-fade 0.5"
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import envs  # noqa: F401  (registers the project's environments)
from envs.recipes import SCRIPTS, recipe_flags

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import in_parallel, run_logged, run_script

ROOT = Path(__file__).resolve().parents[2]
RECIPE = ROOT / "recipes" / "pump_start_up.toml"
NOISY_ENV_ID = "PumpStartUpNoisy-v0"
#: one lever undone at a time: flags that override the recipe's
ABLATIONS = {
    "no-flow-error": ["--env-kwargs"],
    "no-demos": [
        "--demo-episodes", "0", "--demo-margin", "0", "--demo-batch-share", "None", "--demo-n-step", "None",
        "--start-e", "1.0", "--end-e", "0.01", "--exploration-fraction", "0.3", "--learning-starts", "5000",
    ],
    "one-step": ["--n-step", "1"],
    # a decision every FMU step, the same horizon (γ 0.998 per 0.6 s), FMU steps and updates per FMU step as the recipe
    "no-repeat": [
        "--action-repeat", "1", "--gamma", "0.99933", "--n-step", "30", "--total-timesteps", "600000",
        "--train-frequency", "12", "--target-network-frequency", "750", "--eval-interval", "30000",
    ],
    "no-stop-at-exploration": ["--n-step-cut", "none"],  # the 10-step returns run on through random actions
    "gamma-0.995": ["--gamma", "0.995"],
    "no-averaging": ["--policy-averaging", "0"],  # the same training: only the greedy policy differs
}  # fmt: skip
#: the training diagnostics kept in curves.csv, every 1,000 decisions (start_q/4: doing nothing at the start,
#: start_q/16: the expert's first command, the air valve open)
DIAGNOSTICS = [
    "eval/greedy_return",
    "eval/success_rate",
    "losses/td_loss",
    "losses/td_error",
    "losses/margin_loss",
    "losses/target_gap",
    "charts/demo_share",
    "start_q/4",
    "start_q/16",
]
CURVE_COLUMNS = ["algo", "seed", "variant", "tag", "step", "value"]
EVALUATED = ["done", "trips", "time_mean", "time_p95", "air_max_g", "return_mean", "return_p05"]
COLUMNS = (
    ["algo", "seed", "variant"]
    + [f"final_{c}" for c in EVALUATED]
    + ["noisy_done", "noisy_trips"]
    + [f"best_{c}" for c in EVALUATED]
    + ["steps_to_beat_expert", "minutes_to_beat_expert", "lowest_success_after_beat", "kept", "goals_met"]
    + ["minutes", "env_steps", "model"]
)


@dataclass
class Args:
    algos: list[str] = field(default_factory=lambda: ["qrdqn", "iqn"])
    """the scripts to train (c51, os_c51, qrdqn, iqn, fqf)"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5, 6])
    """training seeds"""
    recipe: str = str(RECIPE)
    """the recipe file every run trains from"""
    ablate: str | None = None
    """undo one lever of the recipe: no-flow-error, no-demos, one-step, no-repeat, no-stop-at-exploration"""
    extra_flags: str = ""
    """flags added to every run after the recipe's (and the ablation's), e.g. "--demo-margin 1.0" """
    variant: str | None = None
    """the name of the runs in the table (default: the ablation's, else "recipe")"""
    eval_seed: int = 100_000
    """the first of the 100 evaluation seeds (training uses seeds near --seed, demonstrations 1,000,001 on)"""
    eval_episodes: int = 100
    """greedy episodes of each judged model"""
    jobs: int = 2
    """runs at a time"""
    out_dir: str = "benchmarks/pump_start_up"
    """where the runs, their evaluations, pump_start_up.csv and curves.csv go"""


def flags_of(algo: str, seed: int, args: Args) -> list[str]:
    ablation = ABLATIONS[args.ablate] if args.ablate else []
    return ["--recipe", args.recipe, *ablation, *shlex.split(args.extra_flags), "--seed", str(seed), "--save-model"]


def expert_returns(env_id: str, seeds: list[int]) -> float:
    """The expert's mean return on the plants of the given reset seeds."""
    env = gym.make(env_id)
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


def evaluation(algo: str, model: Path, env_id: str, args: Args, json_path: Path, env: dict) -> dict:
    """evaluate_policy.py's summary of `model` on `env_id`, air in grams."""
    flags = ["--model", str(model), "--algo-script", str(ROOT / "algos" / f"{algo}.py"), "--env-id", env_id]
    flags += ["--episodes", str(args.eval_episodes), "--seed", str(args.eval_seed), "--quiet", "--json", str(json_path)]
    run_script("evaluate_policy.py", *flags, env=env)
    result = json.loads(json_path.read_text())
    result["air_max_g"] = None if result["air_max"] is None else 1000 * result["air_max"]
    return result


#: what a run may cost: FMU steps, and wall-clock minutes of training on one core, its evaluations included
MAX_ENV_STEPS, MAX_MINUTES = 600_000, 15


def meets_goals(row: dict) -> bool:
    """The goals for one run's final model: every start-up of the 100 done, no trip, at most 40 g of air and 70 s on
    average on the randomized plant; at least 98 done and no trip on the noisy one; within the run's budget."""
    final = [row[f"final_{c}"] for c in ("done", "trips", "air_max_g", "time_mean")]
    if None in final:
        return False
    done, trips, air, time_mean = final
    controller = done == 100 and trips == 0 and air <= 40 and time_mean <= 70
    noisy = row["noisy_done"] >= 98 and row["noisy_trips"] == 0
    return controller and noisy and row["env_steps"] <= MAX_ENV_STEPS and row["minutes"] <= MAX_MINUTES


def kept(beat: bool, success_rates: list[float], episodes: int) -> bool:
    """Whether a run that beat the expert finished at least 90 % of the episodes of every later evaluation
    (counted in episodes: TensorBoard stores 0.9 as 0.8999...)."""
    return beat and all(round(rate * episodes) >= 0.9 * episodes for rate in success_rates)


def run_one(algo: str, seed: int, args: Args, out_dir: Path) -> tuple[dict, list[dict]]:
    variant = args.variant or args.ablate or "recipe"
    run_dir = out_dir / f"{algo}_{variant}_{seed}"
    run_dir.mkdir(parents=True, exist_ok=True)
    flags = flags_of(algo, seed, args)
    command = [sys.executable, str(ROOT / "algos" / f"{algo}.py"), *flags]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    print("+ " + shlex.join(command), flush=True)
    code, seconds = run_logged(command, run_dir, run_dir / "train.log")
    if code != 0:
        tail = (run_dir / "train.log").read_text()[-2000:]
        raise SystemExit(f"error: {algo} seed {seed} failed (exit status {code}); the end of its log:\n{tail}")
    minutes = seconds / 60
    (model,) = (run_dir / "runs").glob(f"*/{algo}.pt")
    saved = torch.load(model, map_location="cpu", weights_only=False)["args"]  # the flags the run trained with
    events = EventAccumulator(str(model.parent), size_guidance={"scalars": 0})
    events.Reload()
    greedy = events.Scalars("eval/greedy_return")
    success = {e.step: e.value for e in events.Scalars("eval/success_rate")}
    reference = expert_returns(saved["env_id"], list(range(seed, seed + saved["eval_episodes"])))
    beat = next((e for e in greedy if e.value > reference), None)
    first_wall = events.Scalars("charts/SPS")[0].wall_time if beat else None
    after = [success[e.step] for e in greedy if beat and e.step > beat.step and e.step in success]

    row = {"algo": algo, "seed": seed, "variant": variant}
    for prefix, path, env_id in (("final_", model, saved["env_id"]), ("best_", model.parent / "best.pt", saved["env_id"])):
        result = evaluation(algo, path, env_id, args, run_dir / f"{prefix}evaluation.json", env)
        row.update({prefix + c: result[c] for c in EVALUATED})
    noisy = evaluation(algo, model, NOISY_ENV_ID, args, run_dir / "noisy_evaluation.json", env)
    row.update({"noisy_done": noisy["done"], "noisy_trips": noisy["trips"]})
    repeat = saved["action_repeat"]
    row.update(
        {
            "steps_to_beat_expert": beat.step * repeat if beat else None,
            "minutes_to_beat_expert": (beat.wall_time - first_wall) / 60 if beat else None,
            "lowest_success_after_beat": min(after) if after else None,
            "kept": kept(beat is not None, after, saved["eval_episodes"]),
            "minutes": minutes,
            "env_steps": saved["total_timesteps"] * repeat,
            "model": str(model.relative_to(out_dir)),
        }
    )
    row["goals_met"] = meets_goals(row) and row["kept"]
    curves = []
    for tag in DIAGNOSTICS:
        if tag in events.Tags()["scalars"]:
            every = 1 if tag.startswith("eval/") else 1000
            scalars = [e for e in events.Scalars(tag) if e.step % every < 100 or tag.startswith("eval/")]
            curves += [
                {"algo": algo, "seed": seed, "variant": variant, "tag": tag, "step": e.step, "value": e.value} for e in scalars
            ]
    return row, curves


def append_rows(path: Path, columns: list[str], rows: list[dict]) -> None:
    """Append to a CSV, with its header if it is new, under a lock: benchmarks running side by side into one
    --out-dir neither repeat the header nor interleave their rows."""
    with open(path, "a", newline="") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        writer = csv.DictWriter(f, fieldnames=columns)
        if f.tell() == 0:
            writer.writeheader()
        writer.writerows(rows)


def fmt(value) -> str:
    if value is None:
        return "-"
    return f"{value:.1f}" if isinstance(value, float) else str(value)


def main(args: Args) -> Path:
    unknown = [a for a in args.algos if a not in SCRIPTS]
    if unknown:
        raise SystemExit(f"error: unknown --algos {unknown}; the scripts are {list(SCRIPTS)}")
    if args.ablate is not None and args.ablate not in ABLATIONS:
        raise SystemExit(f"error: unknown --ablate {args.ablate!r}; choose from {list(ABLATIONS)}")
    for algo in args.algos:  # a bad recipe stops here, before any run
        recipe_flags(args.recipe, algo)
    out_dir = Path(args.out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path, curves_path = out_dir / "pump_start_up.csv", out_dir / "curves.csv"
    jobs = [(algo, seed) for seed in args.seeds for algo in args.algos]
    print(" | ".join(COLUMNS[:-1]))
    for row, curves in in_parallel(lambda job: run_one(*job, args, out_dir), jobs, args.jobs):
        # every finished run is kept, whatever happens to the next
        append_rows(csv_path, COLUMNS, [row])
        append_rows(curves_path, CURVE_COLUMNS, curves)
        print(" | ".join(fmt(row[c]) for c in COLUMNS[:-1]), flush=True)
    print(f"wrote {csv_path} and {curves_path}")
    return csv_path


if __name__ == "__main__":
    main(tyro.cli(Args))
