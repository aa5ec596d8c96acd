"""The replay buffer every algos/ script carries (the same words in all of them, tests/test_scripts_agree.py): n-step
returns cut before flagged actions, demonstrations kept for good and drawn at a fixed share of every batch, checkpoints."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import envs  # noqa: F401  (registers the pump start-up)
from conftest import load_script

#: every script in algos/, copies included: each carries the buffer
SCRIPTS = sorted(path.stem for path in (Path(__file__).resolve().parents[1] / "algos").glob("*.py"))


@pytest.fixture(params=SCRIPTS)
def buffer_class(request):
    return load_script(f"algos/{request.param}.py").ReplayBuffer


def add_steps(rb, start: int, explored: list[bool], demo: bool = False, terminate: bool = False) -> None:
    """One environment's steps t = start, start + 1, ...: obs [t], reward 1, each step's explored flag; the last step
    ends the episode when `terminate`."""
    for k, random_action in enumerate(explored):
        t = start + k
        last = terminate and k == len(explored) - 1
        rb.add(
            np.array([[t]], np.float32), np.array([0]), np.array([[t + 1]], np.float32), np.array([1.0]),
            [last], [False], [False], cut=[random_action], demo=demo,
        )  # fmt: skip


def transitions(rb) -> list[tuple[float, float, float, float]]:
    """(s, s', reward, discount) of every stored transition, in the order stored."""
    return [
        (float(rb.obs[i, 0]), float(rb.next_obs[i, 0]), float(rb.rewards[i]), float(rb.discounts[i])) for i in range(rb.size)
    ]


def test_n_step_returns_stop_before_the_first_random_action_after_their_first_step(buffer_class):
    """Steps 0..5, the action at t = 2 random: from 0 the return stops at s_2 (2 rewards), from 1 at s_2 (1 reward);
    from 2 on, where the random action is the first, all 3 rewards count."""
    rb = buffer_class(64, 1, torch.device("cpu"), num_envs=1, n_step=3, gamma=0.9, cut_returns=True)
    add_steps(rb, 0, [False, False, True, False, False, False], terminate=True)
    expected = [
        (0, 2, 1.9, 0.81),
        (1, 2, 1.0, 0.9),
        (2, 5, 2.71, 0.729),
        (3, 6, 2.71, 0.0),  # the episode's end: terminal, fewer steps
        (4, 6, 1.9, 0.0),
        (5, 6, 1.0, 0.0),
    ]
    np.testing.assert_allclose(transitions(rb), expected, rtol=1e-6)


def test_without_the_flag_random_actions_do_not_cut_the_return(buffer_class):
    rb = buffer_class(64, 1, torch.device("cpu"), num_envs=1, n_step=3, gamma=0.9)
    add_steps(rb, 0, [False, False, True, False])
    np.testing.assert_allclose(transitions(rb), [(0, 3, 2.71, 0.729), (1, 4, 2.71, 0.729)], rtol=1e-6)


def test_demonstration_returns_stop_after_demo_n_step_steps_and_the_agents_do_not(buffer_class):
    """--n-step 3 with --demo-n-step 1: the expert's steps 100..103 bootstrap after one reward (the episode's end
    stays terminal), the agent's own steps 0..3 after three."""
    rb = buffer_class(64, 1, torch.device("cpu"), num_envs=1, n_step=3, gamma=0.9, cut_returns=True, demo_n_step=1)
    add_steps(rb, 100, [False] * 4, demo=True, terminate=True)
    rb.demo_size = rb.size  # what add_demonstrations does
    add_steps(rb, 0, [False] * 4)
    expected = [(100, 101, 1.0, 0.9), (101, 102, 1.0, 0.9), (102, 103, 1.0, 0.9), (103, 104, 1.0, 0.0)]
    expected += [(0, 3, 2.71, 0.729), (1, 4, 2.71, 0.729)]
    np.testing.assert_allclose(transitions(rb), expected, rtol=1e-6)


def test_demonstrations_stay_when_the_ring_wraps_and_fill_their_share_of_every_batch(buffer_class):
    rb = buffer_class(10, 1, torch.device("cpu"), num_envs=1, n_step=1, gamma=0.9)
    add_steps(rb, 100, [False] * 4, demo=True, terminate=True)
    rb.demo_size = rb.size  # what add_demonstrations does
    add_steps(rb, 0, [True] * 20)  # the agent's own steps wrap the ring twice and more
    assert rb.size == 10 and rb.demo_size == 4
    np.testing.assert_array_equal(rb.obs[:4, 0], [100, 101, 102, 103])
    np.testing.assert_array_equal(rb.demos, [1.0] * 4 + [0.0] * 6)
    assert sorted(rb.obs[4:, 0]) == list(range(14, 20))  # the newest six of the agent's

    np.random.seed(0)
    batch = rb.sample(200, demo_share=0.25)
    assert batch.demos.sum().item() == 50
    assert (batch.obs[batch.demos == 1] >= 100).all() and (batch.obs[batch.demos == 0] < 100).all()
    uniform = rb.sample(2000)
    assert 0.3 < uniform.demos.mean().item() < 0.5  # their share of the buffer, 4 in 10


def test_demonstrations_that_fill_the_buffer_are_refused(script):
    rb = script.ReplayBuffer(300, 19, torch.device("cpu"), num_envs=1, n_step=1, gamma=0.9)
    with pytest.raises(SystemExit, match="fill the whole buffer: enlarge --buffer-size"):
        script.add_demonstrations(rb, gym.make("PumpStartUp-v0"), episodes=1, seed=1)


def test_a_checkpointed_buffer_goes_on_as_the_original(buffer_class):
    """state_dict and load_state_dict keep the demonstrations' place and the pending steps' cut flags."""
    original = buffer_class(10, 1, torch.device("cpu"), num_envs=1, n_step=3, gamma=0.9, cut_returns=True)
    add_steps(original, 100, [False] * 3, demo=True, terminate=True)
    original.demo_size = original.size
    add_steps(original, 0, [False, True])
    restored = buffer_class(10, 1, torch.device("cpu"), num_envs=1, n_step=3, gamma=0.9, cut_returns=True)
    restored.load_state_dict(original.state_dict())
    for rb in (original, restored):
        add_steps(rb, 2, [False] * 5)
    assert restored.demo_size == 3
    np.testing.assert_array_equal(restored.obs, original.obs)
    np.testing.assert_array_equal(restored.next_obs, original.next_obs)
    np.testing.assert_array_equal(restored.rewards, original.rewards)
    assert transitions(restored)[3] == (0.0, 1.0, 1.0, pytest.approx(0.9))  # cut before the random action at t = 1


@pytest.fixture(params=SCRIPTS)
def script(request):
    return load_script(f"algos/{request.param}.py")


def test_add_demonstrations_stores_every_step_of_the_experts_episodes_for_good(script, capsys):
    """The expert's start-up on the real pump FMU, into a buffer of the training loop's three environments: one
    transition a step, all of them kept for good, and the episode's return reported."""
    env = gym.make("PumpStartUp-v0")
    rb = script.ReplayBuffer(2000, 19, torch.device("cpu"), num_envs=3, n_step=3, gamma=0.9)
    script.add_demonstrations(rb, env, episodes=1, seed=1)
    expert, (obs, _) = env.unwrapped.expert_policy(), env.reset(seed=1)  # the same start-up again, its rewards
    rewards, done = [], False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(expert(obs))
        rewards.append(reward)
        done = terminated or truncated
    env.close()
    assert rb.size == rb.demo_size == len(rewards) and rb.demos[: rb.size].all()
    assert f"mean return {sum(rewards):.2f}" in capsys.readouterr().out
