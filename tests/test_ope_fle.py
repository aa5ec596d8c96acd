"""Fitted Likelihood Estimation (scripts/ope_fle.py): on a toy chain with an exactly known return
distribution, on the deterministic blow-out, end to end from the command line, and its messages."""

import csv
import itertools
import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import scipy.integrate
import scipy.stats
import torch

from conftest import load_script

REPO = Path(__file__).resolve().parents[1]

fle = load_script("scripts/ope_fle.py")
ope = load_script("scripts/ope_common.py")

# one torch thread per run: the tiny networks are slower with two on a busy two-core machine
SUBPROCESS_ENV = dict(os.environ, OMP_NUM_THREADS="1")

# --- the toy chain: two states, the action is the next state, Gaussian rewards -------------------

HORIZON = 5
REWARD_MEANS = np.array([[0.0, 0.5], [0.25, -0.25]])  # [state, action]
REWARD_STD = 0.1
EVAL_PROB_OF_ACTION_1 = np.array([0.7, 0.4])  # pi_e(a = 1 | s), a fixed stochastic policy


def toy_eval_log_probs(obs: np.ndarray) -> np.ndarray:
    p1 = EVAL_PROB_OF_ACTION_1[obs.argmax(1)]
    return np.log(np.stack([1 - p1, p1], axis=1))


def toy_data(episodes: int, seed: int) -> dict[str, np.ndarray]:
    """Episodes of the uniform behaviour policy from state 0, in the flat step format of ope_collect."""
    rng = np.random.default_rng(seed)
    state = np.zeros(episodes, dtype=np.int64)
    steps = []
    for t in range(HORIZON):
        action = rng.integers(0, 2, episodes)
        reward = rng.normal(REWARD_MEANS[state, action], REWARD_STD)
        steps.append((state, action, reward, np.full(episodes, t)))
        state = action
    state, action, reward, t = (np.stack(parts, axis=1).ravel() for parts in zip(*steps))
    next_state = action
    one_hot = np.eye(2, dtype=np.float32)
    n = len(state)
    return {
        "obs": one_hot[state],
        "next_obs": one_hot[next_state],
        "action": action,
        "reward": reward,
        "terminated": np.zeros(n, bool),
        "truncated": t == HORIZON - 1,
        "episode": np.repeat(np.arange(episodes), HORIZON).astype(np.int32),
        "t": t.astype(np.int32),
        "behaviour_logp": np.full(n, np.log(0.5)),
        "behaviour_probs": np.full((n, 2), 0.5, np.float32),
    }


def toy_return_mixture() -> tuple[np.ndarray, np.ndarray, float]:
    """pi_e's exact return distribution from state 0: (weights, means) of its Gaussians, and their std."""
    weights, means = [], []
    for actions in itertools.product((0, 1), repeat=HORIZON):
        states = (0, *actions[:-1])
        p1 = EVAL_PROB_OF_ACTION_1[list(states)]
        weights.append(np.prod(np.where(np.array(actions) == 1, p1, 1 - p1)))
        means.append(REWARD_MEANS[list(states), list(actions)].sum())
    return np.array(weights), np.array(means), REWARD_STD * np.sqrt(HORIZON)


@pytest.mark.parametrize("model", ["gmm", "categorical"])
def test_fle_recovers_the_exact_return_mixture_of_a_toy_chain(model):
    torch.set_num_threads(1)
    weights, means, std = toy_return_mixture()
    data = toy_data(4000, seed=0)
    result = fle.fit(data, toy_eval_log_probs, model=model, samples=20000, seed=0)
    # W1 is the integral of |F_fle - F_exact|; the exact mixture has unbounded support, so its
    # range is the span of its 0.1 % and 99.9 % quantiles
    grid = np.linspace(means.min() - 6 * std, means.max() + 6 * std, 20001)
    exact_cdf = (weights[:, None] * scipy.stats.norm.cdf((grid[None] - means[:, None]) / std)).sum(0)
    fle_cdf = np.searchsorted(np.sort(result.samples), grid, side="right") / len(result.samples)
    w1 = scipy.integrate.trapezoid(np.abs(fle_cdf - exact_cdf), grid)
    low, high = grid[np.searchsorted(exact_cdf, 0.001)], grid[np.searchsorted(exact_cdf, 0.999)]
    exact_mean = float(weights @ means)
    print(
        f"toy chain, {model}: W1 {w1:.4f} (range {high - low:.3f}), mean {result.samples.mean():.4f} "
        f"against {exact_mean:.4f}, {result.seconds:.1f} s"
    )
    assert w1 <= 0.05 * (high - low)
    assert abs(result.samples.mean() - exact_mean) <= 0.02
    # V^_0 at the start state, for the doubly robust estimators, is the same mean
    assert np.allclose(result.v[data["t"] == 0], exact_mean, atol=0.02)


# --- the deterministic blow-out -------------------------------------------------------------


def test_fle_of_a_deterministic_policy_on_the_deterministic_plant_is_a_dirac():
    """Without exploration the threshold policy always earns the same return on BlowOut-v0 (49.18);
    most steps have |r| >= 0.2, so a step dropped or counted twice would show."""
    torch.set_num_threads(1)
    spec = fle.PolicySpec(kind="threshold", epsilon=0.0)
    data, _ = ope.collect("BlowOut-v0", spec, 20)
    assert np.ptp(data["episode_return"]) == 0
    true_return = data["episode_return"][0]
    env = gym.make("BlowOut-v0")
    policy = fle.Policy(spec, "BlowOut-v0", env, "--eval")
    env.close()
    result = fle.fit(data, policy.log_probs, seed=0)
    print(
        f"deterministic blow-out: mean - G = {result.samples.mean() - true_return:.2g}, std {result.samples.std():.2g}, "
        f"{result.seconds:.1f} s"
    )
    assert abs(result.samples.mean() - true_return) <= 0.05
    assert result.samples.std() <= 0.05
    assert np.allclose(result.v[data["t"] == 0], true_return, atol=0.05)
    np.testing.assert_array_equal(fle.fit(data, policy.log_probs, seed=0).samples, result.samples)  # seeded


# --- the command line and its messages ------------------------------------------------------

BLOW_OUT_MODEL = REPO / "models/blow_out_qrdqn.pt"


def read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def test_fle_from_the_command_line(tmp_path):
    softmax = ["--policy.kind", "softmax", "--policy.model", str(BLOW_OUT_MODEL), "--policy.temperature", "1"]
    for name, seed in (("behaviour", "0"), ("truth", "1000000")):
        collected = subprocess.run(
            [
                sys.executable,
                str(REPO / "scripts/ope_collect.py"),
                *softmax,
                "--episodes",
                "20",
                "--seed",
                seed,
                "--out",
                str(tmp_path / f"{name}.npz"),
            ],
            capture_output=True,
            text=True,
            timeout=300,
            env=SUBPROCESS_ENV,
        )
        assert collected.returncode == 0, collected.stderr[-3000:]
    flags = [
        "--data",
        str(tmp_path / "behaviour.npz"),
        "--eval.kind",
        "softmax",
        "--eval.model",
        str(BLOW_OUT_MODEL),
        "--truth",
        str(tmp_path / "truth.npz"),
        "--epochs",
        "2",
        "--samples",
        "2000",
        "--bootstrap",
        "2",
        "--fle-state",
        "outputs",
        "--tensorboard",
        "--out-dir",
        str(tmp_path / "fle"),
    ]
    estimated = subprocess.run(
        [sys.executable, str(REPO / "scripts/ope_fle.py"), *flags],
        capture_output=True,
        text=True,
        timeout=300,
        env=SUBPROCESS_ENV,
    )
    assert estimated.returncode == 0, estimated.stderr[-3000:]
    assert "W1" in estimated.stdout

    columns, rows = read_csv(tmp_path / "fle/ope_fle.csv")
    assert columns == ["source", "index", "value", "weight"]
    assert sum(r["source"] == "fle" for r in rows) >= 2000 and sum(r["source"] == "true" for r in rows) == 20
    columns, rows = read_csv(tmp_path / "fle/ope_fle_summary.csv")
    assert columns == fle.SUMMARY_COLUMNS
    assert [r["source"] for r in rows] == ["fle", "true", "bootstrap_std"]
    assert all(np.isfinite(float(rows[0][c])) for c in ("mean", "std", "q05", "cvar_0.1", "w1", "w1_rel", "ks"))
    assert float(rows[0]["q05"]) >= float(rows[0]["cvar_0.1"])
    assert (tmp_path / "fle/ope_fle.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert list((tmp_path / "fle/tensorboard").glob("events.out.tfevents.*"))
    arrays, _ = fle.load_data(tmp_path / "behaviour.npz")
    with np.load(tmp_path / "fle/fle_values.npz") as values:
        assert values["q"].shape == values["v"].shape == arrays["reward"].shape
        np.testing.assert_array_equal(values["t"], arrays["t"])


@pytest.fixture(scope="module")
def small_data(tmp_path_factory) -> Path:
    """Two threshold episodes of BlowOut-v0, without the FMU outputs."""
    path = tmp_path_factory.mktemp("fle_data") / "two.npz"
    return ope.save(path, *ope.collect("BlowOut-v0", fle.PolicySpec(kind="threshold"), 2, log_outputs=False))


PUMP_MODEL = REPO / "models/pump_start_up_qrdqn.pt"


@pytest.mark.parametrize(
    "changes, message",
    [
        pytest.param({"eval": fle.PolicySpec(kind="expert")}, "--eval.kind expert is stateful", id="expert_eval"),
        pytest.param({"fle_state": "outputs"}, "--fle-state outputs needs the FMU outputs", id="no_outputs"),
        pytest.param(
            {"eval": fle.PolicySpec(kind="greedy", model=str(PUMP_MODEL))},
            "but BlowOut-v0 has observation space",
            id="model_does_not_fit",
        ),
        pytest.param({"components": 0}, "--components must be at least 1, not 0", id="components"),
        pytest.param({"bins": 1}, "--bins must be at least 2, not 1", id="bins"),
        pytest.param({"epochs": 0}, "--epochs must be at least 1, not 0", id="epochs"),
        pytest.param({"samples_per_transition": 0}, "--samples-per-transition must be at least 1, not 0", id="samples"),
        pytest.param({"gamma": 0.0}, "--gamma must lie in (0, 1], not 0.0", id="gamma"),
    ],
)
def test_bad_inputs_stop_with_a_message(small_data, tmp_path, changes, message):
    args = fle.Args(data=str(small_data), eval=fle.PolicySpec(kind="uniform"), out_dir=str(tmp_path))
    for name, value in changes.items():
        setattr(args, name, value)
    with pytest.raises(SystemExit, match=re.escape(message)):
        fle.main(args)
