"""What the benchmarks share: the thesis's Table 7.1 as each script's flags (``reproduce_thesis.py``,
``benchmark_learning.py`` and ``benchmark_training.py`` run it) and the virtual environments in which the
other tools are timed (``benchmark_env.py``, ``benchmark_training.py``). Not a script itself."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

THESIS_TIMESTEPS = 305_000
ALGORITHMS = ("c51", "os_c51", "qrdqn", "iqn", "fqf")
#: Table 7.1, by each script's flags: what all five share, then each one's own. Its hard target updates (τ 1), one
#: gradient step per update, 64 cosines and IQN's N' = N are how the scripts always train (issue 47 took the flags)
TABLE_7_1_COMMON: dict[str, float] = {
    "train-frequency": 8,
    "batch-size": 1024,
    "target-network-frequency": 10_000,
    "gamma": 0.9995,
    "buffer-size": 122_880,
    "end-e": 0.0,
}
TABLE_7_1: dict[str, dict[str, float]] = {
    "c51": {"n-atoms": 500, "learning-rate": 4e-4, "exploration-fraction": 0.4, "start-e": 0.4, "learning-starts": 1},
    "os_c51": {"n-atoms": 4, "learning-rate": 5e-4, "exploration-fraction": 0.4, "start-e": 0.4, "learning-starts": 1},
    "qrdqn": {
        "n-quantiles": 100,
        "learning-rate": 5e-4,
        "exploration-fraction": 0.8,
        "start-e": 0.4,
        "learning-starts": 122_880,
    },
    "iqn": {
        "num-quantile-samples": 100,
        "num-tau-samples": 64,  # N' = N = 64, as the table has it
        "learning-rate": 4e-4,
        "exploration-fraction": 0.6,
        "start-e": 0.4,
        "learning-starts": 122_880,
    },
    "fqf": {
        "num-fractions": 128,
        "learning-rate": 0.02,
        "fraction-lr": 1e-8,
        "exploration-fraction": 0.5,
        "start-e": 0.6,
        "learning-starts": 30_700,
    },
}
#: the Table 7.1 settings of FQF that algos/fqf.py's defaults replace
FQF_SCRIPT_DEFAULTS = ("num-fractions", "learning-rate", "fraction-lr")
#: settings counted in environment steps, scaled down with a shorter --total-timesteps
STEP_COUNTS = ("learning-starts", "buffer-size", "target-network-frequency")


def settings(algo: str, total_timesteps: int, fqf_table_settings: bool) -> dict[str, float]:
    """Table 7.1's flags of `algo` for a run of `total_timesteps`: below the thesis's 305,000 the step counts
    shrink in proportion (and the batch to at most the buffer), so that a quick run has the full one's shape."""
    flags = {**TABLE_7_1_COMMON, **TABLE_7_1[algo]}
    if algo == "fqf" and not fqf_table_settings:
        for name in FQF_SCRIPT_DEFAULTS:
            del flags[name]
    if total_timesteps < THESIS_TIMESTEPS:
        for name in STEP_COUNTS:
            flags[name] = max(1, round(flags[name] * total_timesteps / THESIS_TIMESTEPS))
        flags["batch-size"] = min(flags["batch-size"], flags["buffer-size"])
    return flags


def as_flags(flags: dict[str, float]) -> list[str]:
    """``{"batch-size": 1024}`` as command-line flags: ``["--batch-size", "1024"]``."""
    return [part for name, value in flags.items() for part in (f"--{name}", str(value))]


def bench_python(name: str, installs: list[list[str]], why: str) -> Path:
    """The Python of the virtual environment .bench/{name}, built on first use by one
    ``pip install`` per entry of ``installs``."""
    venv = ROOT / ".bench" / name
    python = venv / "bin" / "python"
    if not python.exists():
        print(f"building {venv} ({why}) ...", flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        for packages in installs:
            subprocess.run([str(python), "-m", "pip", "install", "-q", *packages], check=True)
    return python
