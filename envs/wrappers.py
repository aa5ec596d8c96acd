"""Wrappers the training scripts put around any environment."""

from __future__ import annotations

import gymnasium as gym


class ActionRepeat(gym.Wrapper):
    """Hold each action for ``repeat`` steps of the wrapped environment: one decision every
    ``repeat`` steps (action repeat, or a decision interval longer than the FMU step).

    The reward of a decision is the sum of its steps' rewards, and the terms of
    ``info["reward_terms"]``, where the environment reports them, are summed alike, so a
    whole episode's return and terms are those of the wrapped environment. A decision
    ends early when its episode ends; its ``info`` is that of its last step.
    """

    def __init__(self, env: gym.Env, repeat: int):
        if int(repeat) != repeat or repeat < 1:
            raise ValueError(f"repeat must be a whole number >= 1, got {repeat}")
        super().__init__(env)
        self.repeat = int(repeat)

    def step(self, action):
        total, terms = 0.0, {}
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += reward
            for name, value in info.get("reward_terms", {}).items():
                terms[name] = terms.get(name, 0.0) + value
            if terminated or truncated:
                break
        if "reward_terms" in info:
            info = {**info, "reward_terms": terms}
        return obs, total, terminated, truncated, info
