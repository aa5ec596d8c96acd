import os
import sys
from pathlib import Path

# one intra-op thread, in this process and the commands the tests start, as the scripts take: the test files run
# side by side (pytest-xdist) on shared cores, where torch's own count of threads per process spins and waits
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

TESTS_DIR = Path(__file__).parent
sys.path.insert(0, str(TESTS_DIR))  # for the reference models next to the tests
# the shared modules of the scripts and of the benchmarks, which the tests import too
sys.path.insert(0, str(TESTS_DIR.parent / "scripts" / "benchmarks"))
sys.path.insert(0, str(TESTS_DIR.parent / "scripts"))

DATA_DIR = TESTS_DIR / "data"
torch.set_num_threads(1)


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
