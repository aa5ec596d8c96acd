"""The code is linted and formatted by ruff (pyproject.toml's [tool.ruff]): a change that is not
fails here, with the command that fixes it."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    "command, fix",
    [
        pytest.param(["check", "."], "ruff check --fix .", id="lint"),
        pytest.param(["format", "--check", "."], "ruff format .", id="format"),
    ],
)
def test_ruff(command, fix):
    result = subprocess.run([sys.executable, "-m", "ruff", *command], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, f"{result.stdout[-3000:]}{result.stderr[-2000:]}\nfix with: {fix}"
