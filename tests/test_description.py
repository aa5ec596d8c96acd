"""A user's own FMU as an environment from a description file, proven on the real
Simulink Compiler export in data/SimulinkModel.fmu."""

import json

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import envs  # noqa: F401
from conftest import DATA_DIR
from envs.fmu_env import FMUEnvError

DESCRIPTION = DATA_DIR / "simulink_model.toml"


def test_simulink_export_from_a_toml_description():
    env = gym.make("FMU-v0", description=str(DESCRIPTION))
    assert env.action_space == gym.spaces.Discrete(4)
    obs, info = env.reset(seed=0)
    np.testing.assert_allclose(obs, [0.5, 0.5, 0.5])
    assert set(info["outputs"]) == {"Measurement4.add", "Measurement4.integrator.signal1", "Measurement4.integrator.signal2"}
    obs, reward, terminated, truncated, info = env.step(3)  # both inputs on
    assert info["outputs"]["Measurement4.add"] == 2.0
    assert reward == -2.0 and info["reward_terms"] == {"Measurement4.add": -2.0}
    steps = 1
    while not (terminated or truncated):
        obs, reward, terminated, truncated, info = env.step(3)
        steps += 1
    assert terminated and info["outputs"]["Measurement4.integrator.signal1"] > 5.0
    assert env.unwrapped.reward_range == (-10.0, 10.0)
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_episode_length_from_the_description():
    env = gym.make("FMU-v0", description=str(DESCRIPTION))
    env.reset(seed=0)
    truncated = [env.step(0)[3] for _ in range(20)]
    assert truncated == [False] * 19 + [True]
    env.close()


def test_json_description_with_overrides(tmp_path):
    from envs.description import tomllib

    data = tomllib.loads(DESCRIPTION.read_text())
    data["fmu"] = str(DATA_DIR / "SimulinkModel.fmu")
    data["actions"] = {"inputs": ["Input4.signal1.In1", "Input4.Signal2.In2"], "choices": [[0, 1], [0, 2]]}
    path = tmp_path / "plant.json"
    path.write_text(json.dumps(data))
    env = gym.make("FMU-v0", description=str(path), normalize_obs=False, step_size=1.0)
    assert env.action_space == gym.spaces.MultiDiscrete([2, 2])
    env.reset(seed=0)
    obs, *_ = env.step(np.array([1, 1]))
    assert obs[0] == 3.0  # SI values, 1 + 2
    env.close()


@pytest.mark.parametrize(
    "change, message",
    [
        ({"fmu": "missing.fmu"}, "does not exist"),
        ({"step_size": 0.3}, "not a whole multiple"),
        ({"observatons": []}, "unknown key 'observatons'.*closest: 'observations'"),
        ({"reward": {"Measurement4.ad": 1.0}}, "reward 'Measurement4.ad'.*closest: 'Measurement4.add'"),
        ({"terminate": [{"variable": "Measurement4.add", "over": 1}]}, "needs variable and above"),
        ({"parameters": {"Input4.signal1.In1": "high"}}, "must be a number or"),
        ({"actions": {"inputs": ["Input4.signal1.In1"]}}, "exactly one of values"),
    ],
)
def test_bad_descriptions_say_what_is_wrong(tmp_path, change, message):
    from envs.description import tomllib

    data = tomllib.loads(DESCRIPTION.read_text())
    data["fmu"] = str(DATA_DIR / "SimulinkModel.fmu")
    data.update(change)
    path = tmp_path / "plant.json"
    path.write_text(json.dumps(data))
    with pytest.raises(FMUEnvError, match=message):
        gym.make("FMU-v0", description=str(path))


def test_invalid_toml_and_missing_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("fmu = \n")
    with pytest.raises(FMUEnvError, match="not valid TOML"):
        gym.make("FMU-v0", description=str(bad))
    with pytest.raises(FMUEnvError, match="description file .* does not exist"):
        gym.make("FMU-v0", description=str(tmp_path / "none.toml"))
