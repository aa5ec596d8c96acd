"""Training speed: environment steps per second of the algorithm scripts, and of SB3-contrib's QRDQN.

1. ``algos/qrdqn.py`` against SB3-contrib's ``QRDQN`` with the same hyperparameters (the
   thesis's Table 7.1: 100 quantiles, batch 1024, a gradient step every 8 steps, ...), the
   same 64 x 64 network and the same environment, on CPU with one thread each. SB3-contrib
   runs in a virtual environment of its own that this script builds under ``.bench/sb3`` on
   first use (``scripts/drivers/sb3_qrdqn_driver.py``), with the same torch and this project installed.
2. Each of the five scripts with its Table 7.1 settings on ``BlowOut-v0``.
3. Each of the five scripts with its defaults (the fast settings) on ``BlowOut-v0`` and
   ``PumpStartUp-v0``, against the rates recorded before the updates were made cheaper
   (``BASELINE_SPS``) or, with ``--baseline-algos-dir``, against another copy of the scripts
   timed in the same run; ``--profile`` adds where an update's time goes (cProfile).
4. ``algos/qrdqn.py`` with its defaults alone and two runs at once, started as from a user's
   shell (no ``OMP_NUM_THREADS``): what a user who trains two seeds at once gets. The scripts
   always train on one torch thread, so this part no longer compares thread counts: the
   comparison with torch's own count went with ``--torch-threads`` (issue 47), and the numbers
   it gave (``benchmarks/speed/README.md``, "Runs side by side", commit ``cadb132``) cannot be rerun with
   today's scripts.

Every run of 1 and 2 trains from ``--learning-starts`` on (Table 7.1's later starts would leave
a short run without a single update), so the rates are those of training, not of collection
alone. The scripts' rate is their own ``charts/SPS`` at the end of the run; SB3's is the steps
of ``model.learn`` over its time.

    python scripts/benchmarks/benchmark_training.py
    python scripts/benchmarks/benchmark_training.py --sb3-env-ids --algos --profile   # only 3, with the split
    python scripts/benchmarks/benchmark_training.py --sb3-env-ids --algos --fast-env-ids   # only 4
"""

from __future__ import annotations

import json
import os
import pstats
import shlex
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from benchmark_common import ALGORITHMS, THESIS_TIMESTEPS, as_flags, bench_python, settings

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Args:
    total_timesteps: int = 10_000
    """environment steps of every timed run"""
    learning_starts: int = 1_024
    """the step training starts at, in every run (one batch of Table 7.1's 1024)"""
    sb3_env_ids: list[str] = field(default_factory=lambda: ["CartPole-v1", "BlowOut-v0"])
    """environments of the qrdqn.py against SB3-contrib comparison (empty: skip it)"""
    algos: list[str] = field(default_factory=lambda: list(ALGORITHMS))
    """scripts to time with their Table 7.1 settings on BlowOut-v0"""
    seed: int = 1
    """seed of every run"""
    fast_env_ids: list[str] = field(default_factory=lambda: list(BASELINE_SPS))
    """environments on which every script of --fast-algos runs with its defaults (empty: skip it)"""
    fast_algos: list[str] = field(default_factory=lambda: list(ALGORITHMS))
    """scripts to time with their defaults"""
    baseline_algos_dir: Optional[str] = None
    """a folder with other copies of the five scripts (say, a checkout of an older commit) to time beside these"""
    fast_flags: str = ""
    """flags added to every run with the defaults, as one string: `--fast-flags="--eval-interval 0"`"""
    profile: bool = False
    """also run each default-settings run under cProfile and print the time per update of its parts"""
    side_by_side_env_ids: list[str] = field(default_factory=lambda: ["BlowOut-v0"])
    """environments on which qrdqn.py runs alone and two at once, as from a user's shell (no OMP_NUM_THREADS; the
    script takes one torch thread itself) (empty: skip it)"""


#: charts/SPS of the scripts with their defaults, 10,000 steps, one at a time on the idle 2-core machine of
#: BENCHMARKS.md, at commit 6534c97 (2026-12-16), before flushing denormals and the C51 softmax changes
BASELINE_SPS = {
    "BlowOut-v0": {"c51": 1412, "os_c51": 1397, "qrdqn": 975, "iqn": 373, "fqf": 267},
    "PumpStartUp-v0": {"c51": 465, "os_c51": 474, "qrdqn": 712, "iqn": 361, "fqf": 270},
}
#: where an update's time goes, by the cProfile entries that hold it
PROFILE_PARTS = {
    "backward": lambda file, name: name == "<method 'run_backward' of 'torch._C._EngineBase' objects>",
    "optimizer": lambda file, name: file.endswith("torch/optim/optimizer.py") and name in ("wrapper", "zero_grad"),
    "loss": lambda file, name: "/algos/" in file and name in ("quantile_huber_loss", "fraction_loss", "target_distribution"),
    "networks": lambda file, name: file.endswith("torch/nn/modules/module.py") and name == "_wrapped_call_impl",
    "environment": lambda file, name: file.endswith("sync_vector_env.py") and name in ("step", "reset"),
}


def one_thread() -> dict:
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def users_shell() -> dict:
    """The environment of a user's own shell: no thread count set for OpenMP or MKL."""
    return {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}


def runs_sps(
    script: Path, env_id: str, flags: list[str], args: Args, profile: Optional[Path] = None, at_once: int = 1, env=None
) -> list[float]:
    """The final charts/SPS of `at_once` runs of `script` on `env_id` with `flags`, started together (one under
    cProfile into `profile` where one is started), each in a folder of its own, with one thread unless `env` says
    otherwise."""
    profiler = ["-m", "cProfile", "-o", str(profile)] if profile else []
    command = [
        sys.executable,
        *profiler,
        str(script),
        "--env-id",
        env_id,
        "--seed",
        str(args.seed),
        "--total-timesteps",
        str(args.total_timesteps),
        *flags,
    ]
    with tempfile.TemporaryDirectory() as directory:
        folders = [Path(directory, str(i)) for i in range(at_once)]
        processes = []
        for folder in folders:
            folder.mkdir()
            processes.append(
                subprocess.Popen(
                    command, cwd=folder, env=env or one_thread(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
                )
            )
        rates = []
        for folder, process in zip(folders, processes):
            _, stderr = process.communicate()
            if process.returncode != 0:
                raise SystemExit(f"error: {' '.join(command)} failed:\n{stderr[-2000:]}")
            (run,) = Path(folder, "runs").iterdir()
            events = EventAccumulator(str(run))
            events.Reload()
            rates.append(events.Scalars("charts/SPS")[-1].value)
        return rates


def run_sps(script: Path, env_id: str, flags: list[str], args: Args, profile: Optional[Path] = None) -> float:
    """The final charts/SPS of one run of `script` on `env_id` with `flags` (under cProfile into `profile`)."""
    return runs_sps(script, env_id, flags, args, profile)[0]


def script_sps(algo: str, env_id: str, args: Args) -> float:
    """The final charts/SPS of one run of algos/{algo}.py with its Table 7.1 settings (training from --learning-starts)."""
    flags = {**settings(algo, THESIS_TIMESTEPS, fqf_table_settings=True), "learning-starts": args.learning_starts}
    quiet = ["--eval-interval", "0"]  # no evaluations, checkpoints or distribution logs: the updates' time alone
    return run_sps(ROOT / "algos" / f"{algo}.py", env_id, quiet + as_flags(flags), args)


def update_split(profile: Path) -> dict[str, float]:
    """Milliseconds per update of each part of PROFILE_PARTS (networks: every forward pass, acting included)."""
    stats = pstats.Stats(str(profile)).stats  # {(file, line, name): (calls, primitive calls, tottime, cumtime, callers)}
    # every script steps one Adam per update (FQF a second optimizer for its fractions as well)
    updates = sum(
        entry[1] for (file, _, name), entry in stats.items() if file.endswith("torch/optim/adam.py") and name == "step"
    )
    split = {"updates": updates}
    for part, matches in PROFILE_PARTS.items():
        seconds = sum(entry[3] for (file, _, name), entry in stats.items() if matches(file, name))
        split[part] = 1000 * seconds / max(updates, 1)
    return split


def sb3_python() -> Path:
    """SB3-contrib with the same torch and this project, in .bench/sb3."""
    return bench_python(
        "sb3",
        [["torch==2.13.0"], ["sb3-contrib==2.7.0", "-e", str(ROOT)]],
        "sb3-contrib 2.7.0 beside torch 2.13.0 and this project",
    )


def sb3_sps(env_id: str, args: Args) -> float:
    command = [
        str(sb3_python()),
        str(ROOT / "scripts" / "drivers" / "sb3_qrdqn_driver.py"),
        "--env-id",
        env_id,
        "--total-timesteps",
        str(args.total_timesteps),
        "--learning-starts",
        str(args.learning_starts),
        "--seed",
        str(args.seed),
    ]
    result = subprocess.run(command, env=one_thread(), capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"error: {' '.join(command)} failed:\n{result.stderr[-2000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])["sps"]


def main(args: Args) -> None:
    for flag, algos in (("--algos", args.algos), ("--fast-algos", args.fast_algos)):
        unknown = sorted(set(algos) - set(ALGORITHMS))
        if unknown:
            raise SystemExit(f"error: unknown {flag} {unknown}; the scripts are {ALGORITHMS}")
    if args.baseline_algos_dir and not all(Path(args.baseline_algos_dir, f"{a}.py").is_file() for a in args.fast_algos):
        raise SystemExit(f"error: --baseline-algos-dir {args.baseline_algos_dir} lacks some of {args.fast_algos} as .py files")
    if not 0 < args.learning_starts < args.total_timesteps:
        raise SystemExit("error: --learning-starts must lie between 0 and --total-timesteps")
    print(f"{args.total_timesteps} steps per run, training from step {args.learning_starts}, CPU, one thread")
    if args.sb3_env_ids:
        print("\nqrdqn.py against SB3-contrib QRDQN (Table 7.1 settings, 64 x 64 network)")
        print(f"{'environment':<16}{'qrdqn.py SPS':>14}{'SB3 SPS':>10}{'ratio':>8}")
        for env_id in args.sb3_env_ids:
            ours, theirs = script_sps("qrdqn", env_id, args), sb3_sps(env_id, args)
            print(f"{env_id:<16}{ours:14.0f}{theirs:10.0f}{ours / theirs:8.2f}", flush=True)
    if args.algos:
        print("\nthe scripts with Table 7.1 settings on BlowOut-v0")
        print(f"{'script':<12}{'SPS':>8}")
        for algo in args.algos:
            print(f"{algo + '.py':<12}{script_sps(algo, 'BlowOut-v0', args):8.0f}", flush=True)
    if args.fast_env_ids and args.fast_algos:
        fast_settings(args)
    if args.side_by_side_env_ids:
        side_by_side(args)


def side_by_side(args: Args) -> None:
    """Part 4: qrdqn.py with its defaults alone and two at once, from a user's shell (on its one torch thread),
    each rate against the run alone."""
    print(
        f"\nqrdqn.py with its defaults from a user's shell (no OMP_NUM_THREADS), one torch thread, on {os.cpu_count()} cores"
    )
    print(f"{'environment':<16}{'runs at once':>13}{'SPS of each':>18}{'of alone':>12}")
    script, flags = ROOT / "algos" / "qrdqn.py", shlex.split(args.fast_flags)
    for env_id in args.side_by_side_env_ids:
        alone = None
        for at_once in (1, 2):
            rates = runs_sps(script, env_id, flags, args, at_once=at_once, env=users_shell())
            alone = alone or rates[0]
            shares = " / ".join(f"{rate / alone:.0%}" for rate in rates)
            print(f"{env_id:<16}{at_once:>13}{' / '.join(f'{r:.0f}' for r in rates):>18}{shares:>12}", flush=True)


def fast_settings(args: Args) -> None:
    """Part 3: the scripts with their defaults against the baseline, and optionally the update's split."""
    baseline = "in this run" if args.baseline_algos_dir else "recorded (BASELINE_SPS)"
    print(f"\nthe scripts with their defaults: SPS now and before ({baseline})")
    print(f"{'environment':<16}{'script':<12}{'SPS':>8}{'before':>8}{'ratio':>7}{'1M steps (min)':>16}")
    flags, splits = shlex.split(args.fast_flags), []
    for env_id in args.fast_env_ids:
        for algo in args.fast_algos:
            script = ROOT / "algos" / f"{algo}.py"
            sps = run_sps(script, env_id, flags, args)
            if args.baseline_algos_dir:
                before = run_sps(Path(args.baseline_algos_dir, f"{algo}.py"), env_id, flags, args)
            else:
                before = BASELINE_SPS.get(env_id, {}).get(algo, float("nan"))
            print(f"{env_id:<16}{algo:<12}{sps:8.0f}{before:8.0f}{sps / before:7.2f}{1e6 / sps / 60:16.0f}", flush=True)
            if args.profile:
                with tempfile.TemporaryDirectory() as directory:
                    profile = Path(directory, "profile")
                    run_sps(script, env_id, flags, args, profile)
                    splits.append((env_id, algo, update_split(profile)))
    if splits:
        print("\nms per update under cProfile (networks: all forward passes, acting included; environment: its steps)")
        print(f"{'environment':<16}{'script':<12}{'updates':>8}" + "".join(f"{part:>12}" for part in PROFILE_PARTS))
        for env_id, algo, split in splits:
            print(f"{env_id:<16}{algo:<12}{split['updates']:8d}" + "".join(f"{split[part]:12.2f}" for part in PROFILE_PARTS))


if __name__ == "__main__":
    main(tyro.cli(Args, description=__doc__))
