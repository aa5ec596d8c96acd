"""Greedy episodes of a trained policy, its physical signals over time (thesis Figures 7.3
and 7.8-7.12), and the terms of its return.

Loads a model saved by ``--save-model`` of any of the five ``algos/`` scripts (the script
is found by the ``exp_name`` saved with the model, or named with ``--algo-script``), runs
``--episodes`` greedy episodes (argmax of the expected return) on the environment it was
trained on (or ``--env-id``), prints each episode's return, discounted return and the
sum of every reward term (``info["reward_terms"]``), and plots the FMU outputs
(``info["outputs"]``, SI units) over simulated time:

- ``BlowOut-v0`` and its variants: the water level as a fraction of w_max with the band
  [level_min, level_max] (0.28 and 0.79) in which the runner counts as blown out, the
  air valve command and position, and the air blown in
- ``PumpStartUp-v0`` and its variants: speed (rpm) with the synchronous speed, torque, flow
  rate with the target and the reward's band around it, air valve, ball valve, guide
  vanes, and the switches of air valve and ball valve and the guide vane moves
- any other environment: each observation component and the action

``--compare`` runs more models on the same environment and draws them beside the first,
each labelled by its algorithm (the five start-ups of the shipped pump controllers, say).

``--quantiles`` is the operator's view of a distributional agent: for ``--model``'s episodes,
at every decision the learnt return distribution of the action it chose (the 5-95 % and
25-75 % bands and the median of the quantiles or atoms) beside the discounted return-to-go
the episode then realised, ``sum_k gamma^k r_{t+k}`` with the run's gamma
(``rollout_quantiles.png``): a realised line outside the bands is a return the agent did
not expect. With 10 episodes or more (``--episodes``, on a noisy plant) a second panel sets,
decision by decision, the width of the learnt 5-95 % band (averaged over the episodes)
beside the 5-95 % range of the return-to-go the episodes realised from there: where the
agent is unsure against where the plant is (the episodes' states differ a little at a
given decision, so the realised range is a shade wider than any one state's).

Writes ``rollout.png`` and ``rollout.csv`` (one row per time point, t = 0 the reset:
``episode``, ``seed``, ``step``, ``time``, ``action``, ``reward``, ``reward_<term>`` for
every reward term, then every FMU output by name in SI units, for the pump start-up also
the four commands and the speed in rpm; with ``--quantiles`` also ``learnt_q05`` ...
``learnt_q95`` and ``return_to_go`` at every decision's row) beside the model, or in
``--out-dir``.

    python scripts/plot_rollout.py --model runs/BlowOut-v0__qrdqn__1__1700000000/qrdqn.pt
    python scripts/plot_rollout.py --model runs/.../qrdqn.pt --parameters w_start 0.3
    python scripts/plot_rollout.py --model runs/.../c51.pt --env-id BlowOutStochastic-v0 --episodes 5
    python scripts/plot_rollout.py --model models/pump_start_up_qrdqn.pt --compare models/pump_start_up_iqn.pt --with-expert
    python scripts/plot_rollout.py --model models/pump_start_up_qrdqn.pt --env-id PumpStartUpNoisy-v0 --quantiles --episodes 50
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis_common import (
    check_fits,
    discounted_return,
    greedy_actions,
    label,
    load_saved_model,
    make_env,
    out_dir,
    pyplot,
    return_distributions,
    run_cli,
    weighted_quantiles,
    write_csv,
)
from envs.blow_out import BlowOutEnv
from envs.fmu_env import FMUEnv
from envs.pump_start_up import ACTION_INPUTS, PumpStartUpEnv, decode_action

RPM_PER_RAD_S = 60 / (2 * math.pi)
BASE_COLUMNS = ("episode", "seed", "step", "time", "action", "reward")
QUANTILE_LEVELS = (0.05, 0.25, 0.5, 0.75, 0.95)
QUANTILE_COLUMNS = tuple(f"learnt_q{round(100 * level):02d}" for level in QUANTILE_LEVELS)


@dataclass
class Args:
    model: str
    """a model file written by --save-model of one of the algos/ scripts (runs/{run_name}/{exp_name}.pt)"""
    algo_script: str | None = None
    """the script that trained the model (default: algos/{exp_name}.py by the exp_name saved with it)"""
    env_id: str | None = None
    """the environment to run the policy on (default: the one it was trained on)"""
    episodes: int = 1
    """the number of greedy episodes, reset with the seeds seed, seed + 1, ..."""
    seed: int = 0
    """the seed of the first episode's reset"""
    parameters: dict[str, float] = field(default_factory=dict)
    """FMU parameters set at every reset, e.g. --parameters w_start 0.3 (the blow-out's initial level, m)"""
    out_dir: str | None = None
    """where rollout.png and rollout.csv go (default: beside the model)"""
    with_expert: bool = False
    """pump start-up ids: also run the manual expert on the same seeds, drawn beside the learnt policy"""
    compare: list[str] = field(default_factory=list)
    """more models, run on --model's environment and drawn beside it, each labelled by its algorithm"""
    quantiles: bool = False
    """also draw, at every decision of --model's episodes, the learnt return distribution of the chosen action
    beside the discounted return-to-go realised from there (rollout_quantiles.png)"""


@dataclass
class Episode:
    seed: int
    rows: list[dict]
    label: str = ""  # who acted, where the figure compares the learnt policy with the expert

    def tag(self, n_episodes: int) -> str:
        """How the legends name this episode."""
        if self.label:
            return f" ({self.label}, seed {self.seed})" if n_episodes > 2 else f" ({self.label})"
        return f" (seed {self.seed})" if n_episodes > 1 else ""

    def series(self, name: str, scale: float = 1.0) -> np.ndarray:
        return np.array([row.get(name, math.nan) for row in self.rows], dtype=float) * scale

    @property
    def time(self) -> np.ndarray:
        return self.series("time")


def run_episode(
    env, act, index: int, seed: int, parameters: dict[str, float], gamma: float, describe=None
) -> tuple[Episode, dict]:
    """One episode of `act` (observation -> action), and a summary of its return. `describe(obs, action)`, if given,
    adds its columns to the row of every decision's observation, and that row gets the return-to-go from it."""
    inner = env.unwrapped
    fmu = isinstance(inner, FMUEnv)
    obs, info = env.reset(seed=seed, options={"parameters": parameters} if parameters else None)

    def row(step: int, obs, info: dict, action=None, reward=None) -> dict:
        # a step of the model is --action-repeat steps of the FMU: the time is the FMU's own
        time = inner.time - inner.start_time if fmu else float(step)
        values = dict(zip(BASE_COLUMNS, (index, seed, step, time, action, reward)))
        values.update({f"reward_{k}": v for k, v in info.get("reward_terms", {}).items()})
        values.update(info.get("outputs", {}))
        if isinstance(inner, PumpStartUpEnv):
            signals = inner.task_outputs(info.get("outputs", {}))
            if action is not None:
                values.update(zip((f"command_{n}" for n in ACTION_INPUTS), decode_action(action)))
            if "rotational_speed" in signals:
                values["rotational_speed_rpm"] = signals["rotational_speed"] * RPM_PER_RAD_S
            values.update(signals)  # by the task's names, should the FMU name them otherwise
        if not fmu:
            values.update({f"obs_{i}": float(x) for i, x in enumerate(np.ravel(obs))})
        return values

    rows, rewards, terms = [row(0, obs, info)], [], {}
    done = False
    while not done:
        action = int(act(obs))
        if describe is not None:
            rows[-1].update(describe(obs, action))
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(float(reward))
        for name, value in info.get("reward_terms", {}).items():
            terms[name] = terms.get(name, 0.0) + value
        rows.append(row(len(rows), obs, info, action, float(reward)))
        done = terminated or truncated
    if describe is not None:
        to_go = 0.0
        for t in reversed(range(len(rewards))):
            to_go = rewards[t] + gamma * to_go
            rows[t]["return_to_go"] = to_go
    end = f"ended by an FMU error: {info['fmu_error']}" if "fmu_error" in info else "terminated" if terminated else "truncated"
    summary = {
        "return": sum(rewards),
        "discounted": discounted_return(rewards, gamma),
        "steps": len(rewards),
        "end": end,
        "terms": terms,
    }
    return Episode(seed, rows), summary


def print_summary(index: int, seed: int, summary: dict, gamma: float) -> None:
    print(
        f"episode {index} (seed {seed}): return {summary['return']:.4f}, discounted (gamma {gamma:g}) "
        f"{summary['discounted']:.4f}, {summary['steps']} steps, {summary['end']}"
    )
    width = max((len(n) for n in summary["terms"]), default=0)
    for name, value in summary["terms"].items():
        print(f"  {name:<{width}}  {value:+.4f}")


def steps_of(ax, episode: Episode, name: str, **kwargs):
    """A command or flag as a step line: row k's value holds over (t_{k-1}, t_k]."""
    return ax.plot(episode.time, episode.series(name), drawstyle="steps-pre", **kwargs)


def legend(ax, most: int = 12) -> None:
    """The axis's legend, its first `most` entries: many episodes would otherwise bury the plot."""
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(handles[:most], labels[:most], fontsize="small", loc="best")


def plot_blow_out(plt, env: BlowOutEnv, episodes: list[Episode], title: str):
    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    for i, ep in enumerate(episodes):
        tag = ep.tag(len(episodes))
        axes[0].plot(ep.time, ep.series("water_level", 1 / env.w_max), label=f"water level{tag}")
        steps_of(axes[1], ep, "action", label=f"command{tag}", color=f"C{i}")
        axes[1].plot(ep.time, ep.series("air_valve_position"), linestyle=":", color=f"C{i}", label=f"position{tag}")
        axes[2].plot(ep.time, ep.series("air_mass_total", 1000), label=f"air blown in{tag}")
    for level, name in ((env.level_max, "blown out below"), (env.level_min, "critical, keep above")):
        axes[0].axhline(level, color="black", linestyle="--", linewidth=1, label=f"{name} {level:g}")
    axes[0].set_ylabel("water level / w_max")
    axes[0].set_ylim(-0.02, 1.05)
    axes[1].set_ylabel("air valve")
    axes[2].set_ylabel("air blown in [g]")
    axes[2].set_xlabel("time [s]")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
        legend(ax)
    return fig


def plot_pump_start_up(plt, env: PumpStartUpEnv, episodes: list[Episode], title: str):
    fig, axes = plt.subplots(3, 3, figsize=(15, 10), sharex=True)
    n_s = next((float(v.start) for v in env.model_description.modelVariables if v.name == "n_s"), None)
    panels = [
        ("rotational_speed", RPM_PER_RAD_S, "speed [rpm]"),
        ("torque", 1.0, "torque [N m]"),
        ("flow_rate", 1.0, "flow rate [m³/s]"),
        ("air_valve_position", 1.0, "air valve"),
        ("ball_valve_position", 1.0, "ball valve"),
        ("guide_vane_opening", 1000.0, "guide vane opening [mm]"),
        ("air_mass_total", 1000.0, "air blown in [g]"),
        ("ball_valve_switch", 1.0, "ball valve switches"),
        ("guide_vane_action", 1.0, "guide vane moves"),
    ]
    commands = {"air_valve_position": "command_air_valve_cmd", "ball_valve_position": "command_ball_valve_cmd"}
    weights = {"ball_valve_switch": env.w4, "guide_vane_action": env.w6}
    for ax, (name, scale, ylabel) in zip(axes.flat, panels):
        for i, ep in enumerate(episodes):
            tag = ep.tag(len(episodes))
            if name.endswith(("switch", "action")):
                # counted from the reward's term: with --action-repeat a row's flag is its last FMU step's only
                times = round(-np.nansum(ep.series(f"reward_{name}")) / weights[name])
                steps_of(ax, ep, name, color=f"C{i}", label=f"{times} times{tag}")
            else:
                ax.plot(ep.time, ep.series(name, scale), color=f"C{i}", label=f"position{tag}" if name in commands else None)
            if name in commands:
                steps_of(ax, ep, commands[name], color=f"C{i}", linestyle=":", label=f"command{tag}")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        if name.endswith(("position", "switch", "action")):
            ax.set_ylim(-0.05, 1.05)
    speed_ax, flow_ax = axes[0, 0], axes[0, 2]
    if n_s is not None:
        speed_ax.axhline(n_s, color="black", linestyle="--", linewidth=1, label=f"synchronous {n_s:g} rpm")
    flow_ax.axhline(env.target_flow_rate, color="tab:orange", linewidth=1, label=f"target {env.target_flow_rate:g}")
    flow_ax.axhspan(
        env.target_flow_rate - env.flow_band,
        env.target_flow_rate + env.flow_band,
        color="tab:orange",
        alpha=0.2,
        label=f"reward band ±{env.flow_band:g}",
    )
    for ax in axes.flat:
        legend(ax)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(title)
    return fig


def learnt_quantiles(model):
    """`describe` for run_episode: the quantiles of `model`'s learnt return distribution of the chosen action."""

    def describe(obs, action: int) -> dict:
        values, weights = return_distributions(model, np.asarray(obs, dtype=np.float32)[None])
        return dict(zip(QUANTILE_COLUMNS, weighted_quantiles(values[0, action], weights[0, action], list(QUANTILE_LEVELS))))

    return describe


def plot_quantiles(plt, episodes: list[Episode], title: str, gamma: float, truncated: int):
    """The first episode's learnt bands with every episode's realised return-to-go; with 10 episodes or more, the
    learnt band's width beside the realised range, decision by decision."""
    compare = len(episodes) >= 10
    fig, axes = plt.subplots(2 if compare else 1, 1, figsize=(10, 8 if compare else 5), sharex=True, squeeze=False)
    first, ax = episodes[0], axes[0, 0]
    t = first.time[:-1]  # the decisions: every row but the episode's last observation
    q05, q25, q50, q75, q95 = (first.series(c)[:-1] for c in QUANTILE_COLUMNS)
    ax.fill_between(t, q05, q95, color="C0", alpha=0.2, linewidth=0, label="learnt 5–95 %")
    ax.fill_between(t, q25, q75, color="C0", alpha=0.4, linewidth=0, label="learnt 25–75 %")
    ax.plot(t, q50, color="C0", label="learnt median")
    for i, ep in enumerate(episodes[1:]):
        label = f"realised, the other {len(episodes) - 1} episodes" if i == 0 else None
        ax.plot(ep.time[:-1], ep.series("return_to_go")[:-1], color="grey", linewidth=0.6, alpha=0.5, label=label)
    ax.plot(t, first.series("return_to_go")[:-1], color="black", label=f"realised return-to-go (seed {first.seed})")
    ax.set_ylabel(f"return from the decision on (γ {gamma:g})")
    ax.set_title(
        title + (f"; {truncated} episode(s) truncated: their return after the time limit is not counted" if truncated else "")
    )
    if compare:
        steps = max(len(ep.rows) for ep in episodes) - 1
        learnt_width, realised_range, time = [], [], []
        for k in range(steps):
            running = [ep for ep in episodes if len(ep.rows) - 1 > k]
            if len(running) < 10:
                break
            rows = [ep.rows[k] for ep in running]
            learnt_width.append(np.mean([row[QUANTILE_COLUMNS[-1]] - row[QUANTILE_COLUMNS[0]] for row in rows]))
            realised = np.quantile([row["return_to_go"] for row in rows], [0.05, 0.95])
            realised_range.append(realised[1] - realised[0])
            time.append(np.mean([row["time"] for row in rows]))
        width_ax = axes[1, 0]
        width_ax.plot(time, learnt_width, color="C0", label="learnt 5–95 % width, mean over the episodes")
        width_ax.plot(time, realised_range, color="black", label="realised 5–95 % range over the episodes")
        width_ax.set_ylabel("spread of the return")
        width_ax.set_ylim(bottom=0)
    for ax in axes[:, 0]:
        ax.grid(alpha=0.3)
        legend(ax)
    axes[-1, 0].set_xlabel("time [s]")
    return fig


def plot_generic(plt, episodes: list[Episode], title: str):
    names = sorted({k for row in episodes[0].rows for k in row if k.startswith("obs_")}, key=lambda k: int(k[4:]))
    fig, axes = plt.subplots(len(names) + 1, 1, figsize=(9, 2 + 1.6 * len(names)), sharex=True, squeeze=False)
    for i, ep in enumerate(episodes):
        for ax, name in zip(axes[:, 0], names):
            ax.plot(ep.series("step"), ep.series(name), color=f"C{i}")
            ax.set_ylabel(f"observation {name[4:]}")
        axes[-1, 0].plot(ep.series("step"), ep.series("action"), drawstyle="steps-pre", color=f"C{i}")
    axes[-1, 0].set_ylabel("action")
    axes[-1, 0].set_xlabel("step")
    axes[0, 0].set_title(title)
    return fig


def main(args: Args) -> tuple[Path, Path]:
    plt = pyplot()
    if args.episodes < 1:
        raise SystemExit("error: --episodes must be at least 1")
    model, saved = load_saved_model(args.model, args.algo_script)
    run_args = saved["args"]
    env_id = args.env_id or run_args["env_id"]
    env = make_env(env_id, saved)
    check_fits(env, saved, env_id)
    inner = env.unwrapped
    policies = [(model, saved, env)]
    for path in args.compare:  # each on the environment as its own run wraps it (its action repeat)
        other, other_saved = load_saved_model(path, None)
        other_env = make_env(env_id, other_saved)
        check_fits(other_env, other_saved, env_id)
        policies.append((other, other_saved, other_env))
    if args.parameters and not isinstance(inner, FMUEnv):
        raise SystemExit(f"error: {env_id} is not an FMU environment; --parameters sets FMU parameters")
    gamma = run_args["gamma"]

    if args.with_expert and not isinstance(inner, PumpStartUpEnv):
        raise SystemExit(f"error: --with-expert needs a pump start-up environment; {env_id} is not one")

    episodes, with_quantiles = [], []
    for policy, policy_saved, policy_env in policies:
        describe = learnt_quantiles(policy) if args.quantiles and policy is model else None

        def greedy(obs, policy=policy):
            return greedy_actions(policy, np.asarray(obs, dtype=np.float32)[None])[0]

        name = label(policy_saved["args"]["exp_name"])
        for i in range(args.episodes):
            episode, summary = run_episode(policy_env, greedy, len(episodes), args.seed + i, args.parameters, gamma, describe)
            if describe is not None:
                with_quantiles.append((episode, summary["end"] == "truncated"))
            if args.compare:
                print(f"{name}:", end=" ")
            print_summary(len(episodes), args.seed + i, summary, gamma)
            episode.label = name if args.compare else "learnt" if args.with_expert else ""
            episodes.append(episode)
        policy_env.close()
    if args.with_expert:  # on the plain environment: the expert decides every FMU step
        expert_env = make_env(env_id, {"args": {**run_args, "action_repeat": 1}})
        expert = expert_env.unwrapped.expert_policy()
        for i in range(args.episodes):
            expert.reset()
            episode, summary = run_episode(expert_env, expert, len(episodes), args.seed + i, args.parameters, gamma)
            print(f"expert, seed {args.seed + i}: return {summary['return']:.4f}, {summary['steps']} steps, {summary['end']}")
            episode.label = "expert"
            episodes.append(episode)
        expert_env.close()

    title = f"{label(run_args['exp_name'])} (seed {run_args['seed']}) greedy on {env_id}"
    if args.compare:
        title = f"{', '.join(label(s['args']['exp_name']) for _, s, _ in policies)} greedy on {env_id}"
    if args.with_expert:
        title += ", beside the manual expert"
    if args.parameters:
        title += ", " + ", ".join(f"{k} = {v:g}" for k, v in args.parameters.items())
    if isinstance(inner, BlowOutEnv):
        fig = plot_blow_out(plt, inner, episodes, title)
    elif isinstance(inner, PumpStartUpEnv):
        fig = plot_pump_start_up(plt, inner, episodes, title)
    else:
        fig = plot_generic(plt, episodes, title)
    fig.tight_layout()
    folder = out_dir(args.out_dir, args.model)
    png = folder / "rollout.png"
    fig.savefig(png, dpi=110)
    plt.close(fig)

    names = list(dict.fromkeys(k for ep in episodes for row in ep.rows for k in row))
    first = [c for c in names if c in BASE_COLUMNS or c.startswith(("reward_", "command_"))]
    columns = first + [c for c in names if c not in first]
    csv_path = write_csv(
        folder / "rollout.csv",
        columns,
        ([("" if row.get(c) is None else row[c]) for c in columns] for ep in episodes for row in ep.rows),
    )
    if args.quantiles:
        truncated = sum(cut for _, cut in with_quantiles)
        quantiles_title = f"{label(run_args['exp_name'])} (seed {run_args['seed']}) on {env_id}: the chosen action's return"
        fig = plot_quantiles(plt, [ep for ep, _ in with_quantiles], quantiles_title, gamma, truncated)
        fig.tight_layout()
        fig.savefig(folder / "rollout_quantiles.png", dpi=110)
        plt.close(fig)
        print(f"wrote {folder / 'rollout_quantiles.png'}")
    print(f"wrote {png} and {csv_path}")
    return png, csv_path


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
