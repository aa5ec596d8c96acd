"""Figures of the pump start-up benchmark, from the ``curves.csv`` that
``benchmark_pump_start_up.py`` writes (every greedy evaluation during training, and the
training diagnostics every 1,000 decisions).

``--figure curves``: per script, the share of the 10 greedy start-ups during training that were
done, and their mean return beside the expert's, one line per seed, for one ``--variant``, or for
each script its own (``--variant qrdqn=no-margin-no-share iqn=margin-fade-0.5 ...``: the recipe
file picks different levers per script).

``--figure diagnosis``: why a run loses the start-up, runs of several variants side by side:
the greedy return, the learnt value at the start state of the expert's first command (air
valve open, action 16) and of doing nothing for one decision (action 4) beside what doing
nothing to the time-out is worth there (the value below which waiting wins), the expected TD
error, the margin loss on the demonstrations, their share of each batch, and the gap between
the online and the target network's expected returns.

    python scripts/benchmarks/plot_pump_start_up.py --figure curves --variant recipe
    python scripts/benchmarks/plot_pump_start_up.py --figure curves --variant no-margin-no-share c51=share os_c51=share iqn=margin-fade-0.5
    python scripts/benchmarks/plot_pump_start_up.py --figure diagnosis --variant first-recipe margin+share --algos qrdqn iqn --seeds 1
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # scripts/, where the shared modules are
from analysis_common import pyplot, run_cli

#: the expert's mean return on the plants of the training evaluations (seeds 1-10), BENCHMARKS.md §6
EXPERT_RETURN = -107.4
#: the discounted return of doing nothing to the time-out from the start (plants 1-10, a decision every 0.6 s), per γ
WAITING_VALUES = {0.995: -128.8, 0.998: -209.2}
DIAGNOSIS_PANELS = [
    ("eval/greedy_return", "greedy return (10 plants)"),
    ("start_q", "learnt Q at the start: air valve open (solid), wait (dotted)"),
    ("losses/td_error", "|expected TD error|"),
    ("losses/margin_loss", "margin loss on the demonstrations"),
    ("charts/demo_share", "demonstrations' share of a batch"),
    ("losses/target_gap", "|Q online − Q target|"),
]


@dataclass
class Args:
    curves: str = "benchmarks/pump_start_up/curves.csv"
    """the curves.csv of a benchmark run"""
    figure: Literal["curves", "diagnosis"] = "curves"
    """the learning curves of one variant, or the diagnosis of several"""
    variant: list[str] = field(default_factory=lambda: ["recipe"])
    """the variants (the benchmark's --variant) to draw; curves draws, for each script, its own ALGO=VARIANT, else
    the first plain one"""
    algos: list[str] = field(default_factory=lambda: ["c51", "os_c51", "qrdqn", "iqn", "fqf"])
    """the scripts to draw (those without rows are left out)"""
    seeds: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5, 6])
    """the seeds to draw"""
    out: str | None = None
    """the PNG to write (default: next to the CSV, pump_start_up_{figure}.png)"""


def read_curves(path: str) -> dict[tuple[str, int, str], dict[str, tuple[list[int], list[float]]]]:
    """(algo, seed, variant) -> tag -> (steps, values), in step order."""
    if not Path(path).is_file():
        raise SystemExit(f"error: --curves {path}: no such file (scripts/benchmarks/benchmark_pump_start_up.py writes it)")
    series = defaultdict(lambda: defaultdict(list))
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            series[(row["algo"], int(row["seed"]), row["variant"])][row["tag"]].append((int(row["step"]), float(row["value"])))
    return {run: {tag: tuple(map(list, zip(*sorted(points)))) for tag, points in tags.items()} for run, tags in series.items()}


def variant_of(algo: str, variants: list[str]) -> str | None:
    """The variant to draw for `algo`: its own ALGO=VARIANT entry, else the first entry without one."""
    for entry in variants:
        name, _, variant = entry.partition("=")
        if variant and name == algo:
            return variant
    return next((entry for entry in variants if "=" not in entry), None)


def plot_curves(series, args: Args, plt):
    variants = {algo: variant_of(algo, args.variant) for algo in args.algos}
    algos = [a for a in args.algos if any(run[0] == a and run[2] == variants[a] for run in series)]
    if not algos:
        raise SystemExit(f"error: no runs of --variant {' '.join(args.variant)} for {args.algos} in {args.curves}")
    fig, axes = plt.subplots(2, len(algos), figsize=(3.2 * len(algos), 5.2), sharex=True, squeeze=False)
    for column, algo in enumerate(algos):
        top, bottom = axes[0, column], axes[1, column]
        for (run_algo, seed, run_variant), tags in sorted(series.items()):
            if run_algo != algo or run_variant != variants[algo] or seed not in args.seeds:
                continue
            for axis, tag in ((top, "eval/success_rate"), (bottom, "eval/greedy_return")):
                if tag in tags:
                    steps, values = tags[tag]
                    # a seed's colour is the same in every panel, whichever seeds a script ran
                    axis.plot([3 * s / 1000 for s in steps], values, lw=1, color=f"C{(seed - 1) % 10}", label=f"seed {seed}")
        # a variant's levers, one a line: long names would run into the next panel's
        levers = "\n+".join(variants[algo].split("+"))
        top.set_title(algo if len(set(variants[a] for a in algos)) == 1 else f"{algo}: {levers}", fontsize=8)
        top.set_ylim(-0.05, 1.05)
        top.axhline(0.9, color="grey", ls=":", lw=0.8)
        bottom.axhline(EXPERT_RETURN, color="k", ls="--", lw=0.8, label="expert")
        bottom.set_ylim(-450, -60)
        bottom.set_xlabel("FMU steps (thousands)")
    axes[0, 0].set_ylabel("start-ups done")
    axes[1, 0].set_ylabel("greedy return")
    max(axes[1], key=lambda axis: len(axis.get_lines())).legend(fontsize=7)  # the panel with the most seeds
    shown = {variants[algo] for algo in algos}
    name = shown.pop() if len(shown) == 1 else "each script with its own levers (above its panels)"
    fig.suptitle(f"{name}: greedy evaluations during training, 10 randomized plants each")
    fig.tight_layout()
    return fig


def plot_diagnosis(series, args: Args, plt):
    runs = [run for run in sorted(series) if run[0] in args.algos and run[1] in args.seeds and run[2] in args.variant]
    if not runs:
        raise SystemExit(f"error: no runs of --variant {args.variant} for {args.algos} in {args.curves}")
    fig, axes = plt.subplots(2, 3, figsize=(13, 6.5), sharex=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for (tag, title), axis in zip(DIAGNOSIS_PANELS, axes.flat):
        for color, run in zip(colors, runs):
            tags, name = series[run], f"{run[0]} seed {run[1]}, {run[2]}"
            if tag == "start_q":
                for action, style in (("start_q/16", "-"), ("start_q/4", ":")):
                    if action in tags:
                        steps, values = tags[action]
                        axis.plot([3 * s / 1000 for s in steps], values, style, color=color, lw=1.2)
            elif tag in tags:
                steps, values = tags[tag]
                axis.plot([3 * s / 1000 for s in steps], values, color=color, lw=1.2, label=name)
        axis.set_title(title, fontsize=9)
    axes[0, 0].axhline(EXPERT_RETURN, color="k", ls="--", lw=0.8, label="expert")
    for (gamma, value), style in zip(WAITING_VALUES.items(), ("--", "-.")):
        axes[0, 1].axhline(value, color="grey", ls=style, lw=0.8, label=f"doing nothing to the time-out, γ {gamma}")
    axes[0, 1].legend(fontsize=7)
    axes[0, 0].set_ylim(-700, -60)
    axes[0, 0].legend(fontsize=7)
    for axis in axes[1]:
        axis.set_xlabel("FMU steps (thousands)")
    fig.suptitle("PumpStartUpStochastic-v0 over training: runs that lose the start-up beside runs that keep it")
    fig.tight_layout()
    return fig


def main(args: Args) -> Path:
    plt = pyplot()
    series = read_curves(args.curves)
    fig = (plot_curves if args.figure == "curves" else plot_diagnosis)(series, args, plt)
    out = Path(args.out or Path(args.curves).with_name(f"pump_start_up_{args.figure}.png"))
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
