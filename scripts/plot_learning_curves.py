"""Learning curves over seeds, per algorithm (thesis Figures 7.2 and 7.7), from TensorBoard.

Reads one scalar (by default ``charts/episodic_return``, the return of every training
episode) from the event files of every run that ``--runs`` matches, and groups the runs
by algorithm: the ``exp_name`` in the run name ``{env_id}__{exp_name}__{seed}__{time}``
(a folder named otherwise is a group of its own). Within a group each run is first
smoothed by a trailing moving average over ``--moving-average`` values, then the runs are
aligned, by episode (the k-th value of every run; runs are cut to the shortest) or by step
(each run interpolated onto the steps where all of them have data), and the figure shows
the mean over the runs as a line and ± one standard deviation (over the runs, ddof = 0)
as a band, drawing every ``--every``-th point. ``--reference`` adds a dashed line: the
best known return of ``BlowOut-v0`` is 97.38, the best valve schedule
(``python scripts/best_schedule.py --max-switches 2``); the manual expert sequence of
``PumpStartUp-v0`` scores -107.0 (``python scripts/expert_baseline.py``).

Writes ``{out}.png`` and ``{out}.csv`` (columns ``algorithm``, ``episode`` or ``step``,
``mean``, ``std``, ``n_runs``: the plotted points).

    python scripts/plot_learning_curves.py --runs "runs/BlowOut-v0__*" \\
        --moving-average 20 --every 20 --reference 97.38 --reference-label "best schedule"
    python scripts/plot_learning_curves.py --runs runs --match "__qrdqn__" --x step
"""

from __future__ import annotations

import glob
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from analysis_common import label, pyplot, run_cli, write_csv


@dataclass
class Args:
    runs: tuple[str, ...] = ("runs/*",)
    """run folders or event files, as globs (quote them); a folder without event files of its own is
    searched for run folders below it"""
    match: str | None = None
    """keep only the runs whose folder name contains this regular expression (e.g. "__(qrdqn|c51)__")"""
    tag: str = "charts/episodic_return"
    """the TensorBoard scalar to plot"""
    x: Literal["episode", "step"] = "episode"
    """align the runs by episode (the k-th value of each run) or by environment step"""
    moving_average: int = 1
    """smooth each run by the mean of its last this many values first (1: no smoothing)"""
    every: int = 1
    """draw (and write) only every this-many-th point"""
    reference: float | None = None
    """a reference return, drawn as a dashed line (e.g. 97.38, the best schedule of BlowOut-v0)"""
    reference_label: str = "reference"
    """the legend entry of the reference line"""
    title: str | None = None
    """the figure's title (default: the environment ids of the runs)"""
    out: str = "learning_curves"
    """the output path without extension: writes {out}.png and {out}.csv"""


@dataclass
class Run:
    path: Path
    env_id: str
    exp_name: str


def parse_run(path: Path) -> Run:
    parts = path.name.split("__")
    if len(parts) >= 4:
        return Run(path, parts[0], parts[1])
    return Run(path, "", path.name)


def find_runs(patterns: tuple[str, ...], match: str | None) -> list[Run]:
    """The run folders (folders holding TensorBoard event files) that the globs match."""
    folders: set[Path] = set()
    for pattern in patterns:
        for hit in map(Path, glob.glob(pattern)):
            if hit.is_file() and "tfevents" in hit.name:
                folders.add(hit.parent)
            elif hit.is_dir():
                folders.update(f.parent for f in hit.rglob("*tfevents*") if f.is_file())
    if match is not None:
        folders = {f for f in folders if re.search(match, f.name)}
    if not folders:
        raise SystemExit(
            f"error: no TensorBoard runs match --runs {' '.join(patterns)}"
            + (f" and --match {match!r}" if match is not None else "")
            + " (a run is a folder with events.out.tfevents.* files, e.g. runs/BlowOut-v0__qrdqn__1__...)"
        )
    return [parse_run(f) for f in sorted(folders)]


def read_scalars(folder: Path, tag: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Steps and values of a scalar in a run's event files, and the scalar tags there are."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder), size_guidance={"scalars": 0})
    events.Reload()
    tags = events.Tags()["scalars"]
    if tag not in tags:
        return np.zeros(0), np.zeros(0), tags
    scalars = events.Scalars(tag)
    return (np.array([s.step for s in scalars], dtype=float), np.array([s.value for s in scalars], dtype=float), tags)


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each point (fewer at the start)."""
    sums = np.cumsum(np.concatenate([[0.0], values]))
    ends = np.arange(1, len(values) + 1)
    starts = np.maximum(ends - window, 0)
    return (sums[ends] - sums[starts]) / (ends - starts)


def align(series: list[tuple[np.ndarray, np.ndarray]], x: str) -> tuple[np.ndarray, np.ndarray]:
    """The common x values and the runs' values on them, ``[n_runs, n_points]``."""
    if x == "episode":
        n = min(len(values) for _, values in series)
        return np.arange(1, n + 1, dtype=float), np.stack([values[:n] for _, values in series])
    low, high = max(steps[0] for steps, _ in series), min(steps[-1] for steps, _ in series)
    grid = np.unique(np.concatenate([steps for steps, _ in series]))
    grid = grid[(grid >= low) & (grid <= high)]
    return grid, np.stack([np.interp(grid, steps, values) for steps, values in series])


def main(args: Args) -> tuple[Path, Path]:
    plt = pyplot()
    if args.moving_average < 1 or args.every < 1:
        raise SystemExit("error: --moving-average and --every must be at least 1")
    runs = find_runs(args.runs, args.match)
    env_ids = sorted({r.env_id for r in runs})
    groups: dict[str, list[tuple[Path, np.ndarray, np.ndarray]]] = {}
    for run in runs:
        steps, values, tags = read_scalars(run.path, args.tag)
        if len(values) == 0:
            print(f"warning: {run.path} has no scalar {args.tag!r} (it has {', '.join(tags) or 'none'}); skipped")
            continue
        name = label(run.exp_name) if len(env_ids) == 1 else f"{run.env_id} {label(run.exp_name)}".strip()
        groups.setdefault(name, []).append((run.path, steps, moving_average(values, args.moving_average)))
    if not groups:
        raise SystemExit(f"error: none of the {len(runs)} matching runs has the scalar {args.tag!r}")

    fig, ax = plt.subplots(figsize=(9, 5))
    rows = []
    for name, members in sorted(groups.items()):
        lengths = {len(values) for _, _, values in members}
        if args.x == "episode" and len(lengths) > 1:
            print(
                f"note: the {name} runs have {min(lengths)} to {max(lengths)} values; "
                f"the curve stops at the shortest, {min(lengths)}"
            )
        xs, ys = align([(steps, values) for _, steps, values in members], args.x)
        if len(xs) == 0:
            raise SystemExit(f"error: the {name} runs share no step range: {[str(p) for p, _, _ in members]}")
        mean, std = ys.mean(0), ys.std(0)
        keep = slice(None, None, args.every)
        (line,) = ax.plot(xs[keep], mean[keep], label=f"{name} ({len(members)} run{'s' * (len(members) > 1)})")
        ax.fill_between(xs[keep], (mean - std)[keep], (mean + std)[keep], color=line.get_color(), alpha=0.25)
        rows += [(name, int(x), m, s, len(members)) for x, m, s in zip(xs[keep], mean[keep], std[keep])]
    if args.reference is not None:
        ax.axhline(
            args.reference, color="black", linestyle="--", linewidth=1, label=f"{args.reference_label} ({args.reference:g})"
        )
    ax.set_xlabel("training episode" if args.x == "episode" else "environment step")
    smoothing = f" (moving average of {args.moving_average})" if args.moving_average > 1 else ""
    ax.set_ylabel(args.tag.rsplit("/", 1)[-1].replace("_", " ") + smoothing)
    ax.set_title(args.title or ", ".join(e for e in env_ids if e) or "learning curves")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    png = out.with_name(out.name + ".png")
    fig.savefig(png, dpi=120)
    plt.close(fig)
    csv_path = write_csv(out.with_name(out.name + ".csv"), ["algorithm", args.x, "mean", "std", "n_runs"], rows)
    print(f"{sum(len(m) for m in groups.values())} runs in {len(groups)} groups; wrote {png} and {csv_path}")
    return png, csv_path


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
