"""Tests of envs.ActionRepeat on the real blow-out FMU."""

import gymnasium as gym
import numpy as np
import pytest

from envs import ActionRepeat


def test_a_decision_is_the_sum_of_its_steps_and_the_episode_ends_where_the_plain_one_does():
    plain, repeated = gym.make("BlowOut-v0"), ActionRepeat(gym.make("BlowOut-v0"), 7)
    actions = [1] * 21 + [0] * 28 + [1] * 21 + [0] * 50  # 120 steps, constant over each decision of 7
    plain.reset(seed=0)
    rewards, terms, observations = [], [], []
    for action in actions:
        obs, reward, terminated, truncated, info = plain.step(action)
        rewards.append(reward), terms.append(info["reward_terms"]), observations.append(obs)
    repeated.reset(seed=0)
    decisions, done = 0, False
    while not done:
        first = 7 * decisions
        obs, reward, terminated, truncated, info = repeated.step(actions[first])
        last = min(first + 7, 120)
        assert reward == pytest.approx(sum(rewards[first:last]))
        for name in info["reward_terms"]:
            assert info["reward_terms"][name] == pytest.approx(sum(t[name] for t in terms[first:last]))
        np.testing.assert_array_equal(obs, observations[last - 1])
        decisions, done = decisions + 1, terminated or truncated
    assert truncated and decisions == 18  # 17 decisions of 7 steps and a last one of 1
    plain.close(), repeated.close()


@pytest.mark.parametrize("repeat", [0, -2, 1.5])
def test_a_repeat_that_is_not_a_whole_number_from_1_is_refused(repeat):
    with pytest.raises(ValueError, match="whole number >= 1"):
        ActionRepeat(gym.make("BlowOut-v0"), repeat)
