"""Tests of algos/qrdqn.py: the quantile Huber loss, the collection loop, flag checks, end-to-end runs, learning."""

import pytest
import torch

from algo_contract import (
    COMMON_BAD_FLAGS,
    ENV_IDS,
    HISTOGRAM_TAG,
    check_bad_flags,
    check_bad_resume_and_run_directory,
    check_collection,
    check_end_to_end,
    check_env_kwargs,
    check_fmu_errors_stay_out_of_the_buffer,
    check_interrupt_and_resume,
    check_kappa_end,
    check_learns,
    check_n_step_cut_off_greedy,
    check_n_step_transitions,
    check_policy_averaging,
    check_return_distribution,
    run_script,
)
from conftest import load_script

qrdqn = load_script("algos/qrdqn.py")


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


def test_collection_stores_true_next_states_and_sums_reward_terms(tmp_path, monkeypatch):
    check_collection(qrdqn, tmp_path, monkeypatch, n_quantiles=11)


def test_kappa_end_sets_the_huber_threshold_of_the_runs_last_part(tmp_path, monkeypatch):
    check_kappa_end(qrdqn, tmp_path, monkeypatch, n_quantiles=11)


def test_policy_averaging_acts_with_a_moving_average_of_the_weights(tmp_path, monkeypatch):
    check_policy_averaging(qrdqn, tmp_path, monkeypatch, n_quantiles=11)


def test_n_step_cut_off_greedy_marks_the_actions_the_averaged_network_would_not_take(tmp_path, monkeypatch):
    check_n_step_cut_off_greedy(qrdqn, tmp_path, monkeypatch, n_quantiles=11)


def test_n_step_transitions_sum_the_discounted_rewards_and_stop_at_the_episode_end(tmp_path, monkeypatch):
    check_n_step_transitions(qrdqn, tmp_path, monkeypatch, n_quantiles=11)


def test_steps_that_ended_with_an_fmu_error_stay_out_of_the_buffer(tmp_path, monkeypatch):
    check_fmu_errors_stay_out_of_the_buffer(qrdqn, tmp_path, monkeypatch, n_quantiles=11)


# --- flag checks -------------------------------------------------------------------------------

BAD_FLAGS = [
    pytest.param(["--n-quantiles", "0"], "at least 1 quantile", id="quantiles"),
    pytest.param(["--kappa-end", "0"], "--kappa-end (0.0) must be positive", id="kappa_end"),
] + COMMON_BAD_FLAGS


@pytest.mark.parametrize("flags, message", BAD_FLAGS)
def test_bad_flags_stop_before_training(tmp_path, monkeypatch, flags, message):
    check_bad_flags(qrdqn, tmp_path, monkeypatch, flags, message)


def test_bad_flag_exits_nonzero_from_the_command_line(tmp_path):
    result = run_script("qrdqn", tmp_path, "--env-id", "CartPole-v1", "--kappa-end", "-1")
    assert result.returncode != 0
    assert "--kappa-end (-1.0) must be positive" in result.stderr
    assert not (tmp_path / "runs").exists()


# --- end to end: TensorBoard tags, saved model, evaluation ------------------------------------


@pytest.mark.parametrize(
    "env_id, num_envs",
    [pytest.param(env_id, 1, id=env_id) for env_id in ENV_IDS] + [pytest.param("CartPole-v1", 3, id="CartPole-v1-3envs")],
)
def test_end_to_end(tmp_path, env_id, num_envs):
    run_dir, events = check_end_to_end("qrdqn", tmp_path, env_id, num_envs)
    assert events.Histograms(HISTOGRAM_TAG)[-1].histogram_value.num == 50  # the N = 50 quantiles, equally weighted
    model, saved = qrdqn.load_model(str(run_dir / "qrdqn.pt"))
    assert saved["args"]["env_id"] == env_id
    values, weights, q_values = check_return_distribution(model, saved, saved["args"]["n_quantiles"])
    torch.testing.assert_close(weights, torch.full_like(weights, 1 / saved["args"]["n_quantiles"]))
    torch.testing.assert_close(q_values, (values * weights).sum(-1))


def test_env_kwargs_reach_training_and_evaluation(tmp_path):
    check_env_kwargs("qrdqn", qrdqn, tmp_path)


# --- interruption, checkpoints and resumption --------------------------------------------------


def test_ctrl_c_then_sigterm_save_everything_and_the_twice_resumed_run_equals_the_run_left_alone(tmp_path):
    check_interrupt_and_resume("qrdqn", qrdqn, tmp_path)


def test_bad_checkpoint_and_unwritable_run_directory_stop_before_training(tmp_path, monkeypatch):
    check_bad_resume_and_run_directory("qrdqn", qrdqn, tmp_path, monkeypatch)


# --- learning ----------------------------------------------------------------------------------


def test_learns_cartpole(tmp_path):
    """6k steps with fast CartPole settings (after RL Zoo's): 10 consecutive episodes must average 200.

    A random policy scores about 22, the maximum is 500. With these settings seed 1 gets there after 5.0k steps
    (seeds 1-4 of 30k-step runs after 4.7k to 4.9k, before the environments stepped during the update); these 6k
    are the first 6k of those runs (ε falls over 4.8k steps as there).
    The greedy return of the final snapshot is too noisy to assert on (86 and 189 in 2 of 12 such runs).
    """
    check_learns(
        "qrdqn",
        tmp_path,
        "--seed",
        "1",
        "--total-timesteps",
        "6000",
        "--learning-starts",
        "1000",
        "--batch-size",
        "64",
        "--buffer-size",
        "15000",
        "--train-frequency",
        "2",
        "--target-network-frequency",
        "250",
        "--gamma",
        "0.99",
        "--n-quantiles",
        "10",
        "--learning-rate",
        "2.3e-3",
        "--start-e",
        "1",
        "--end-e",
        "0.04",
        "--exploration-fraction",
        "0.8",
        measure="training",
        threshold=200,
    )
