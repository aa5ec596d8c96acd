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

import json
import math
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union

import gymnasium as gym
import numpy as np

from analysis_common import REPO, load_saved_model, run_cli, write_csv
from envs import ActionRepeat
from envs.specs import closest_matches
from ope_common import STEP_DTYPES, STEP_KEYS, Policy, PolicySpec, policy_metadata, sample_actions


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


def git_commit() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def resolve_env(spec: PolicySpec, env_id: str | None, env_kwargs: dict | None) -> tuple[str, dict, int]:
    """The environment id and keyword arguments (the ones given, else the policy's model's) and
    how many steps each decision is held: the model's --action-repeat, 1 for the others."""
    saved_args = load_saved_model(spec.model)[1]["args"] if spec.model else {}
    env_id = env_id or saved_args.get("env_id")
    if env_id is None:
        raise SystemExit(f"error: a {spec.kind} policy has no model to take the environment from: give --env-id")
    if env_id not in gym.registry:
        raise SystemExit(f"error: unknown environment id {env_id!r}{closest_matches(env_id, list(gym.registry))}")
    kwargs = dict(env_kwargs if env_kwargs else saved_args.get("env_kwargs", {}))
    return env_id, kwargs, int(saved_args.get("action_repeat", 1))


def horizon(env: gym.Env, action_repeat: int) -> int | None:
    """The most decisions an episode can have: the time limit, or an environment's own end (the
    pump start-up's ``episode_steps``), over the action repeat. The per-decision bound needs it
    fixed, not read off the data."""
    steps = env.spec.max_episode_steps if env.spec is not None else None
    steps = steps if steps is not None else getattr(env.unwrapped, "episode_steps", None)
    return None if steps is None else math.ceil(steps / action_repeat)


def collect(
    env_id: str | None,
    spec: PolicySpec,
    episodes: int,
    seed: int = 0,
    num_envs: int = 16,
    env_kwargs: dict | None = None,
    log_outputs: bool = True,
) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)`` of ``episodes`` logged episodes (the file format of this script)."""
    if episodes < 1 or num_envs < 1:
        raise SystemExit(f"error: --episodes and --num-envs must be >= 1, got {episodes} and {num_envs}")
    spec.check("--policy")
    env_id, env_kwargs, action_repeat = resolve_env(spec, env_id, env_kwargs)
    try:
        envs = [gym.make(env_id, **env_kwargs) for _ in range(min(num_envs, episodes))]
    except TypeError as error:
        raise SystemExit(f"error: cannot make {env_id} with --env-kwargs {env_kwargs}: {error}") from None
    if action_repeat > 1:  # as the model was trained: each decision held for that many steps
        envs = [ActionRepeat(env, action_repeat) for env in envs]
    if not isinstance(envs[0].action_space, gym.spaces.Discrete):
        raise SystemExit(
            f"error: {env_id} has action space {envs[0].action_space}; off-policy evaluation here needs discrete actions"
        )
    policy = Policy(spec, env_id, envs[0])
    steps: dict[str, list] = {key: [] for key in (*STEP_KEYS, "outputs", "next_outputs")}
    output_names: list[str] = []
    finished: dict[int, tuple[float, int]] = {}
    failures = 0
    # per slot: the episode it runs, that episode's generator, the step, its observation and outputs
    slots: list[dict] = []
    next_episode = 0

    def start(slot: int) -> dict | None:
        nonlocal next_episode
        if next_episode >= episodes:
            return None
        index, next_episode = next_episode, next_episode + 1
        obs, info = envs[slot].reset(seed=seed + index)
        policy.reset(slot, envs[slot])
        return {
            "episode": index,
            "rng": np.random.default_rng((seed, index)),
            "t": 0,
            "obs": obs,
            "outputs": info.get("outputs", {}),
            "return": 0.0,
            "steps": {key: [] for key in steps},
        }

    def outputs_row(outputs: dict) -> list[float]:
        if not output_names:
            output_names.extend(outputs)
        return [float(outputs.get(name, np.nan)) for name in output_names]

    slots = [start(i) for i in range(len(envs))]
    while any(slots):
        active = [i for i, s in enumerate(slots) if s is not None]
        obs = np.stack([slots[i]["obs"] for i in active]).astype(np.float32)
        log_probs = policy.log_probs(obs, active)
        actions = sample_actions(log_probs, np.array([slots[i]["rng"].random() for i in active]))
        probs = np.exp(log_probs).astype(np.float32)
        for row, i in enumerate(active):
            s, action = slots[i], int(actions[row])
            next_obs, reward, terminated, truncated, info = envs[i].step(action)
            if "fmu_error" in info:  # cut short: dropped, counted
                failures += 1
                slots[i] = start(i)
                continue
            record = s["steps"]
            for key, value in (
                ("obs", obs[row]),
                ("next_obs", np.asarray(next_obs, dtype=np.float32)),
                ("action", action),
                ("reward", float(reward)),
                ("terminated", terminated),
                ("truncated", truncated),
                ("episode", s["episode"]),
                ("t", s["t"]),
                ("behaviour_logp", log_probs[row, action]),
                ("behaviour_probs", probs[row]),
            ):
                record[key].append(value)
            if log_outputs:
                record["outputs"].append(outputs_row(s["outputs"]))
                record["next_outputs"].append(outputs_row(info.get("outputs", {})))
            s["return"] += float(reward)
            s["t"] += 1
            s["obs"], s["outputs"] = next_obs, info.get("outputs", {})
            if terminated or truncated:
                for key, values in record.items():
                    steps[key].extend(values)
                finished[s["episode"]] = (s["return"], s["t"])
                slots[i] = start(i)
    for env in envs:
        env.close()
    if failures > 0.01 * (failures + len(finished)):
        raise SystemExit(
            f"error: {failures} of {failures + len(finished)} episodes ended in an FMU error; dropping more "
            "than 1 % would bias every estimator (it keeps only the episodes that survived)"
        )
    arrays = {key: np.array(steps[key], dtype=dtype) for key, dtype in STEP_DTYPES.items()}
    kept = sorted(finished)
    arrays["episode_seed"] = np.array([seed + i for i in kept], dtype=np.int64)
    arrays["episode_return"] = np.array([finished[i][0] for i in kept], dtype=np.float64)
    arrays["episode_length"] = np.array([finished[i][1] for i in kept], dtype=np.int32)
    if log_outputs and output_names:
        arrays["outputs"] = np.array(steps["outputs"], dtype=np.float32)
        arrays["next_outputs"] = np.array(steps["next_outputs"], dtype=np.float32)
        arrays["output_names"] = np.array(output_names)
    unwrapped = envs[0].unwrapped
    reward_range = getattr(unwrapped, "reward_range", None)
    return_range = getattr(unwrapped, "return_range", None)
    meta = {
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "policy": policy_metadata(spec),
        "seed": seed,
        "reward_range": [float(v) for v in reward_range] if reward_range is not None else None,
        "return_range": [float(v) for v in return_range] if return_range is not None else None,
        "max_episode_steps": horizon(envs[0], action_repeat),
        "action_repeat": action_repeat,
        "n_actions": policy.n_actions,
        "fmu_failures": failures,
        "git_commit": git_commit(),
    }
    return arrays, meta


def save(path: str | Path, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)
    return path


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
