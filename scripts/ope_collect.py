"""Log episodes of a policy whose action probabilities are known: the data of off-policy evaluation.

Runs a behaviour policy (ε-greedy, softmax or greedy over a model any of the algos/ scripts
saved, uniform, the model-free ``threshold`` controller on the blow-out, or the pump start-up's
manual ``expert`` with ε-uniform noise) and writes every step, with the behaviour's
log-probability of the action it took and all FMU outputs, to a compressed ``.npz``:

    python scripts/ope_collect.py --env-id BlowOut-v0 --policy.kind threshold --policy.epsilon 0.1 --episodes 500

The same script run with the *evaluation* policy and seeds kept apart from the logged data's
(``--seed 1000000``) gives the Monte-Carlo truth that the estimators of ``scripts/ope_is.py``
and ``scripts/ope_fle.py`` are checked against.

Episode i resets with seed ``seed + i`` and draws its actions from its own generator
``default_rng((seed, i))``, so the data do not depend on ``--num-envs``; the environments run
in lock-step with one batched forward pass per step. Episodes that an FMU error cuts short are
dropped and counted; since dropping them conditions on survival and biases every estimator,
collection stops with an error when more than 1 % fail.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import numpy as np

from analysis_common import run_cli, write_csv
from ope_common import PolicySpec, collect, save


@dataclass
class Args:
    policy: PolicySpec = field(default_factory=PolicySpec)
    """the policy that acts and whose probabilities are logged"""
    env_id: str | None = None
    """the environment (default: the one the policy's model was trained on)"""
    env_kwargs: dict[str, Union[bool, int, float, str]] = field(default_factory=dict)
    """keyword arguments of gym.make (default: the model's --env-kwargs)"""
    episodes: int = 500
    """the number of episodes to log"""
    seed: int = 0
    """episode i resets with seed + i; keep the truth's seeds (e.g. 1000000) apart from the logged data's"""
    num_envs: int = 16
    """environments run in lock-step (one batched forward pass per step); the data do not depend on it"""
    log_outputs: bool = True
    """also log all FMU outputs of every step (the features FLE needs on hidden-parameter plants)"""
    out: str | None = None
    """the .npz to write (default: runs/ope/{env_id}__{policy}__{seed}.npz); a *_returns.csv goes beside it"""


def default_out(env_id: str, spec: PolicySpec, seed: int) -> Path:
    name = spec.describe().replace("(", "_").replace(")", "").replace(", ", "_").replace("=", "")
    return Path("runs/ope") / f"{env_id}__{name}__{seed}.npz"


def main(args: Args) -> Path:
    start = time.time()
    arrays, meta = collect(
        args.env_id, args.policy, args.episodes, args.seed, args.num_envs, args.env_kwargs, args.log_outputs
    )
    path = save(args.out or default_out(meta["env_id"], args.policy, args.seed), arrays, meta)
    returns = arrays["episode_return"]
    write_csv(
        path.with_name(path.stem + "_returns.csv"),
        ["episode", "seed", "return", "length"],
        zip(range(len(returns)), arrays["episode_seed"], returns, arrays["episode_length"]),
    )
    print(
        f"{meta['env_id']}, {args.policy.describe()}: {len(returns)} episodes ({meta['fmu_failures']} FMU failures "
        f"dropped), return {returns.mean():.3f} ± {returns.std(ddof=1) / np.sqrt(len(returns)):.3f} "
        f"(std {returns.std(ddof=1):.3f}), {len(arrays['reward'])} steps in {time.time() - start:.1f} s"
    )
    print(f"wrote {path}")
    return path


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
