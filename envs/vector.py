"""The environments a training script steps: one, wrapped as every algos/ script wraps it, or several in a
vector environment, made with a clear message for an id, a keyword or a space that does not fit."""

from __future__ import annotations

import os
import time
import warnings

import gymnasium as gym
import numpy as np

from envs.workers import ProcessVectorEnv
from envs.wrappers import ActionRepeat

#: the per-step details of an FMU environment's info, which a training run does not read: a vector environment
#: gathers every key of every step into arrays, and the 40-odd outputs of the pump cost it more than the step itself
PER_STEP_DETAILS = ("outputs", "reward_terms", "disturbances")


class EpisodeRecorder(gym.Wrapper):
    """Keeps what the episode so far is made of, so that a resumed training run can rebuild it exactly: how it
    began (the reset's seed, or the state of the environment's generator before an unseeded reset) and every action
    since. Sums the environment's ``info["reward_terms"]`` over the episode, given in ``info["episode_reward_terms"]``
    at its end, and leaves the per-step details (`PER_STEP_DETAILS`) out of the info a step returns."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.episode, self.reward_terms = {"start": None, "actions": []}, {}

    def reset(self, *, seed=None, options=None):
        start = {"seed": seed} if seed is not None else {"generator": self.unwrapped.np_random.bit_generator.state}
        self.episode, self.reward_terms = {"start": start, "actions": []}, {}
        return self.env.reset(seed=seed, options=options)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.episode["actions"].append(action)
        for name, value in info.get("reward_terms", {}).items():
            self.reward_terms[name] = self.reward_terms.get(name, 0.0) + value
        info = {key: value for key, value in info.items() if key not in PER_STEP_DETAILS}
        if (terminated or truncated) and self.reward_terms:
            info["episode_reward_terms"] = dict(self.reward_terms)
        return obs, reward, terminated, truncated, info

    def replay(self) -> np.ndarray:
        """Begin the episode again as `self.episode` (set to an earlier one, from a checkpoint) says it began and take
        its actions again; the observation it ends on."""
        episode = self.episode
        if "seed" in episode["start"]:
            obs, _ = self.reset(seed=episode["start"]["seed"])
        else:
            self.unwrapped.np_random.bit_generator.state = episode["start"]["generator"]
            obs, _ = self.reset(options={})
        for action in episode["actions"]:
            obs, *_ = self.step(action)
        return obs


class InProcessVectorEnv(gym.vector.SyncVectorEnv):
    """A `SyncVectorEnv` that takes a step in two, as `ProcessVectorEnv` does (there the instances compute between
    the two): `step_async` keeps the actions, `step_wait` steps the instances with them."""

    def step_async(self, actions) -> None:
        self._actions = actions

    def step_wait(self):
        return self.step(self._actions)


def make_env(env_id: str, env_kwargs: dict, action_repeat: int = 1):
    """A thunk that makes the environment, holds each action for `action_repeat` steps, records each episode's return
    and length in ``info["episode"]`` and keeps what its episode is made of (`EpisodeRecorder`)."""

    def thunk():
        env = gym.make(env_id, **env_kwargs)
        if action_repeat > 1:
            env = ActionRepeat(env, action_repeat)
        return EpisodeRecorder(gym.wrappers.RecordEpisodeStatistics(env))

    return thunk


#: a decision (an action held for --action-repeat steps) at least this long, in seconds, goes to worker processes
SLOW_DECISION = 2e-3


def in_workers(probe: gym.Env) -> bool:
    """Whether instances of the environment of `probe` step in worker processes: where a decision costs at least
    `SLOW_DECISION` (three decisions of the probe instance, holding action 0, timed), or where
    ``$PUMPTURBINE_ENV_WORKERS`` says so (1: always, for an export that may crash; 0: never). A worker's round trip
    costs 0.1-1 ms (more on a small virtual machine than on a workstation), which our models' steps (15-50 µs) do not
    repay; a real export's milliseconds do."""
    forced = os.environ.get("PUMPTURBINE_ENV_WORKERS")
    if forced in ("0", "1"):
        return forced == "1"
    probe.reset(seed=0)
    action = 0 if isinstance(probe.action_space, gym.spaces.Discrete) else probe.action_space.sample()
    start, decisions = time.perf_counter(), 0
    while decisions < 3:
        *_, terminated, truncated, _ = probe.step(action)
        decisions += 1
        if terminated or truncated:
            break
    return (time.perf_counter() - start) / decisions >= SLOW_DECISION


def make_vector_env(env_id: str, env_kwargs: dict, action_repeat: int, num_envs: int, needs_expert: bool = False):
    """`num_envs` copies of the environment, with Discrete actions, flat Box observations and, if `needs_expert`, an
    `expert_policy()`: all in this process (`InProcessVectorEnv`), or, where a decision is slow (`in_workers`), each in
    a worker process of its own (`ProcessVectorEnv`: they step side by side and while the network trains, and a
    crashing or hanging FMU costs an episode, not the run).
    Autoreset disabled: the observation a step returns is always the one that step produced (the last one of an
    episode included), and the training loop resets finished environments itself."""
    try:
        thunks = [make_env(env_id, env_kwargs, action_repeat) for _ in range(num_envs)]
        probe = thunks[0]()  # one instance first: whether it has an expert, whether its decisions are slow, the spaces
        lacks_expert = needs_expert and not hasattr(probe.unwrapped, "expert_policy")
        if num_envs > 1 and in_workers(probe):
            envs = ProcessVectorEnv(thunks, probe=probe)  # which closes the probe
        else:
            probe.close()
            envs = InProcessVectorEnv(thunks, autoreset_mode=gym.vector.AutoresetMode.DISABLED)
    except (gym.error.Error, TypeError) as error:  # unknown id, or a keyword the environment does not take
        raise SystemExit(f"error: cannot make --env-id {env_id} with --env-kwargs {env_kwargs}: {error}")
    if not isinstance(envs.single_action_space, gym.spaces.Discrete):
        raise SystemExit(
            f"error: {env_id} has action space {envs.single_action_space}; this script needs a Discrete one: pick another --env-id."
        )
    observation_space = envs.single_observation_space
    if not isinstance(observation_space, gym.spaces.Box) or len(observation_space.shape) != 1:
        raise SystemExit(f"error: {env_id} has observation space {observation_space}; this script needs a 1-D Box.")
    if lacks_expert:
        raise SystemExit(f"error: --demo-episodes needs an environment with an expert policy; {env_id} has none.")
    return envs


def return_bounds(env: gym.Env, gamma: float, action_repeat: int = 1) -> tuple[float, float]:
    """[low, high] holding every discounted return of the environment, as a categorical agent's support: its declared
    `return_range` if it has one (the tightest bound), else its per-step `reward_range` times sum_t gamma^t (a decision
    spans `action_repeat` steps), with rewards taken to lie in [-1, 1], and a warning, where it declares none."""
    return_range = getattr(env.unwrapped, "return_range", None)
    if return_range is not None and np.all(np.isfinite(return_range)):
        return float(min(0.0, return_range[0])), float(max(0.0, return_range[1]))
    horizon = (env.spec and env.spec.max_episode_steps) or getattr(env.unwrapped, "max_episode_steps", None)
    env_id = env.spec.id if env.spec else type(env.unwrapped).__name__
    if horizon is None and gamma == 1:
        raise SystemExit(
            f"error: {env_id} has no time limit and gamma is 1, so returns are unbounded: set --v-min and --v-max."
        )
    # a training agent bootstraps through time-limit truncations, so its returns run past the horizon
    discounted_horizon = horizon if gamma == 1 else action_repeat / (1 - gamma)
    reward_range = getattr(env.unwrapped, "reward_range", None)
    declared = reward_range is not None and bool(np.all(np.isfinite(reward_range)))
    r_low, r_high = reward_range if declared else (-1.0, 1.0)
    low, high = min(0.0, r_low) * discounted_horizon, max(0.0, r_high) * discounted_horizon
    if not declared:
        warnings.warn(
            f"{env_id} declares no finite reward_range, so per-step rewards are assumed to lie in [-1, 1] and the "
            f"support is [{low:.1f}, {high:.1f}]; set --v-min/--v-max if returns can leave it."
        )
    return low, high
