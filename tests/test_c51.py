"""Tests of algos/c51.py: the projection's maths, the collection loop, flag checks, end-to-end runs, learning."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

SCRIPT = Path(__file__).resolve().parents[1] / "algos" / "c51.py"
spec = importlib.util.spec_from_file_location("algos_c51", SCRIPT)
c51 = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = c51
spec.loader.exec_module(c51)

CLEANRL_TAGS = {
    "charts/episodic_return",
    "charts/episodic_length",
    "charts/SPS",
    "charts/epsilon",
    "losses/loss",
    "losses/q_values",
    "eval/episodic_return",
}
HISTOGRAM_TAG = "distributions/start_state_return"
ENV_IDS = ["CartPole-v1", "BlowOut-v0", "PumpStartUp-v0"]


def run_script(cwd: Path, *flags: str, timeout: float = 300) -> subprocess.CompletedProcess:
    # one intra-op thread: with small tensors on a shared 2-core CI machine more threads only wait on each other
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, str(SCRIPT), *flags], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout
    )


def read_events(tmp_path: Path) -> tuple[Path, EventAccumulator]:
    (run_dir,) = (tmp_path / "runs").iterdir()
    events = EventAccumulator(str(run_dir), size_guidance={"scalars": 0, "histograms": 0})
    events.Reload()
    return run_dir, events


# --- the Cramér projection (thesis eq. 13) and the C51 target ---------------------------------

ATOMS = torch.linspace(-10.0, 10.0, 21, dtype=torch.float64)  # spacing 1


def test_projection_keeps_mass_and_mean_inside_support():
    """Lemma 1: for targets in [z_1, z_N] the projection keeps total mass 1 and the mean."""
    generator = torch.Generator().manual_seed(0)
    values = torch.rand(64, 30, generator=generator, dtype=torch.float64) * 20 - 10
    values[:, :10] = ATOMS[torch.randint(0, len(ATOMS), (64, 10), generator=generator)]  # exactly on atoms, ends included
    probs = torch.softmax(torch.randn(64, 30, generator=generator, dtype=torch.float64), dim=1)
    target = c51.project(values, probs, ATOMS)
    assert (target >= 0).all()
    torch.testing.assert_close(target.sum(1), torch.ones(64, dtype=torch.float64))
    torch.testing.assert_close((target * ATOMS).sum(1), (probs * values).sum(1))


@pytest.mark.parametrize("atom", [0, 1, 10, 19, 20])
def test_projection_of_a_target_on_an_atom_keeps_all_its_mass_there(atom):
    """The l == u case: b is an integer, and no mass may be lost or moved off the atom."""
    target = c51.project(ATOMS[atom].reshape(1, 1), torch.ones(1, 1, dtype=torch.float64), ATOMS)
    torch.testing.assert_close(target[0], torch.nn.functional.one_hot(torch.tensor(atom), len(ATOMS)).double())


def test_projection_between_two_atoms_splits_by_distance():
    target = c51.project(torch.tensor([[2.25]], dtype=torch.float64), torch.ones(1, 1, dtype=torch.float64), ATOMS)
    assert target[0, 12] == pytest.approx(0.75) and target[0, 13] == pytest.approx(0.25)
    assert target.sum() == pytest.approx(1.0)


def test_projection_clips_targets_outside_the_support_to_the_end_atoms():
    values = torch.tensor([[-50.0, -10.5], [10.01, 1e6], [-30.0, 30.0]], dtype=torch.float64)
    probs = torch.tensor([[0.3, 0.7], [0.6, 0.4], [0.5, 0.5]], dtype=torch.float64)
    target = c51.project(values, probs, ATOMS)
    torch.testing.assert_close(target.sum(1), torch.ones(3, dtype=torch.float64))
    assert target[0, 0] == pytest.approx(1.0)
    assert target[1, -1] == pytest.approx(1.0)
    assert target[2, 0] == pytest.approx(0.5) and target[2, -1] == pytest.approx(0.5)


def test_target_is_the_projected_shifted_next_distribution():
    generator = torch.Generator().manual_seed(1)
    next_probs = torch.softmax(torch.randn(8, len(ATOMS), generator=generator, dtype=torch.float64), dim=1)
    rewards = torch.rand(8, generator=generator, dtype=torch.float64) - 0.5
    terminations = torch.tensor([0, 0, 0, 0, 1, 1, 0, 1], dtype=torch.float64)
    target = c51.target_distribution(rewards, terminations, next_probs, ATOMS, gamma=0.9)
    torch.testing.assert_close(target.sum(1), torch.ones(8, dtype=torch.float64))
    expected_mean = rewards + 0.9 * (1 - terminations) * (next_probs * ATOMS).sum(1)  # r + γ z stays inside [-10, 10]
    torch.testing.assert_close((target * ATOMS).sum(1), expected_mean)
    # a terminal transition's target is the Dirac at r, split between the two atoms around it
    assert ((target[terminations == 1] > 0).sum(1) <= 2).all()


def test_default_support_covers_the_discounted_returns():
    """The agent bootstraps through time limits, so its returns sum rewards over 1 / (1 - gamma) steps."""
    env = gym.make("CartPole-v1")  # no reward_range: assumes rewards in [-1, 1] and warns
    with pytest.warns(UserWarning, match="--v-min/--v-max"):
        v_min, v_max = c51.default_support(env, gamma=0.99)
    assert (v_min, v_max) == pytest.approx((-100.0, 100.0))
    env.unwrapped.reward_range = (-2.0, 0.5)  # what the project's environments declare
    assert c51.default_support(env, gamma=0.9995) == pytest.approx((-4000.0, 1000.0))
    env.unwrapped.return_range = (-30.0, -1.0)  # a declared bound on the returns is tighter, and wins
    assert c51.default_support(env, gamma=0.9995) == pytest.approx((-30.0, 0.0))


# --- the collection loop: Gymnasium 1.x vector envs -------------------------------------------


class CounterEnv(gym.Env):
    """obs = [t, episode]; even episodes terminate at t = 4, odd ones are truncated by the time limit (6)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self):
        self.episode = -1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return np.array([self.t, self.episode], np.float32), {}

    def step(self, action):
        self.t += 1
        terminated = self.episode % 2 == 0 and self.t == 4
        info = {"reward_terms": {"alive": 1.0, "bonus": 0.5}}
        return np.array([self.t, self.episode], np.float32), 1.0, terminated, False, info


gym.register("CounterForC51-v0", entry_point=CounterEnv, max_episode_steps=6)


def test_collection_stores_true_next_states_and_sums_reward_terms(tmp_path, monkeypatch):
    stored = []

    class RecordingBuffer(c51.ReplayBuffer):
        def add(self, obs, actions, next_obs, rewards, terminations):
            stored.append((obs.copy(), next_obs.copy(), terminations.copy()))
            super().add(obs, actions, next_obs, rewards, terminations)

    monkeypatch.setattr(c51, "ReplayBuffer", RecordingBuffer)
    monkeypatch.chdir(tmp_path)
    args = c51.Args(
        env_id="CounterForC51-v0", total_timesteps=60, num_envs=2, learning_starts=10, batch_size=8, buffer_size=64,
        n_atoms=11, v_min=-10.0, v_max=10.0, target_network_frequency=10, distribution_log_interval=20, cuda=False,
    )  # fmt: skip
    c51.main(args)

    obs, next_obs, terminations = (np.concatenate(x) for x in zip(*stored))
    assert len(obs) == 60  # every iteration stores one transition per env, none is skipped
    np.testing.assert_array_equal(next_obs[:, 0], obs[:, 0] + 1)  # never a reset observation
    np.testing.assert_array_equal(next_obs[:, 1], obs[:, 1])
    ends_by_termination = (next_obs[:, 0] == 4) & (next_obs[:, 1] % 2 == 0)
    np.testing.assert_array_equal(terminations, ends_by_termination)  # truncation at t = 6 bootstraps
    assert (next_obs[:, 0] == 6).any()

    _, events = read_events(tmp_path)
    lengths = [e.value for e in events.Scalars("charts/episodic_length")]
    assert set(lengths) == {4, 6}
    assert [e.value for e in events.Scalars("reward_terms/alive")] == lengths
    assert [e.value for e in events.Scalars("reward_terms/bonus")] == [0.5 * n for n in lengths]


# --- flag checks -------------------------------------------------------------------------------

BAD_FLAGS = [
    (["--v-min", "5", "--v-max", "5"], "--v-min (5.0) must be below --v-max (5.0)"),
    (["--n-atoms", "1"], "at least 2 atoms"),
    (["--batch-size", "256", "--buffer-size", "128"], "lower the batch size or enlarge the buffer"),
    (["--learning-starts", "1000", "--total-timesteps", "1000"], "must be below --total-timesteps"),
    (["--env-id", "Pendulum-v1"], "needs a Discrete one"),
    (["--env-id", "CartPol-v1"], "cannot make --env-id CartPol-v1"),
    (["--env-kwargs", "no_such_argument", "1"], "cannot make --env-id CartPole-v1 with --env-kwargs"),
]


@pytest.mark.parametrize("flags, message", BAD_FLAGS, ids=["v_range", "atoms", "batch", "learning_starts", "actions", "env_id", "env_kwargs"])
def test_bad_flags_stop_before_training(tmp_path, monkeypatch, flags, message):
    monkeypatch.chdir(tmp_path)
    env_flags = [] if "--env-id" in flags else ["--env-id", "CartPole-v1"]
    with pytest.raises(SystemExit) as exit_info:
        c51.main(tyro.cli(c51.Args, args=[*env_flags, *flags]))
    assert message in str(exit_info.value.code)
    assert not (tmp_path / "runs").exists()


def test_bad_flag_exits_nonzero_from_the_command_line(tmp_path):
    result = run_script(tmp_path, "--env-id", "CartPole-v1", "--n-atoms", "1")
    assert result.returncode != 0
    assert "--n-atoms is 1: a categorical support needs at least 2 atoms" in result.stderr
    assert not (tmp_path / "runs").exists()


# --- end to end: TensorBoard tags, saved model, evaluation ------------------------------------

SMOKE_FLAGS = [
    "--total-timesteps", "3000", "--learning-starts", "500", "--batch-size", "64", "--buffer-size", "3000",
    "--target-network-frequency", "500", "--distribution-log-interval", "1000", "--save-model", "--eval-episodes", "2",
]  # fmt: skip


@pytest.mark.parametrize(
    "env_id, num_envs", [(env_id, 1) for env_id in ENV_IDS] + [("CartPole-v1", 3)], ids=ENV_IDS + ["CartPole-v1-3envs"]
)
def test_end_to_end(tmp_path, env_id, num_envs):
    result = run_script(tmp_path, "--env-id", env_id, "--num-envs", str(num_envs), *SMOKE_FLAGS)
    assert result.returncode == 0, result.stderr[-3000:]
    run_dir, events = read_events(tmp_path)

    scalars = set(events.Tags()["scalars"])
    assert CLEANRL_TAGS <= scalars
    assert len(events.Scalars("eval/episodic_return")) == 2
    if env_id != "CartPole-v1":  # the project's environments report their reward terms in info
        assert any(tag.startswith("reward_terms/") for tag in scalars)
    histograms = events.Histograms(HISTOGRAM_TAG)
    assert [h.step for h in histograms] == ([0, 999, 1998] if num_envs == 3 else [0, 1000, 2000])
    assert sum(histograms[-1].histogram_value.bucket) == pytest.approx(1.0, abs=1e-4)

    model, saved = c51.load_model(str(run_dir / "c51.pt"))
    assert saved["args"]["env_id"] == env_id and saved["args"]["v_min"] < saved["args"]["v_max"]
    obs = torch.randn(5, saved["obs_dim"])
    with torch.no_grad():
        values, weights = model.return_distribution(obs)
        q_values = model.q_values(obs)
    assert values.shape == weights.shape == (5, saved["n_actions"], saved["args"]["n_atoms"])
    assert (weights >= 0).all()
    torch.testing.assert_close(weights.sum(-1), torch.ones(5, saved["n_actions"]))
    torch.testing.assert_close(q_values, (values * weights).sum(-1))


def test_env_kwargs_reach_training_and_evaluation(tmp_path):
    """--env-kwargs go to gym.make, are saved with the model, and shape the evaluation episodes too."""
    result = run_script(
        tmp_path, "--env-id", "BlowOut-v0", "--env-kwargs", "max_episode_steps", "7", "--total-timesteps", "100",
        "--learning-starts", "50", "--batch-size", "16", "--buffer-size", "100", "--save-model", "--eval-episodes", "1",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    run_dir, events = read_events(tmp_path)
    assert {e.value for e in events.Scalars("charts/episodic_length")} == {7}
    _, saved = c51.load_model(str(run_dir / "c51.pt"))
    assert saved["args"]["env_kwargs"] == {"max_episode_steps": 7}
    eval_returns = [e.value for e in events.Scalars("eval/episodic_return")]
    assert c51.evaluate(str(run_dir / "c51.pt"), 1, seed=1) == pytest.approx(eval_returns)


# --- learning ----------------------------------------------------------------------------------


def test_learns_cartpole(tmp_path):
    """15k steps with fast CartPole settings (after RL Zoo's): 10 consecutive episodes must average 200.

    A random policy scores about 22, the maximum is 500. With these settings and seeds 1-4 C51 got
    there after 5.6k to 7.5k steps (30k-step runs, of which these 15k are an exact prefix).
    The greedy return of the final snapshot is too noisy to assert on (86 and 189 in 2 of 12 such runs).
    """
    result = run_script(
        tmp_path, "--env-id", "CartPole-v1", "--seed", "1", "--total-timesteps", "15000", "--learning-starts", "1000",
        "--batch-size", "64", "--buffer-size", "15000", "--train-frequency", "2", "--target-network-frequency", "250",
        "--gamma", "0.99", "--n-atoms", "51", "--learning-rate", "2.3e-3", "--start-e", "1", "--end-e", "0.04",
        "--exploration-fraction", "0.32",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    _, events = read_events(tmp_path)
    returns = np.array([e.value for e in events.Scalars("charts/episodic_return")])
    best_mean = np.convolve(returns, np.ones(10) / 10, mode="valid").max()
    assert best_mean >= 200, f"best 10-episode mean {best_mean:.0f}, last returns {returns[-10:]}"
