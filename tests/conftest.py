import sys
from pathlib import Path

import pytest

TESTS_DIR = Path(__file__).parent
sys.path.insert(0, str(TESTS_DIR))  # for the reference models next to the tests

DATA_DIR = TESTS_DIR / "data"


@pytest.fixture(scope="session")
def blow_out_fmu() -> Path:
    from envs.build import fmu_path

    return fmu_path("BlowOut")


@pytest.fixture(scope="session")
def simulink_fmu() -> Path:
    return DATA_DIR / "SimulinkModel.fmu"
