"""Tests of algos/qrdqn.py: the quantile Huber loss, the collection loop, flag checks, end-to-end runs, learning."""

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

SCRIPT = Path(__file__).resolve().parents[1] / "algos" / "qrdqn.py"
spec = importlib.util.spec_from_file_location("algos_qrdqn", SCRIPT)
qrdqn = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = qrdqn
spec.loader.exec_module(qrdqn)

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


# --- the quantile Huber loss (thesis eq. 22) --------------------------------------------------


def reference_loss(pred: torch.Tensor, target: torch.Tensor, kappa: float) -> float:
    """Eq. 22 element by element: sum over predictions i, mean over targets j, mean over the batch."""
    batch, n = pred.shape
    total = 0.0
    for b in range(batch):
        for i in range(n):
            tau = (2 * i + 1) / (2 * n)
            for j in range(target.shape[1]):
                u = float(target[b, j] - pred[b, i])
                huber = 0.5 * u**2 if abs(u) <= kappa else kappa * (abs(u) - 0.5 * kappa)
                total += abs(tau - float(u < 0)) * huber / kappa / target.shape[1]
    return total / batch


@pytest.mark.parametrize("kappa", [0.3, 1.0, 5.0])
def test_quantile_huber_loss_matches_its_definition(kappa):
    generator = torch.Generator().manual_seed(0)
    pred = torch.randn(3, 4, generator=generator, dtype=torch.float64) * 2
    target = torch.randn(3, 7, generator=generator, dtype=torch.float64) * 2
    assert qrdqn.quantile_huber_loss(pred, target, kappa).item() == pytest.approx(reference_loss(pred, target, kappa))


def test_loss_computed_in_slices_equals_the_whole_batch_formula():
    """A batch large enough to be split into several slices gives the loss of the direct formula."""
    generator = torch.Generator().manual_seed(2)
    pred = torch.randn(600, 64, generator=generator, dtype=torch.float64, requires_grad=True)
    target = torch.randn(600, 48, generator=generator, dtype=torch.float64) * 3
    tau = (torch.arange(64, dtype=torch.float64) + 0.5) / 64
    delta = target[:, None, :] - pred[:, :, None]
    huber = torch.where(delta.abs() <= 0.5, 0.5 * delta**2, 0.5 * (delta.abs() - 0.25))
    expected = ((tau[:, None] - (delta < 0).double()).abs() * huber / 0.5).sum(1).mean()
    torch.testing.assert_close(qrdqn.quantile_huber_loss(pred, target, kappa=0.5), expected)
    expected_grad = torch.autograd.grad(expected, pred)[0]
    torch.testing.assert_close(torch.autograd.grad(qrdqn.quantile_huber_loss(pred, target, 0.5), pred)[0], expected_grad)


def test_minimising_the_loss_recovers_the_quantiles_of_a_sample_set():
    """N = 4 predictions at τ̂ = 1/8, 3/8, 5/8, 7/8 against N' = 5 fixed samples: the minimiser is the
    τ̂-quantile of the samples, the ceil(τ̂ N')-th smallest (unique here, τ̂ N' is never an integer)."""
    samples = torch.tensor([[4.0, -3.0, 10.0, 0.0, 1.0], [2.0, 2.5, -1.0, 7.0, -6.0]])
    expected = torch.tensor([[-3.0, 0.0, 4.0, 10.0], [-6.0, -1.0, 2.5, 7.0]])
    pred = torch.zeros(2, 4, requires_grad=True)
    optimizer = torch.optim.Adam([pred], lr=0.1)
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=0.995)
    for _ in range(1000):
        loss = qrdqn.quantile_huber_loss(pred, samples, kappa=0.01)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        scheduler.step()
    torch.testing.assert_close(pred.detach(), expected, atol=0.05, rtol=0)


def test_loss_gradient_moves_each_quantile_by_its_own_tau():
    """Away from the targets the gradient on pred_i is -(τ̂_i - 1{target < pred}) / batch: checks the axis order."""
    pred = torch.tensor([[0.0, 0.0, 0.0, 0.0]], requires_grad=True)
    target = torch.tensor([[5.0, 6.0, 7.0]])  # all above every prediction, far beyond κ
    qrdqn.quantile_huber_loss(pred, target, kappa=1.0).backward()
    torch.testing.assert_close(pred.grad, -torch.tensor([[1 / 8, 3 / 8, 5 / 8, 7 / 8]]))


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


gym.register("CounterForQRDQN-v0", entry_point=CounterEnv, max_episode_steps=6)


def test_collection_stores_true_next_states_and_sums_reward_terms(tmp_path, monkeypatch):
    stored = []

    class RecordingBuffer(qrdqn.ReplayBuffer):
        def add(self, obs, actions, next_obs, rewards, terminations):
            stored.append((obs.copy(), next_obs.copy(), terminations.copy()))
            super().add(obs, actions, next_obs, rewards, terminations)

    monkeypatch.setattr(qrdqn, "ReplayBuffer", RecordingBuffer)
    monkeypatch.chdir(tmp_path)
    args = qrdqn.Args(
        env_id="CounterForQRDQN-v0", total_timesteps=60, num_envs=2, learning_starts=10, batch_size=8, buffer_size=64,
        n_quantiles=11, target_network_frequency=10, distribution_log_interval=20, cuda=False,
    )  # fmt: skip
    qrdqn.main(args)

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
    (["--n-quantiles", "0"], "at least 1 quantile"),
    (["--kappa", "0"], "--kappa (0.0) must be positive"),
    (["--tau", "1.5"], "--tau (1.5) must lie in (0, 1]"),
    (["--batch-size", "256", "--buffer-size", "128"], "lower the batch size or enlarge the buffer"),
    (["--learning-starts", "1000", "--total-timesteps", "1000"], "must be below --total-timesteps"),
    (["--env-id", "Pendulum-v1"], "needs a Discrete one"),
    (["--env-id", "CartPol-v1"], "cannot make --env-id CartPol-v1"),
    (["--env-kwargs", "no_such_argument", "1"], "cannot make --env-id CartPole-v1 with --env-kwargs"),
]


@pytest.mark.parametrize("flags, message", BAD_FLAGS, ids=["quantiles", "kappa", "tau", "batch", "learning_starts", "actions", "env_id", "env_kwargs"])
def test_bad_flags_stop_before_training(tmp_path, monkeypatch, flags, message):
    monkeypatch.chdir(tmp_path)
    env_flags = [] if "--env-id" in flags else ["--env-id", "CartPole-v1"]
    with pytest.raises(SystemExit) as exit_info:
        qrdqn.main(tyro.cli(qrdqn.Args, args=[*env_flags, *flags]))
    assert message in str(exit_info.value.code)
    assert not (tmp_path / "runs").exists()


def test_bad_flag_exits_nonzero_from_the_command_line(tmp_path):
    result = run_script(tmp_path, "--env-id", "CartPole-v1", "--kappa", "-1")
    assert result.returncode != 0
    assert "--kappa (-1.0) must be positive" in result.stderr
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
    assert histograms[-1].histogram_value.num == 100  # the N quantiles, equally weighted

    model, saved = qrdqn.load_model(str(run_dir / "qrdqn.pt"))
    assert saved["args"]["env_id"] == env_id
    obs = torch.randn(5, saved["obs_dim"])
    with torch.no_grad():
        values, weights = model.return_distribution(obs)
        q_values = model.q_values(obs)
    assert values.shape == weights.shape == (5, saved["n_actions"], saved["args"]["n_quantiles"])
    torch.testing.assert_close(weights, torch.full_like(weights, 1 / saved["args"]["n_quantiles"]))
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
    _, saved = qrdqn.load_model(str(run_dir / "qrdqn.pt"))
    assert saved["args"]["env_kwargs"] == {"max_episode_steps": 7}
    eval_returns = [e.value for e in events.Scalars("eval/episodic_return")]
    assert qrdqn.evaluate(str(run_dir / "qrdqn.pt"), 1, seed=1) == pytest.approx(eval_returns)


# --- learning ----------------------------------------------------------------------------------


def test_learns_cartpole(tmp_path):
    """15k steps with fast CartPole settings (after RL Zoo's): 10 consecutive episodes must average 200.

    A random policy scores about 22, the maximum is 500. With these settings and seeds 1-4 QR-DQN got
    there after 4.7k to 4.9k steps (30k-step runs, of which these 15k are an exact prefix).
    The greedy return of the final snapshot is too noisy to assert on (86 and 189 in 2 of 12 such runs).
    """
    result = run_script(
        tmp_path, "--env-id", "CartPole-v1", "--seed", "1", "--total-timesteps", "15000", "--learning-starts", "1000",
        "--batch-size", "64", "--buffer-size", "15000", "--train-frequency", "2", "--target-network-frequency", "250",
        "--gamma", "0.99", "--n-quantiles", "10", "--learning-rate", "2.3e-3", "--start-e", "1", "--end-e", "0.04",
        "--exploration-fraction", "0.32",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    _, events = read_events(tmp_path)
    returns = np.array([e.value for e in events.Scalars("charts/episodic_return")])
    best_mean = np.convolve(returns, np.ones(10) / 10, mode="valid").max()
    assert best_mean >= 200, f"best 10-episode mean {best_mean:.0f}, last returns {returns[-10:]}"
