"""FMU instances in worker processes: how steps per second scale with `--num-envs` where a step is slow.

Real exports cost far more a step than our C models (a Simulink Compiler export tried here: about 0.5 ms; a plant
with a fine solver step: milliseconds). This benchmark makes such FMUs out of the pump start-up model by refining its
integration substep (``--env-kwargs internal_step``), measures what a step then costs in this process, and times,
for each substep and each instance count N:

1. the environments alone: random actions, one instance in this process (N = 1) or N in worker processes of their
   own (``PUMPTURBINE_ENV_WORKERS=1``: workers whatever a step costs), steps per second over `--seconds`;
2. training: ``algos/qrdqn.py`` on those environments with ``--num-envs N`` and ``--action-repeat 3`` (the
   pump recipe's: three FMU steps a decision), one torch thread, its final ``charts/SPS`` (decisions a second).

The ratios are against N = 1 of the same substep. It writes ``benchmarks/workers/<machine>.json``.

    python scripts/benchmarks/benchmark_workers.py
    python scripts/benchmarks/benchmark_workers.py --num-envs 1 2 4 8 --machine 16-core
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from envs import make_vector_env

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Args:
    internal_steps: list[float] = field(default_factory=lambda: [0.01, 1e-4, 2e-5, 1e-5])
    """the pump model's integration substeps, s (0.01: the model as shipped; finer ones cost as real exports)"""
    num_envs: list[int] = field(default_factory=lambda: [1, 2])
    """instance counts; N > 1 runs each instance in a worker process"""
    seconds: float = 10.0
    """how long each environment-only measurement steps"""
    training_steps: int = 3_000
    """decisions of each training run (updates from step 500 on)"""
    action_repeat: int = 3
    """FMU steps a decision of the training runs (the pump recipe's 3)"""
    machine: str = "2-core"
    """the name of the results file"""


def step_cost(internal_step: float, steps: int = 200) -> float:
    """Seconds per step of one instance in this process, random actions."""
    env = gym.make("PumpStartUp-v0", internal_step=internal_step)
    env.reset(seed=0)
    env.action_space.seed(0)
    start = time.perf_counter()
    for _ in range(steps):
        *_, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    cost = (time.perf_counter() - start) / steps
    env.close()
    return cost


def env_steps_per_second(internal_step: float, num_envs: int, seconds: float) -> float:
    os.environ["PUMPTURBINE_ENV_WORKERS"] = "1"  # N > 1 in workers, whatever the step costs
    envs = make_vector_env("PumpStartUp-v0", {"internal_step": internal_step}, 1, num_envs)
    envs.reset(seed=0)
    envs.action_space.seed(0)
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        _, _, terminations, truncations, _ = envs.step(envs.action_space.sample())
        steps += num_envs
        if (terminations | truncations).any():
            envs.reset(options={"reset_mask": terminations | truncations})
    rate = steps / (time.perf_counter() - start)
    envs.close()
    return rate


def training_sps(internal_step: float, num_envs: int, steps: int, action_repeat: int) -> float:
    """The final charts/SPS (decisions a second) of a qrdqn.py run with `num_envs` instances."""
    command = [sys.executable, str(ROOT / "algos" / "qrdqn.py"), "--env-id", "PumpStartUp-v0"]
    command += ["--env-kwargs", "internal_step", str(internal_step), "--num-envs", str(num_envs)]
    command += ["--total-timesteps", str(steps), "--learning-starts", "500", "--eval-interval", "0"]
    command += ["--action-repeat", str(action_repeat)]
    environment = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT), "PUMPTURBINE_ENV_WORKERS": "1"}
    with tempfile.TemporaryDirectory() as folder:
        result = subprocess.run(command, cwd=folder, env=environment, capture_output=True, text=True)
        if result.returncode != 0:
            raise SystemExit(f"error: {' '.join(command)} failed:\n{result.stderr[-2000:]}")
        (run,) = Path(folder, "runs").iterdir()
        events = EventAccumulator(str(run))
        events.Reload()
        return events.Scalars("charts/SPS")[-1].value


def main(args: Args) -> None:
    rows = []
    print(f"{'substep (s)':>12}{'step (ms)':>11}{'N':>4}{'env steps/s':>13}{'ratio':>7}{'training SPS':>14}{'ratio':>7}")
    for internal_step in args.internal_steps:
        cost = step_cost(internal_step)
        base_env = base_training = None
        for num_envs in args.num_envs:
            env_rate = env_steps_per_second(internal_step, num_envs, args.seconds)
            train_rate = training_sps(internal_step, num_envs, args.training_steps, args.action_repeat)
            base_env, base_training = base_env or env_rate, base_training or train_rate
            row = {"internal_step": internal_step, "step_ms": 1e3 * cost, "num_envs": num_envs}
            row.update(env_steps_per_second=env_rate, env_ratio=env_rate / base_env)
            row.update(training_sps=train_rate, training_ratio=train_rate / base_training)
            rows.append(row)
            print(f"{internal_step:>12g}{1e3 * cost:>11.3f}{num_envs:>4}{env_rate:>13.0f}{row['env_ratio']:>7.2f}{train_rate:>14.0f}{row['training_ratio']:>7.2f}", flush=True)  # fmt: skip
    out = ROOT / "benchmarks" / "workers" / f"{args.machine}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cores": os.cpu_count(), "rows": rows}, indent=1) + "\n")
    print(f"written {out.relative_to(ROOT)}")


if __name__ == "__main__":
    main(tyro.cli(Args))
