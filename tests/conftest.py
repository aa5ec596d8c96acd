import sys
from pathlib import Path

import pytest

TESTS_DIR = Path(__file__).parent
sys.path.insert(0, str(TESTS_DIR))  # for the reference models next to the tests
# the shared modules of the scripts and of the benchmarks, which the tests import too
sys.path.insert(0, str(TESTS_DIR.parent / "scripts" / "benchmarks"))
sys.path.insert(0, str(TESTS_DIR.parent / "scripts"))

DATA_DIR = TESTS_DIR / "data"


@pytest.fixture(scope="session")
def blow_out_fmu() -> Path:
    from envs.build import fmu_path

    return fmu_path("BlowOut")


@pytest.fixture(scope="session")
def simulink_fmu() -> Path:
    return DATA_DIR / "SimulinkModel.fmu"


def load_script(relative_path: str):
    """Import a script (``scripts/x.py``, ``scripts/benchmarks/x.py``, ``algos/x.py``) as a module named ``x``, without running
    it, so that the scripts that import ``x`` get this very module."""
    from analysis_common import import_script

    path = TESTS_DIR.parent / relative_path
    return import_script(path, name=path.stem)
