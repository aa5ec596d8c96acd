"""The FMI 3.0 build of the blow-out FMU and the wrapper's FMI 3.0 path: the same model
as the FMI 2.0 build, step for step, with the same failure handling, and the FMI 3.0
terminate request at a stop time."""

import logging
import os
import subprocess
import sys
import zipfile

import fmpy
import gymnasium as gym
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
from fmpy.util import read_csv
from fmpy.validation import validate_fmu

import envs  # noqa: F401  (registers the ids)
from envs import build
from envs.fmu_env import DiscreteActions, FMUEnv

# blowing, holding and pulsing for a whole episode (120 steps): every branch of the
# valve and the level band
MIXED = [1] * 30 + [0] * 20 + [1, 0, 1, 1, 0, 0, 1] * 10
VALVE = DiscreteActions(["air_valve_cmd"], [[0.0], [1.0]])


@pytest.fixture(scope="module")
def fmu3():
    return build.fmu_path("BlowOut", fmi_version=3)


def episode(fmu, actions=MIXED, seed=0):
    """Observations, rewards and SI outputs of one BlowOut-v0 episode."""
    env = gym.make("BlowOut-v0", fmu=str(fmu))
    obs, info = env.reset(seed=seed)
    observations, rewards, outputs = [obs], [], [list(info["outputs"].values())]
    for t, a in enumerate(actions):
        obs, reward, terminated, truncated, info = env.step(a)
        assert not terminated and truncated == (t == 119)  # the registered time limit
        observations.append(obs)
        rewards.append(reward)
        outputs.append(list(info["outputs"].values()))
    env.close()
    return np.array(observations), np.array(rewards), np.array(outputs)


def trajectory(env, actions, seed=0):
    obs, _ = env.reset(seed=seed)
    return np.array([obs] + [env.step(a)[0] for a in actions])


def test_the_fmi3_build_validates_and_runs_in_fmpy(fmu3, tmp_path):
    assert fmu3.name == "BlowOut-fmi3.fmu"
    assert validate_fmu(str(fmu3)) == []
    names = zipfile.ZipFile(fmu3).namelist()
    assert "sources/fmi3_cosimulation.c" in names and "sources/fmi2_cosimulation.c" not in names
    assert "sources/buildDescription.xml" in names
    assert f"binaries/{fmpy.platform_tuple}/BlowOut{fmpy.sharedLibraryExtension}" in names

    out = tmp_path / "result.csv"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "fmpy.cli",
            "simulate",
            str(fmu3),
            "--stop-time",
            "20",
            "--output-interval",
            "1",
            "--start-values",
            "air_valve_cmd",
            "1",
            "--output-file",
            str(out),
        ],
        check=True,
    )
    fmi3_result = read_csv(str(out))
    fmi2_result = fmpy.simulate_fmu(
        str(build.fmu_path("BlowOut")), stop_time=20, output_interval=1, start_values={"air_valve_cmd": 1}
    )
    assert fmi3_result["time"][-1] == 20  # stopped by the terminate request at the stop time
    for name in ("time", "water_level", "air_mass_total", "vessel_pressure"):
        np.testing.assert_allclose(fmi3_result[name], fmi2_result[name], rtol=1e-12, atol=0)


def test_the_fmi3_description_declares_what_the_fmi2_one_does(fmu3):
    fmi2_md = read_model_description(str(build.fmu_path("BlowOut")))
    fmi3_md = read_model_description(str(fmu3))
    assert fmi3_md.fmiVersion == "3.0" and fmi3_md.guid == fmi2_md.guid
    assert fmi3_md.coSimulation.canGetAndSetFMUstate and fmi3_md.coSimulation.canSerializeFMUstate
    attributes = (
        "name",
        "valueReference",
        "causality",
        "variability",
        "initial",
        "start",
        "min",
        "max",
        "unit",
        "description",
    )
    for v2, v3 in zip(fmi2_md.modelVariables, fmi3_md.modelVariables, strict=True):
        assert v3.type == "Float64"
        assert [getattr(v3, a) for a in attributes] == [getattr(v2, a) for a in attributes]
    assert [u.variable.name for u in fmi3_md.outputs] == [u.variable.name for u in fmi2_md.outputs]
    assert [u.variable.name for u in fmi3_md.initialUnknowns] == [u.variable.name for u in fmi2_md.initialUnknowns]
    assert [u.name for u in fmi3_md.unitDefinitions] == [u.name for u in fmi2_md.unitDefinitions]


def test_elements_without_a_conversion_are_refused():
    fmi2_md = (
        b'<fmiModelDescription fmiVersion="2.0" modelName="M" guid="{x}">'
        b'<CoSimulation modelIdentifier="M"/><ModelExchange modelIdentifier="M"/>'
        b"</fmiModelDescription>"
    )
    with pytest.raises(build.FMUBuildError, match="ModelExchange"):
        build.fmi3_descriptions(fmi2_md)


def test_command_builds_the_fmi3_fmu(tmp_path):
    env = {**os.environ, "PUMPTURBINE_FMU_CACHE": str(tmp_path)}
    result = subprocess.run(
        [sys.executable, "-m", "envs.build", "--fmi-version", "3", "BlowOut"],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert result.stdout.strip() == str(tmp_path / "BlowOut-fmi3.fmu")
    assert validate_fmu(result.stdout.strip()) == []


def test_blow_out_gives_the_same_trajectory_on_both_fmi_versions(fmu3):
    fmi2_obs, fmi2_rewards, fmi2_outputs = episode(build.fmu_path("BlowOut"))
    fmi3_obs, fmi3_rewards, fmi3_outputs = episode(fmu3)
    np.testing.assert_allclose(fmi3_outputs, fmi2_outputs, rtol=1e-12, atol=0)
    np.testing.assert_allclose(fmi3_obs, fmi2_obs, rtol=1e-12, atol=0)
    np.testing.assert_allclose(fmi3_rewards, fmi2_rewards, rtol=1e-12, atol=1e-12)
    # the schedule reaches the band and leaves it: the comparison covers the whole task
    assert fmi3_outputs[:, 0].min() < 0.79 * 0.5 < fmi3_outputs[:, 0].max()


def test_reset_reproduces_the_episode_with_fmi3_reset(fmu3):
    env = gym.make("BlowOutStochastic-v0", fmu=str(fmu3))
    first = trajectory(env, MIXED, seed=11)
    directory = env.unwrapped._instance.directory
    trajectory(env, MIXED[::-1], seed=12)
    np.testing.assert_array_equal(trajectory(env, MIXED, seed=11), first)
    assert env.unwrapped._instance.directory == directory  # reset, not a new instance
    env.close()


def test_two_instances_step_independently(fmu3):
    plans = [MIXED, [1 - a for a in MIXED]]
    alone = []
    for plan in plans:
        env = gym.make("BlowOut-v0", fmu=str(fmu3))
        alone.append(trajectory(env, plan))
        env.close()
    together = [gym.make("BlowOut-v0", fmu=str(fmu3)) for _ in plans]
    obs = [[env.reset(seed=0)[0]] for env in together]
    for t in range(len(MIXED)):  # interleaved, step by step
        for k, env in enumerate(together):
            obs[k].append(env.step(plans[k][t])[0])
    for k, env in enumerate(together):
        np.testing.assert_array_equal(np.array(obs[k]), alone[k])
        env.close()
    assert not np.array_equal(alone[0], alone[1])


def test_snapshots_and_serialized_states_restore_exactly(fmu3):
    env = gym.make("BlowOut-v0", fmu=str(fmu3)).unwrapped
    env.reset(seed=0)
    for _ in range(10):
        env.step(1)
    snapshot = env.save_state()
    blob = env._instance.fmu.serializeFMUState(snapshot.fmu_state)

    def run_on():
        return np.array([np.append(*env.step(a)[:2]) for a in MIXED[:20]])

    first = run_on()
    env.restore_state(snapshot)
    np.testing.assert_array_equal(run_on(), first)
    env.restore_state(snapshot)  # the wrapper's own time and step count
    fmu = env._instance.fmu
    restored = fmu.deserializeFMUState(blob)
    fmu.setFMUState(restored)  # the FMU's state from the serialized bytes
    fmu.freeFMUState(restored)
    np.testing.assert_array_equal(run_on(), first)
    env.close()


def test_a_discard_mid_episode_terminates_and_the_next_reset_works(fmu3):
    env = gym.make("BlowOut-v0", fmu=str(fmu3))
    reference = trajectory(env, MIXED[:10])
    env.reset(seed=0)
    for _ in range(5):
        env.step(1)
    # an impossible tolerance makes the FMU's integrator give up: doStep returns Discard
    env.unwrapped.set_values({"solver_tolerance": 1e-300})
    obs, reward, terminated, truncated, info = env.step(1)
    assert terminated and not truncated
    assert info["fmu_status"] == "discard" and "step size" in info["fmu_message"]
    np.testing.assert_array_equal(trajectory(env, MIXED[:10]), reference)
    env.close()


def test_an_error_mid_episode_truncates_and_the_next_reset_works(fmu3):
    env = gym.make("BlowOut-v0", fmu=str(fmu3))
    reference = trajectory(env, MIXED[:10])
    env.reset(seed=0)
    env.step(1)
    env.unwrapped.set_values({"k_leak": -1.0})  # the model refuses to integrate
    obs, reward, terminated, truncated, info = env.step(1)
    assert truncated and not terminated and reward == 0.0
    assert "k_leak" in info["fmu_error"] and info["fmu_status"] == "error"
    np.testing.assert_array_equal(trajectory(env, MIXED[:10]), reference)
    env.close()


def test_the_fmu_requests_to_terminate_at_the_stop_time(fmu3):
    env = FMUEnv(fmu3, ["water_level"], VALVE, step_size=1.0, stop_time=5.0)
    for _ in range(2):  # and again after a reset
        env.reset(seed=0)
        results = [env.step(1) for _ in range(5)]
        assert [r[2] for r in results] == [False] * 4 + [True]
        assert not any(r[3] for r in results)
        assert results[-1][4]["fmu_status"] == "terminate"
        assert "fmu_status" not in results[-2][4]
    env.close()


def test_a_step_past_the_stop_time_is_an_error(fmu3):
    env = FMUEnv(fmu3, ["water_level"], VALVE, step_size=1.0, stop_time=2.5)
    env.reset(seed=0)
    for _ in range(2):
        assert env.step(1)[2:4] == (False, False)
    obs, reward, terminated, truncated, info = env.step(1)
    assert truncated and not terminated and "passes the stop time 2.5" in info["fmu_error"]
    env.close()


def test_fmu_messages_go_to_logging_not_stdout(fmu3, capfd, caplog):
    env = FMUEnv(fmu3, ["water_level"], VALVE, step_size=1.0, stop_time=2.0, debug_logging=True)
    env.reset(seed=0)
    with caplog.at_level(logging.DEBUG, logger="envs.fmu_env"):
        env.step(1)
        env.step(1)  # the stop time: a debug message
        env.reset(seed=0)
        env.set_values({"k_leak": -1.0})
        env.step(1)  # an error message
    env.close()
    levels = {r.getMessage(): r.levelno for r in caplog.records}
    assert any("stop time 2 s reached" in m and levels[m] == logging.DEBUG for m in levels)
    assert any("k_leak must not be negative" in m and levels[m] == logging.ERROR for m in levels)
    captured = capfd.readouterr()
    assert "k_leak" not in captured.out and "stop time" not in captured.out


def test_functions_of_features_the_model_lacks_fail_with_a_message(fmu3, tmp_path):
    md = read_model_description(str(fmu3))
    messages = []
    fmu = FMU3Slave(
        guid=md.guid,
        modelIdentifier="BlowOut",
        instanceName="stubs",
        unzipDirectory=fmpy.extract(str(fmu3), unzipdir=str(tmp_path / "fmu")),
    )
    fmu.instantiate(logMessage=lambda env, status, category, message: messages.append(message))
    assert fmu.getInt32([]) == [] and fmu.getBoolean([]) == []  # empty accesses are fine
    for call, expected in [
        (lambda: fmu.getInt32([0]), b"fmi3GetInt32: the model has only Float64"),
        (fmu.enterEventMode, b"fmi3EnterEventMode: the model has no event mode"),
        (lambda: fmu.getClock([0]), b"fmi3GetClock: the model has no clocks"),
        (fmu.enterConfigurationMode, b"no structural parameters"),
    ]:
        with pytest.raises(FMICallException):
            call()
        assert expected in messages[-1]
    fmu.freeInstance()
