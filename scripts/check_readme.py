"""Run the README's commands and check that they print what the README says they print.

Each check names a command as the README gives it (it must be there, word for word), and the claims the README
makes about its output: a value written once here, with the words around it in the README and in what the command
prints. A check fails when the README lost the command, when the README or the command no longer says the value,
or when the command fails; so the README and the code cannot drift apart unnoticed. The long commands run shortened
where the README's claim holds for a prefix; the quick ones (a few minutes in all on one core) run in the test suite
(tests/test_readme.py), all of them with --all:

    python scripts/check_readme.py          # the quick checks
    python scripts/check_readme.py --all    # and the training runs, the FLE estimate and the figures
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import tyro

REPO = Path(__file__).resolve().parents[1]


@dataclass
class Check:
    name: str
    command: str
    """the command as the README gives it (a fenced block's line, or a Python block's first line)"""
    claims: dict[str, tuple[str | None, str]] = field(default_factory=dict)
    """value -> (its words in the README, its words in the output), each with {} where the value stands; None for the
    README's words: the output must show it, the README gives no number for it"""
    quick: bool = True
    run_instead: str | None = None
    """a shortened form that is run instead of the README's command (its claims must hold for it)"""
    python_block: bool = False
    """the command is the first line of a fenced Python block, which is run whole"""


OPE_IS_TABLE = """\
  IS       104.674 ± 9.838   (ch LB -4.730, t LB 83.309, bca LB 91.424)
  WIS       90.667 ± 0.171
  PDIS      97.816 ± 4.902   (ch LB 27.434, t LB 88.123, bca LB 90.585)
  WPDIS     90.489 ± 0.136
  truth     90.580 ± 0.052 (runs/ope/truth.npz)"""

CHECKS = [
    Check(
        "main command: QR-DQN on the blow-out",
        "python algos/qrdqn.py --env-id BlowOut-v0 --save-model",
        {"94.38": ("ends with its greedy return,\n{} (96.9 %", "greedy return {} over 10 episodes")},
        quick=False,
    ),
    Check(
        "a shipped controller on 100 randomized plants",
        "python scripts/evaluate_policy.py --model models/pump_start_up_qrdqn.pt --env-id PumpStartUpStochastic-v0 --episodes 100",  # noqa: E501
        {
            "100": ("finishes all {} start-ups", "done {}, trips 0"),
            "58.0": ("is done after {} s on average", "time to done mean {} s"),
            "19.6": ("most {} g of air", "air max {} g"),
        },
    ),
    Check(
        "the expert on the same plants",
        "python scripts/evaluate_policy.py --expert --env-id PumpStartUpStochastic-v0 --episodes 100",
        {"82.8": ("(the expert: {} s", "time to done mean {} s"), "36.7": ("s, {} g)", "air max {} g")},
    ),
    Check(
        "a shipped controller on 100 noisy plants",
        "python scripts/evaluate_policy.py --model models/pump_start_up_qrdqn.pt --env-id PumpStartUpStochastic-v0 --episodes 100",  # noqa: E501
        {"61.1": ("never trained on, 100 of 100 in {} s", "time to done mean {} s")},
        run_instead="python scripts/evaluate_policy.py --model models/pump_start_up_qrdqn.pt --env-id PumpStartUpNoisy-v0 --episodes 100",  # noqa: E501
    ),
    Check(
        "load_model in your own code",
        "import sys",
        {"96": ("done, after {} decisions of 0.6 s", "True\ndecisions: {}")},
        python_block=True,
    ),
    Check(
        "the manual expert's baseline",
        "mkdir -p runs && python scripts/expert_baseline.py --csv runs/expert_trajectory.csv",
        {
            "-107.03": ("baseline: return {},", "return {}"),
            "82.4": ("done at {} s, 36.5 g", "done at t = {} s"),
            "36.5": ("s, {} g of air", "air used: {} g"),
        },
    ),
    Check(
        "the FMUs' build",
        "python -m envs.build          # builds what is missing or out of date, prints where each .fmu lies (--force rebuilds)",
        {"BlowOut.fmu": ("fmpy simulate ~/.cache/pumpturbine-drl/{}", "{}")},
        run_instead="python -m envs.build",
    ),
    Check(
        "simulating an FMU with fmpy",
        "mkdir -p runs && fmpy simulate ~/.cache/pumpturbine-drl/BlowOut.fmu --output-file runs/blow_out.csv  # every output, each second",  # noqa: E501
        {"water_level": (None, "{}")},  # the CSV's header: every output of the FMU
        run_instead="mkdir -p runs && fmpy simulate ~/.cache/pumpturbine-drl/BlowOut.fmu --output-file runs/blow_out.csv"
        " && head -1 runs/blow_out.csv",
    ),
    Check(
        "off-policy evaluation: the log, the truth and the estimates",
        "python scripts/ope_is.py --data runs/ope/logged.npz --eval.kind epsilon-greedy \\",
        {OPE_IS_TABLE: ("```\n{}\n```", "{}")},
        run_instead=(
            "python scripts/ope_collect.py --policy.kind epsilon-greedy --policy.model models/blow_out_qrdqn.pt"
            " --policy.epsilon 0.1 --episodes 500 --out runs/ope/logged.npz"
            " && python scripts/ope_collect.py --policy.kind epsilon-greedy --policy.model models/blow_out_qrdqn.pt"
            " --policy.epsilon 0.05 --episodes 2000 --seed 1000000 --out runs/ope/truth.npz"
            " && python scripts/ope_is.py --data runs/ope/logged.npz --eval.kind epsilon-greedy"
            " --eval.model models/blow_out_qrdqn.pt --eval.epsilon 0.05 --truth runs/ope/truth.npz"
        ),
    ),
    Check(
        "off-policy evaluation of the whole distribution (FLE), and doubly robust estimates from it",
        "python scripts/ope_fle.py --data runs/ope/logged.npz --eval.kind epsilon-greedy \\",
        {
            "90.71": ("mean\n{}, std", "mean {}"),
            "2.99": ("std {} against", "std {}"),
            "0.687": ("(W1 {}, 4.7 %", "W1 {}"),
        },
        quick=False,
        run_instead=(
            "python scripts/ope_fle.py --data runs/ope/logged.npz --eval.kind epsilon-greedy"
            " --eval.model models/blow_out_qrdqn.pt --eval.epsilon 0.05 --truth runs/ope/truth.npz"
        ),
    ),
    Check(
        "doubly robust estimates from the fitted values",
        "python scripts/ope_fle.py --data runs/ope/logged.npz --eval.kind epsilon-greedy \\",
        {
            "90.31": ("DR {} ± 0.13", "DR        {}"),
            "90.38": ("WDR {} ± 0.09", "WDR       {}"),
        },
        quick=False,
        run_instead=(
            "python scripts/ope_is.py --data runs/ope/logged.npz --eval.kind epsilon-greedy"
            " --eval.model models/blow_out_qrdqn.pt --eval.epsilon 0.05 --truth runs/ope/truth.npz"
            " --dr-values runs/ope/fle_values.npz"
        ),
    ),
]


def readme_text() -> str:
    return (REPO / "README.md").read_text().replace("−", "-")


def python_block(readme: str, first_line: str) -> str:
    """The fenced Python block of the README whose first line is `first_line`."""
    for block in re.findall(r"```python\n(.*?)```", readme, flags=re.S):
        if block.startswith(first_line + "\n"):
            return block
    raise KeyError(first_line)


def run(check: Check, readme: str) -> list[str]:
    """What is wrong with one check, one line each (nothing: it holds)."""
    problems = []
    if check.command not in readme:
        problems.append(f"the README lacks the command {check.command!r}")
    for value, (in_readme, in_output) in check.claims.items():
        if in_readme is not None and in_readme.format(value) not in readme:
            problems.append(f"the README does not say {in_readme.format(value)!r}")
    if problems:
        return problems
    if check.python_block:  # and how many decisions its episode took, from the simulated time
        counted = 'print("decisions:", -int(-info["outputs"]["simulation_time"] // 0.6))'
        command = [sys.executable, "-c", python_block(readme, check.command) + counted]
    else:
        command = ["bash", "-c", check.run_instead or check.command]
    result = subprocess.run(command, cwd=REPO, capture_output=True, text=True)
    output = (result.stdout + result.stderr).replace("−", "-")
    if result.returncode != 0:
        return [f"the command failed (exit status {result.returncode}): {output[-2000:]}"]
    for value, (_, in_output) in check.claims.items():
        if in_output.format(value) not in output:
            problems.append(f"it printed no {in_output.format(value)!r}; its last lines:\n{output[-1500:]}")
    return problems


@dataclass
class Args:
    all: bool = False
    """run the long checks too (the main command's training, the FLE estimate)"""
    only: str | None = None
    """run only the checks whose name contains this"""


def main(args: Args) -> int:
    readme, failed = readme_text(), 0
    for check in CHECKS:
        if (not args.all and not check.quick) or (args.only and args.only not in check.name):
            continue
        start = time.time()
        problems = run(check, readme)
        print(f"{'FAIL' if problems else 'ok  '} {check.name} ({time.time() - start:.0f} s)", flush=True)
        for problem in problems:
            print("     " + problem.replace("\n", "\n     "))
        failed += bool(problems)
    print(f"{failed} of the checks failed" if failed else "the README says what its commands print")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(tyro.cli(Args)))
