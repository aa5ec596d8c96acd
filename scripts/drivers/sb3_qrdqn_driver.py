"""Time SB3-contrib's QRDQN on one environment; run by scripts/benchmarks/benchmark_training.py in the
virtual environment it builds under .bench/sb3 (stable-baselines3 is no dependency of ours).

Prints one JSON line: {"sps": environment steps per second of model.learn}.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the project's envs, registered on import
from sb3_contrib import QRDQN  # noqa: E402

import envs  # noqa: E402, F401

parser = argparse.ArgumentParser()
parser.add_argument("--env-id", required=True)
parser.add_argument("--total-timesteps", type=int, required=True)
parser.add_argument("--learning-starts", type=int, required=True)
parser.add_argument("--seed", type=int, default=1)
args = parser.parse_args()
torch.set_num_threads(1)

# Table 7.1's QR-DQN settings, and the network of algos/qrdqn.py (SB3's default: 64 x 64)
model = QRDQN(
    "MlpPolicy",
    args.env_id,
    learning_rate=5e-4,
    buffer_size=122_880,
    learning_starts=args.learning_starts,
    batch_size=1024,
    tau=1.0,
    gamma=0.9995,
    train_freq=8,
    gradient_steps=1,
    target_update_interval=10_000,
    exploration_fraction=0.8,
    exploration_initial_eps=0.4,
    exploration_final_eps=0.0,
    policy_kwargs={"n_quantiles": 100, "net_arch": [64, 64]},
    seed=args.seed,
    device="cpu",
    verbose=0,
)
start = time.perf_counter()
model.learn(total_timesteps=args.total_timesteps)
print(json.dumps({"sps": args.total_timesteps / (time.perf_counter() - start)}))
