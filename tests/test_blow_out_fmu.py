"""The blow-out FMU itself: FMI conformance, its declared interface, and its numbers
against an independent scipy integration of the same equations."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.validation import validate_fmu

import envs  # noqa: F401  (registers the ids)
from blow_out_reference import DEFAULTS, simulate

PHYSICAL_PARAMETERS = set(DEFAULTS)


def test_validates_and_runs_in_fmpy(blow_out_fmu, tmp_path):
    assert validate_fmu(str(blow_out_fmu)) == []
    out = tmp_path / "result.csv"
    subprocess.run([sys.executable, "-m", "fmpy.cli", "simulate", str(blow_out_fmu), "--output-file", str(out)], check=True)
    header = out.read_text().splitlines()[0]
    assert '"water_level"' in header and '"vessel_pressure"' in header


def test_interface_is_documented(blow_out_fmu):
    md = read_model_description(str(blow_out_fmu))
    variables = {v.name: v for v in md.modelVariables}
    assert PHYSICAL_PARAMETERS <= {n for n, v in variables.items() if v.causality == "parameter"}
    for name in PHYSICAL_PARAMETERS - {"b_valve"}:  # b is a pressure ratio
        assert variables[name].unit, name
    for v in md.modelVariables:
        assert v.description, v.name
        if v.causality == "output":
            assert v.min is not None and v.max is not None, v.name
    assert md.coSimulation.canGetAndSetFMUstate and not md.coSimulation.canBeInstantiatedOnlyOncePerProcess


def _instantiate(fmu_path, tmp_path, name="blow_out"):
    from fmpy import extract

    md = read_model_description(str(fmu_path))
    unzipdir = extract(str(fmu_path), unzipdir=str(tmp_path / name))
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    return md, fmu


def test_start_values_of_the_c_code_match_the_model_description(blow_out_fmu, tmp_path):
    md, fmu = _instantiate(blow_out_fmu, tmp_path)
    declared = [v for v in md.modelVariables if v.start is not None]
    values = fmu.getReal([v.valueReference for v in declared])
    fmu.freeInstance()
    for v, value in zip(declared, values):
        assert value == pytest.approx(float(v.start), rel=1e-12), v.name


def test_fmu_state_get_set_and_serialize(blow_out_fmu, tmp_path):
    md, fmu = _instantiate(blow_out_fmu, tmp_path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.setupExperiment(startTime=0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.setReal([vr["air_valve_cmd"]], [1.0])
    for k in range(10):
        fmu.doStep(k, 1.0)
    saved = fmu.getFMUstate()
    blob = fmu.serializeFMUstate(saved)

    def run_on():
        for k in range(10, 30):
            fmu.doStep(k, 1.0)
        return fmu.getReal([vr["water_level"], vr["air_mass_total"]])

    first = run_on()
    fmu.setFMUstate(saved)
    assert run_on() == first
    restored = fmu.deSerializeFMUstate(blob)
    fmu.setFMUstate(restored)
    assert run_on() == first
    fmu.freeFMUstate(saved)
    fmu.freeFMUstate(restored)
    fmu.terminate()
    fmu.freeInstance()


@pytest.mark.parametrize("schedule", ["blow 0-40 s", "blow 0-45 s", "always", "pulses"])
def test_matches_an_independent_scipy_integration(schedule):
    """Error bound at the default solver tolerance (1e-8): 0.5 um of level, 1e-10 kg of air."""
    actions = {
        "blow 0-40 s": [1] * 40 + [0] * 80,
        "blow 0-45 s": [1] * 45 + [0] * 75,
        "always": [1] * 120,
        "pulses": ([1, 0, 1, 1, 0, 0, 1] * 18)[:120],
    }[schedule]
    env = gym.make("BlowOut-v0", normalize_obs=False)
    env.reset(seed=0)
    level, air = [], []
    for a in actions:
        _, _, _, _, info = env.step(a)
        level.append(info["outputs"]["water_level"])
        air.append(info["outputs"]["air_mass_total"])
    env.close()
    ref_level, ref_air = simulate(actions)
    assert np.max(np.abs(np.array(level) - ref_level)) < 5e-7
    assert np.max(np.abs(np.array(air) - ref_air)) < 1e-10


def test_matches_the_reference_with_other_parameters():
    plant = dict(k_leak=3.1e-8, C_valve=1.7e-9, p_vessel_0=5.2e5, z_tw=1.35, w_start=0.31)
    actions = [1] * 15 + [0] * 30 + [1] * 10 + [0] * 65
    env = gym.make("BlowOut-v0", normalize_obs=False, parameters=plant)
    env.reset(seed=0)
    level = [env.step(a)[4]["outputs"]["water_level"] for a in actions]
    env.close()
    ref_level, _ = simulate(actions, **plant)
    assert np.max(np.abs(np.array(level) - ref_level)) < 5e-7


def test_two_instances_of_one_loaded_library_share_nothing(blow_out_fmu, tmp_path):
    """Unlike a Simulink export, our FMU keeps all state in the instance: two instances
    from the same extracted folder (one loaded library) run independently."""
    from fmpy import extract

    md = read_model_description(str(blow_out_fmu))
    unzipdir = extract(str(blow_out_fmu), unzipdir=str(tmp_path / "shared"))
    vr = {v.name: v.valueReference for v in md.modelVariables}

    def start(name):
        fmu = FMU2Slave(
            guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name
        )
        fmu.instantiate()
        fmu.setupExperiment(startTime=0)
        fmu.enterInitializationMode()
        fmu.exitInitializationMode()
        return fmu

    plans = ([1] * 30 + [0] * 30, [1, 0] * 30)
    alone = []
    for plan in plans:
        fmu = start("alone")
        for k, u in enumerate(plan):
            fmu.setReal([vr["air_valve_cmd"]], [u])
            fmu.doStep(k, 1.0)
        alone.append(fmu.getReal([vr["water_level"], vr["air_mass_total"]]))
        fmu.terminate()
        fmu.freeInstance()
    a, b = start("a"), start("b")
    for k in range(60):
        for fmu, plan in ((a, plans[0]), (b, plans[1])):
            fmu.setReal([vr["air_valve_cmd"]], [plan[k]])
            fmu.doStep(k, 1.0)
    assert a.getReal([vr["water_level"], vr["air_mass_total"]]) == alone[0]
    assert b.getReal([vr["water_level"], vr["air_mass_total"]]) == alone[1]
    assert alone[0] != alone[1]
    for fmu in (a, b):
        fmu.terminate()
        fmu.freeInstance()
