"""What a pump policy's worst start-ups consist of: how each episode ended, when each phase of
the start-up did, and how often the flow's hold at its target started again.

Runs a model saved by ``--save-model`` of any of the five ``algos/`` scripts greedily (or, with
``--expert``, the manual expert sequence) on a pump start-up id, episode i from the reset with
seed ``--seed`` + i (by default the 500 plants `scripts/benchmarks/benchmark_risk.py` judges
on), and follows every 0.2 s step, also inside a decision held for several steps. Per episode:

- how it ended (``done``, ``trip``, ``timeout``), its return, time and air
- when the runner was blown out (level switch max), the unit synchronized, the ball valve was
  fully open, the flow first reached its target (2 % band) and the last hold began (the time
  less the hold's timer, FMU output ``flow_target_time``); NaN where it never happened
- ``hold_restarts``: how often the hold's timer went back (the flow left the band after
  having been in it), and the ball valve, air valve and guide vane operations

Then the worst ``--tail`` share of the episodes by return beside the rest, column by column (the
means over the episodes where a phase happened), and, per guide vane opening, the time the flow
spent at its target there, how often its hold restarted (restarts per minute at the target) and
where the flow stood: whether the bad tail is trips, time-outs, flips of the valves or a late
flow, and at which openings the flow cannot be held.

``--hold-opening A`` asks what holding the guide vanes at A (m) would do: from the step the
flow first reaches its target, the vanes move toward A one step of the FMU's ``v_gv`` rate at a
time and then hold, whatever the policy commands for them; every other command stays the
policy's. A policy's decision moves the vanes ``--action-repeat`` steps at once, so it can hold
them only on that coarser grid.

Writes ``tail_anatomy.csv`` (one row per episode) and ``tail_openings.csv`` (per opening: seconds
at the target, restarts, restarts per minute, and the flow's mean deviation from its target and
its standard deviation, in % of the target, after the steps that began there) beside the model or
in ``--out-dir``.

    python scripts/tail_anatomy.py --model benchmarks/risk/pump_iqn_cut/models/neutral__seed1.pt
    python scripts/tail_anatomy.py --model benchmarks/risk/pump_iqn_cut/models/neutral__seed1.pt --hold-opening 0.011
    python scripts/tail_anatomy.py --expert --env-id PumpStartUpNoisy-v0 --out-dir /tmp/expert
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from analysis_common import fmu_parameter_default, out_dir, run_cli, write_csv
from envs import ActionRepeat
from envs.pump_start_up import PumpStartUpEnv, decode_action, encode_action
from evaluate_policy import PolicyArgs, policy_and_env, pump_end

TIMER = "flow_target_time"  # the FMU output that counts the seconds the flow has been at its target in a row


@dataclass
class Args(PolicyArgs):  # --model or --expert, --algo-script, --env-id (a pump start-up id)
    episodes: int = 500
    """the number of episodes"""
    seed: int = 100_000
    """the seed of the first episode's reset; episode i uses seed + i"""
    tail: float = 0.05
    """the share of the episodes, worst returns first, that make the bad tail"""
    hold_opening: float | None = None
    """hold the guide vanes at this opening (m) from the flow's first arrival at its target on"""
    out_dir: str | None = None
    """where tail_anatomy.csv goes (default: the model's folder; the current folder for --expert)"""


@dataclass
class Episode:
    seed: int
    end: str
    episode_return: float
    time: float
    air_g: float
    blown_out: float
    synced: float
    ball_valve_open: float
    first_at_target: float
    final_hold_start: float
    hold_restarts: int
    ball_valve_switches: int
    air_valve_switches: int
    guide_vane_moves: int


def first_time(times: dict, name: str, t: float, reached: bool) -> None:
    if reached and name not in times:
        times[name] = t


def run_episode(env: gym.Env, repeat: int, act, seed: int, hold: tuple[float, float] | None, at_target: dict) -> Episode:
    """One episode, step by step; ``at_target`` gathers, per guide vane opening (rounded to
    µm), the flow after each step that began at the target flow there (its deviation from
    the target, % of it) and the hold's restarts there."""
    pump: PumpStartUpEnv = env.unwrapped
    obs, info = env.reset(seed=seed)
    if TIMER not in info["outputs"]:
        raise SystemExit(f"error: this analysis reads the FMU output {TIMER!r}, the hold's timer; the FMU has none")
    out = pump.task_outputs(info["outputs"])
    times, total, timer, restarts, hold_start = {}, 0.0, 0.0, 0, math.nan
    switches = {"ball_valve_switch": 0, "air_valve_switch": 0, "guide_vane_action": 0}
    ended = False
    while not ended:
        action = act(obs)
        for _ in range(repeat):
            if hold is not None and "first_at_target" in times:
                air, vanes, speed, ball = decode_action(action)
                target, step = hold
                opening = out["guide_vane_opening"]
                vanes = 0 if abs(target - opening) <= step / 2 else int(math.copysign(1, target - opening))
                action = encode_action(air, vanes, speed, ball)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            out = pump.task_outputs(info["outputs"])
            t, new_timer = out["simulation_time"], info["outputs"][TIMER]
            first_time(times, "blown_out", t, out["level_switch_max"] >= 0.5)
            first_time(times, "synced", t, out["synced"] >= 0.5)
            first_time(times, "ball_valve_open", t, out["ball_valve_position"] >= 0.999)
            first_time(times, "first_at_target", t - new_timer, new_timer > 0)  # the timer counts from inside the step
            if timer > 0:  # the step began at the target flow: where the flow went, and whether it left
                cell = at_target.setdefault(round(out["guide_vane_opening"], 6), {"flow": [], "restarts": 0})
                cell["flow"].append(100 * (out["flow_rate"] / pump.target_flow_rate - 1))
                if new_timer < timer and out["episode_done"] < 0.5:  # (once done, the flow may go: no restart)
                    restarts += 1
                    cell["restarts"] += 1
            if new_timer > 0:
                hold_start = t - new_timer
            timer = new_timer
            for name in switches:
                switches[name] += out[name] >= 0.5
            ended = terminated or truncated
            if ended:
                break
    return Episode(
        seed=seed,
        end="FMU error" if "fmu_error" in info else pump_end(out, info),
        episode_return=total,
        time=t,
        air_g=1000 * out["air_mass_total"],
        **{name: times.get(name, math.nan) for name in ("blown_out", "synced", "ball_valve_open", "first_at_target")},
        final_hold_start=hold_start,
        hold_restarts=restarts,
        ball_valve_switches=switches["ball_valve_switch"],
        air_valve_switches=switches["air_valve_switch"],
        guide_vane_moves=switches["guide_vane_action"],
    )


def compare(episodes: list[Episode], tail: float) -> list[str]:
    """The worst ``tail`` share of the episodes beside the rest: ends and column means."""
    order = np.argsort([e.episode_return for e in episodes])
    n_tail = max(1, round(tail * len(episodes)))
    groups = {f"worst {n_tail}": [episodes[i] for i in order[:n_tail]], "the rest": [episodes[i] for i in order[n_tail:]]}
    lines = [f"{'':22s}" + "".join(f"{name:>14s}" for name in groups)]
    for end in ("done", "trip", "timeout"):
        lines.append(f"{end:22s}" + "".join(f"{sum(e.end == end for e in g):>14d}" for g in groups.values()))
    for column in list(Episode.__dataclass_fields__)[2:]:
        values = [[getattr(e, column) for e in g if not math.isnan(getattr(e, column))] for g in groups.values()]
        lines.append(f"{column:22s}" + "".join(f"{np.mean(v):>14.2f}" if v else f"{'never':>14s}" for v in values))
    return lines


def main(args: Args) -> list[Episode]:
    if args.episodes < 1:
        raise SystemExit("error: --episodes must be at least 1")
    if not 0 < args.tail < 1:
        raise SystemExit(f"error: --tail ({args.tail}) is a share of the episodes: it must lie in (0, 1)")
    act, reset_policy, env, name = policy_and_env(args)
    if not isinstance(env.unwrapped, PumpStartUpEnv) or not env.unwrapped.joint_actions:
        env.close()
        raise SystemExit(f"error: {name} is not on a pump start-up id with joint actions; this analysis follows its phases")
    repeat, env = (env.repeat, env.env) if isinstance(env, ActionRepeat) else (1, env)
    pump = env.unwrapped
    hold = None
    if args.hold_opening is not None:
        a_max = fmu_parameter_default(pump, "a_max")
        if not 0 <= args.hold_opening <= a_max:
            env.close()
            raise SystemExit(f"error: --hold-opening ({args.hold_opening}) must lie in [0, {a_max}] m, the vanes' range")
        hold = (args.hold_opening, fmu_parameter_default(pump, "v_gv") * pump.step_size)
    folder = out_dir(args.out_dir, args.model) if args.model else out_dir(args.out_dir or ".", "")
    print(name + ("" if hold is None else f", the guide vanes held at {args.hold_opening} m once the flow is at its target"))
    episodes, at_target = [], {}
    for i in range(args.episodes):
        reset_policy()
        episodes.append(run_episode(env, repeat, act, args.seed + i, hold, at_target))
    env.close()
    print("\n".join(compare(episodes, args.tail)))
    openings = []
    for opening, cell in sorted(at_target.items()):
        seconds = len(cell["flow"]) * pump.step_size
        flow = np.asarray(cell["flow"])
        rate = 60 * cell["restarts"] / seconds
        openings.append(
            (
                round(1000 * opening, 3),
                round(seconds, 1),
                cell["restarts"],
                round(rate, 3),
                round(flow.mean(), 3),
                round(flow.std(), 3),
            )
        )
    print("guide vane opening: seconds at the target flow, restarts of the hold (per minute), the flow's deviation (mean, sd)")
    for row in openings:
        print("  {:6.2f} mm: {:8.1f} s, {:4d} ({:6.2f}), {:+.2f} % ({:.2f} %)".format(*row))
    columns = [
        "opening_mm",
        "seconds_at_target",
        "restarts",
        "restarts_per_minute",
        "flow_deviation_pct",
        "flow_deviation_sd_pct",
    ]
    write_csv(folder / "tail_openings.csv", columns, openings)
    rows = [list(asdict(e).values()) for e in episodes]
    write_csv(folder / "tail_anatomy.csv", list(Episode.__dataclass_fields__), rows)
    print(f"wrote tail_anatomy.csv and tail_openings.csv in {folder}")
    return episodes


if __name__ == "__main__":
    run_cli(main, Args, __doc__)
