"""Other tools' environment checkers accept every registered environment: Gymnasium's own, and
Stable-Baselines3's, which takes any env with a ``compute_reward`` method for a goal-conditioned
one and then asks for a Dict observation space."""

import warnings

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs  # noqa: F401  (registers the environments)
from conftest import DATA_DIR

DESCRIPTION = DATA_DIR / "simulink_model.toml"
#: the keyword arguments an id cannot be made without
NEEDS = {"FMU-v0": {"description": str(DESCRIPTION)}}
IDS = sorted(env_id for env_id, spec in gym.registry.items() if str(spec.entry_point).startswith("envs."))


def test_every_project_environment_is_checked():
    assert {"BlowOut-v0", "BlowOutStochastic-v0", "BlowOutNoisy-v0", "PumpStartUp-v0", "FMU-v0"} <= set(IDS)


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_and_stable_baselines3_accept_the_environment(env_id):
    env = gym.make(env_id, **NEEDS.get(env_id, {}))
    gymnasium_check_env(env.unwrapped, skip_render_check=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 warns where it would train wrongly (e.g. a goal env taken for another)
        sb3_check_env(env.unwrapped, warn=True, skip_render_check=True)
    env.close()
