"""Tests of algos/os_c51.py that differ from C51's: the one-step target, learning (the rest, for both scripts, is in test_c51.py)."""

import torch

from algo_contract import check_learns, run_script
from conftest import load_script

os_c51 = load_script("algos/os_c51.py")


# --- the one-step target (the projection and the default support are tested in test_c51.py) -------

ATOMS = torch.linspace(-10.0, 10.0, 21, dtype=torch.float64)  # spacing 1


def test_one_step_target_is_on_at_most_two_adjacent_atoms():
    """Π_C δ_{r + γ Q̄(s', a*)}: one Dirac projected, so at most two neighbouring atoms carry mass."""
    generator = torch.Generator().manual_seed(1)
    next_probs = torch.softmax(torch.randn(256, len(ATOMS), generator=generator, dtype=torch.float64), dim=1)
    rewards = torch.rand(256, generator=generator, dtype=torch.float64) * 4 - 2
    terminations = (torch.rand(256, generator=generator) < 0.3).double()
    target = os_c51.target_distribution(rewards, 0.9 * (1 - terminations), next_probs, ATOMS)
    torch.testing.assert_close(target.sum(1), torch.ones(256, dtype=torch.float64))
    for row in target:
        support = torch.nonzero(row).flatten()
        assert len(support) in (1, 2)
        assert support[-1] - support[0] <= 1
    expected_mean = rewards + 0.9 * (1 - terminations) * (next_probs * ATOMS).sum(1)  # inside [-10, 10]
    torch.testing.assert_close((target * ATOMS).sum(1), expected_mean)


def test_one_step_target_on_an_atom_is_that_atom():
    next_probs = torch.zeros(1, len(ATOMS), dtype=torch.float64)
    next_probs[0, 14] = 1.0  # Q̄(s', a*) = 4
    target = os_c51.target_distribution(
        torch.tensor([1.0], dtype=torch.float64), torch.full((1,), 0.5, dtype=torch.float64), next_probs, ATOMS
    )
    torch.testing.assert_close(target[0], torch.nn.functional.one_hot(torch.tensor(13), len(ATOMS)).double())  # r + γ·4 = 3


# --- the command line (the collection loop, flag checks and end-to-end runs are in test_c51.py) ---


def test_bad_flag_exits_nonzero_from_the_command_line(tmp_path):
    result = run_script("os_c51", tmp_path, "--env-id", "CartPole-v1", "--n-atoms", "1")
    assert result.returncode != 0
    assert "--n-atoms is 1: a categorical support needs at least 2 atoms" in result.stderr
    assert not (tmp_path / "runs").exists()


# --- learning ----------------------------------------------------------------------------------


def test_learns_cartpole(tmp_path):
    """8k steps with fast CartPole settings (after RL Zoo's): 10 consecutive episodes must average 200.

    A random policy scores about 22, the maximum is 500. With these settings over 30k steps, seeds 1-4 OS-C51 got
    there after 5.6k (seed 1), 8.3k, 19k and 28k steps (seed 1 now after 5.9k, the environments stepping during the
    update); these 8k are seed 1's first (ε falls over 4.8k steps as there: the same steps, bit for bit).
    The greedy return of the final snapshot is too noisy to assert on (86 and 189 in 2 of 12 such runs).
    """
    check_learns(
        "os_c51",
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
        "30000",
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
