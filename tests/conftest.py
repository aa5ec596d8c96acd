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


def load_script(relative_path: str):
    """Import a script (``scripts/x.py``, ``algos/x.py``) as a module, without running it."""
    import importlib.util

    path = TESTS_DIR.parent / relative_path
    name = path.stem
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up while being defined
    spec.loader.exec_module(module)
    return module
