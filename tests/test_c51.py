"""Tests of algos/c51.py, and of what algos/os_c51.py shares with it: the projection, the support, the collection
loop, flag checks, end-to-end runs; C51's own target and learning."""

import gymnasium as gym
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
    check_learns,
    check_n_step_cut_off_greedy,
    check_n_step_transitions,
    check_policy_averaging,
    check_return_distribution,
    run_script,
)
from conftest import load_script
from envs import return_bounds

c51 = load_script("algos/c51.py")
os_c51 = load_script("algos/os_c51.py")


@pytest.fixture(params=["c51", "os_c51"])
def categorical(request):
    """The two categorical scripts each carry their own projection and support: both are tested here."""
    return {"c51": c51, "os_c51": os_c51}[request.param]


# --- the Cramér projection (thesis eq. 13) and the C51 target ---------------------------------

ATOMS = torch.linspace(-10.0, 10.0, 21, dtype=torch.float64)  # spacing 1


def test_projection_keeps_mass_and_mean_inside_support(categorical):
    """Lemma 1: for targets in [z_1, z_N] the projection keeps total mass 1 and the mean."""
    generator = torch.Generator().manual_seed(0)
    values = torch.rand(64, 30, generator=generator, dtype=torch.float64) * 20 - 10
    values[:, :10] = ATOMS[torch.randint(0, len(ATOMS), (64, 10), generator=generator)]  # exactly on atoms, ends included
    probs = torch.softmax(torch.randn(64, 30, generator=generator, dtype=torch.float64), dim=1)
    target = categorical.project(values, probs, ATOMS)
    assert (target >= 0).all()
    torch.testing.assert_close(target.sum(1), torch.ones(64, dtype=torch.float64))
    torch.testing.assert_close((target * ATOMS).sum(1), (probs * values).sum(1))


@pytest.mark.parametrize("atom", [0, 1, 10, 19, 20])
def test_projection_of_a_target_on_an_atom_keeps_all_its_mass_there(categorical, atom):
    """The l == u case: b is an integer, and no mass may be lost or moved off the atom."""
    target = categorical.project(ATOMS[atom].reshape(1, 1), torch.ones(1, 1, dtype=torch.float64), ATOMS)
    torch.testing.assert_close(target[0], torch.nn.functional.one_hot(torch.tensor(atom), len(ATOMS)).double())


def test_projection_between_two_atoms_splits_by_distance(categorical):
    target = categorical.project(torch.tensor([[2.25]], dtype=torch.float64), torch.ones(1, 1, dtype=torch.float64), ATOMS)
    assert target[0, 12] == pytest.approx(0.75) and target[0, 13] == pytest.approx(0.25)
    assert target.sum() == pytest.approx(1.0)


def test_projection_clips_targets_outside_the_support_to_the_end_atoms(categorical):
    values = torch.tensor([[-50.0, -10.5], [10.01, 1e6], [-30.0, 30.0]], dtype=torch.float64)
    probs = torch.tensor([[0.3, 0.7], [0.6, 0.4], [0.5, 0.5]], dtype=torch.float64)
    target = categorical.project(values, probs, ATOMS)
    torch.testing.assert_close(target.sum(1), torch.ones(3, dtype=torch.float64))
    assert target[0, 0] == pytest.approx(1.0)
    assert target[1, -1] == pytest.approx(1.0)
    assert target[2, 0] == pytest.approx(0.5) and target[2, -1] == pytest.approx(0.5)


def test_target_is_the_projected_shifted_next_distribution():
    generator = torch.Generator().manual_seed(1)
    next_probs = torch.softmax(torch.randn(8, len(ATOMS), generator=generator, dtype=torch.float64), dim=1)
    rewards = torch.rand(8, generator=generator, dtype=torch.float64) - 0.5
    terminations = torch.tensor([0, 0, 0, 0, 1, 1, 0, 1], dtype=torch.float64)
    target = c51.target_distribution(rewards, 0.9 * (1 - terminations), next_probs, ATOMS)
    torch.testing.assert_close(target.sum(1), torch.ones(8, dtype=torch.float64))
    expected_mean = rewards + 0.9 * (1 - terminations) * (next_probs * ATOMS).sum(1)  # r + γ z stays inside [-10, 10]
    torch.testing.assert_close((target * ATOMS).sum(1), expected_mean)
    # a terminal transition's target is the Dirac at r, split between the two atoms around it
    assert ((target[terminations == 1] > 0).sum(1) <= 2).all()


def test_the_default_support_covers_the_discounted_returns():
    """The agent bootstraps through time limits, so its returns sum rewards over 1 / (1 - gamma) steps."""
    env = gym.make("CartPole-v1")  # no reward_range: assumes rewards in [-1, 1] and warns
    with pytest.warns(UserWarning, match="--v-min/--v-max"):
        v_min, v_max = return_bounds(env, gamma=0.99)
    assert (v_min, v_max) == pytest.approx((-100.0, 100.0))
    env.unwrapped.reward_range = (-2.0, 0.5)  # what the project's environments declare
    assert return_bounds(env, gamma=0.9995) == pytest.approx((-4000.0, 1000.0))
    env.unwrapped.return_range = (-30.0, -1.0)  # a declared bound on the returns is tighter, and wins
    assert return_bounds(env, gamma=0.9995) == pytest.approx((-30.0, 0.0))


# --- the collection loop: Gymnasium 1.x vector envs -------------------------------------------


def test_collection_stores_true_next_states_and_sums_reward_terms(categorical, tmp_path, monkeypatch):
    check_collection(categorical, tmp_path, monkeypatch, n_atoms=11, v_min=-10.0, v_max=10.0)


def test_policy_averaging_acts_with_a_moving_average_of_the_weights(categorical, tmp_path, monkeypatch):
    check_policy_averaging(categorical, tmp_path, monkeypatch, n_atoms=11, v_min=-10.0, v_max=10.0)


def test_n_step_cut_off_greedy_marks_the_actions_the_averaged_network_would_not_take(categorical, tmp_path, monkeypatch):
    check_n_step_cut_off_greedy(categorical, tmp_path, monkeypatch, n_atoms=11, v_min=-10.0, v_max=10.0)


def test_n_step_transitions_sum_the_discounted_rewards_and_stop_at_the_episode_end(categorical, tmp_path, monkeypatch):
    check_n_step_transitions(categorical, tmp_path, monkeypatch, n_atoms=11, v_min=-10.0, v_max=10.0)


def test_steps_that_ended_with_an_fmu_error_stay_out_of_the_buffer(categorical, tmp_path, monkeypatch):
    check_fmu_errors_stay_out_of_the_buffer(categorical, tmp_path, monkeypatch, n_atoms=11, v_min=-10.0, v_max=10.0)


# --- flag checks -------------------------------------------------------------------------------

BAD_FLAGS = [
    pytest.param(["--v-min", "5", "--v-max", "5"], "--v-min (5.0) must be below --v-max (5.0)", id="v_range"),
    pytest.param(["--n-atoms", "1"], "at least 2 atoms", id="atoms"),
] + COMMON_BAD_FLAGS


@pytest.mark.parametrize("flags, message", BAD_FLAGS)
def test_bad_flags_stop_before_training(categorical, tmp_path, monkeypatch, flags, message):
    check_bad_flags(categorical, tmp_path, monkeypatch, flags, message)


def test_bad_flag_exits_nonzero_from_the_command_line(tmp_path):
    result = run_script("c51", tmp_path, "--env-id", "CartPole-v1", "--n-atoms", "1")
    assert result.returncode != 0
    assert "--n-atoms is 1: a categorical support needs at least 2 atoms" in result.stderr
    assert not (tmp_path / "runs").exists()


# --- end to end: TensorBoard tags, saved model, evaluation ------------------------------------


@pytest.mark.parametrize(
    "env_id, num_envs",
    [pytest.param(env_id, 1, id=env_id) for env_id in ENV_IDS] + [pytest.param("CartPole-v1", 3, id="CartPole-v1-3envs")],
)
def test_end_to_end(categorical, tmp_path, env_id, num_envs):
    name = categorical.__name__
    run_dir, events = check_end_to_end(name, tmp_path, env_id, num_envs)
    assert sum(events.Histograms(HISTOGRAM_TAG)[-1].histogram_value.bucket) == pytest.approx(1.0, abs=1e-4)
    model, saved = categorical.load_model(str(run_dir / f"{name}.pt"))
    assert saved["args"]["env_id"] == env_id and saved["args"]["v_min"] < saved["args"]["v_max"]
    values, weights, q_values = check_return_distribution(model, saved, saved["args"]["n_atoms"])
    torch.testing.assert_close(q_values, (values * weights).sum(-1))


def test_env_kwargs_reach_training_and_evaluation(categorical, tmp_path):
    check_env_kwargs(categorical.__name__, categorical, tmp_path)


# --- interruption, checkpoints and resumption --------------------------------------------------


def test_ctrl_c_then_sigterm_save_everything_and_the_twice_resumed_run_equals_the_run_left_alone(categorical, tmp_path):
    check_interrupt_and_resume(categorical.__name__, categorical, tmp_path)


def test_bad_checkpoint_and_unwritable_run_directory_stop_before_training(categorical, tmp_path, monkeypatch):
    check_bad_resume_and_run_directory(categorical.__name__, categorical, tmp_path, monkeypatch)


# --- learning ----------------------------------------------------------------------------------


def test_learns_cartpole(tmp_path):
    """8k steps with fast CartPole settings (after RL Zoo's): 10 consecutive episodes must average 200.

    A random policy scores about 22, the maximum is 500. With these settings seed 1 gets there after 5.6k steps
    (seeds 1-4 of 30k-step runs after 5.6k to 7.5k, before the environments stepped during the update); these 8k
    are the first 8k of those runs (ε falls over 4.8k steps as there).
    The greedy return of the final snapshot is too noisy to assert on (86 and 189 in 2 of 12 such runs).
    """
    check_learns(
        "c51",
        tmp_path,
        "--seed",
        "1",
        "--total-timesteps",
        "8000",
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
        "--n-atoms",
        "51",
        "--learning-rate",
        "2.3e-3",
        "--start-e",
        "1",
        "--end-e",
        "0.04",
        "--exploration-fraction",
        "0.6",
        measure="training",
        threshold=200,
    )
