"""What every algos/ script promises, as checks that each script's test file runs on it.

The scripts repeat each other on purpose (one self-contained file per algorithm); their
tests need not: running a script, reading its TensorBoard events, the counting environment
of the collection loop, and the checks every script must pass live here once.
"""

import contextlib
import inspect
import io
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import tyro
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from envs import make_env
from envs.blow_out import BlowOutEnv

ALGOS_DIR = Path(__file__).resolve().parents[1] / "algos"
CLEANRL_TAGS = {
    "charts/episodic_return",
    "charts/episodic_length",
    "charts/SPS",
    "charts/epsilon",
    "losses/loss",
    "losses/q_values",
    "eval/episodic_return",
    "eval/greedy_return",
}
#: what a run logs to tell why it learns or not (every script, every environment)
DIAGNOSTIC_TAGS = {"losses/td_loss", "losses/td_error", "losses/target_gap", "charts/demo_share", "start_q/0"}
#: on the pump start-up, the smoke run trains with the demonstration levers on
PUMP_DEMO_FLAGS = [
    "--demo-episodes", "1", "--demo-margin", "1.0", "--demo-margin-fade", "0.5",
    "--demo-batch-share", "0.5", "--demo-n-step", "1", "--n-step", "3", "--n-step-cut", "exploration",
]  # fmt: skip
HISTOGRAM_TAG = "distributions/start_state_return"
ENV_IDS = ["CartPole-v1", "BlowOut-v0", "PumpStartUp-v0"]
#: flags no script accepts, with what its message must say (the scripts' own ones are in their test files)
COMMON_BAD_FLAGS = [
    pytest.param(["--batch-size", "256", "--buffer-size", "128"], "lower the batch size or enlarge the buffer", id="batch"),
    pytest.param(
        ["--learning-starts", "1000", "--total-timesteps", "1000"], "must be below --total-timesteps", id="learning_starts"
    ),
    pytest.param(["--eval-interval", "-1"], "--eval-interval (-1) must be >= 0", id="eval_interval"),
    pytest.param(["--env-id", "Pendulum-v1"], "needs a Discrete one", id="actions"),
    pytest.param(["--env-id", "CartPol-v1"], "cannot make --env-id CartPol-v1", id="env_id"),
    pytest.param(
        ["--env-kwargs", "no_such_argument", "1"], "cannot make --env-id CartPole-v1 with --env-kwargs", id="env_kwargs"
    ),
    pytest.param(["--n-step", "0"], "--n-step (0) must be >= 1", id="n_step"),
    pytest.param(["--gamma", "1.5"], "--gamma (1.5) must lie in (0, 1]", id="gamma"),
    pytest.param(["--learning-rate", "0"], "--learning-rate (0.0) must be positive", id="learning_rate"),
    pytest.param(["--end-e", "-0.1"], "--end-e (-0.1) must lie in [0, 1]", id="epsilon"),
    pytest.param(["--eval-episodes", "0"], "--eval-episodes (0) must be >= 1", id="eval_episodes"),
    pytest.param(["--num-envs", "0"], "--num-envs, --train-frequency and --target-network-frequency", id="num_envs"),
    pytest.param(["--demo-margin", "-1"], "--demo-margin (-1.0) must be >= 0", id="demo_margin"),
    pytest.param(["--action-repeat", "0"], "--action-repeat (0)", id="action_repeat"),
    pytest.param(
        ["--demo-episodes", "2"],
        "--demo-episodes needs an environment with an expert policy; CartPole-v1 has none",
        id="demo_episodes",
    ),
    pytest.param(["--demo-batch-share", "0.25"], "needs --demo-episodes (0)", id="demo_batch_share"),
    pytest.param(["--demo-n-step", "0"], "--demo-n-step (0) must be >= 1", id="demo_n_step"),
    pytest.param(["--policy-averaging", "1.5"], "--policy-averaging (1.5) must be in [0, 1]", id="policy_averaging"),
    pytest.param(["--demo-margin-fade", "0"], "--demo-margin-fade (0.0) must lie in (0, 1]", id="demo_margin_fade"),
]
#: a run of a few thousand steps that passes every logging interval at least twice
SMOKE_FLAGS = [
    "--total-timesteps",
    "3000",
    "--learning-starts",
    "500",
    "--batch-size",
    "64",
    "--buffer-size",
    "3000",
    "--target-network-frequency",
    "500",
    "--eval-interval",
    "1000",
    "--save-model",
    "--eval-episodes",
    "2",
]


def run_script(script: str, cwd: Path, *flags: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python algos/{script}.py *flags`` in ``cwd``."""
    # one intra-op thread: with small tensors on a shared 2-core CI machine more threads only wait on each other
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, str(ALGOS_DIR / f"{script}.py"), *flags],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def run_in_process(script: str, cwd: Path, *flags: str) -> str:
    """``python algos/{script}.py *flags`` in ``cwd`` as its command line parses and runs them, but in this process:
    a new process spends 4-5 s on importing torch and, at its first optimizer, torch._dynamo. What it printed."""
    from conftest import load_script

    module, printed, here = load_script(f"algos/{script}.py"), io.StringIO(), os.getcwd()
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(printed):
            module.main(module.parse_args(list(flags)))
    finally:
        os.chdir(here)
    return printed.getvalue()


def read_events(tmp_path: Path) -> tuple[Path, EventAccumulator]:
    """The one run folder under ``tmp_path/runs`` and its TensorBoard events, all of them."""
    (run_dir,) = (tmp_path / "runs").iterdir()
    events = EventAccumulator(str(run_dir), size_guidance={"scalars": 0, "histograms": 0})
    events.Reload()
    return run_dir, events


class CounterEnv(gym.Env):
    """obs = [t, episode]; even episodes terminate at t = 4, odd ones are truncated by the time limit (6)."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self):
        self.episode = -1

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode += 1
        self.t = 0
        return np.array([self.t, self.episode], np.float32), {}

    def step(self, action):
        self.t += 1
        terminated = self.episode % 2 == 0 and self.t == 4
        info = {"reward_terms": {"alive": 1.0, "bonus": 0.5}}
        return np.array([self.t, self.episode], np.float32), 1.0, terminated, False, info


gym.register("CounterEnv-v0", entry_point=CounterEnv, max_episode_steps=6)


def check_collection(module, tmp_path: Path, monkeypatch, **size_args) -> None:
    """Two CounterEnvs for 60 steps: every transition stored, the next state never a reset
    observation, truncations bootstrapped, reward terms summed per episode."""
    stored = record_transitions(module, monkeypatch)
    monkeypatch.chdir(tmp_path)
    module.main(
        module.Args(
            env_id="CounterEnv-v0",
            total_timesteps=60,
            num_envs=2,
            learning_starts=10,
            batch_size=8,
            buffer_size=64,
            target_network_frequency=10,
            eval_interval=0,
            cuda=False,
            gamma=0.9,
            **size_args,
        )
    )

    obs, next_obs, rewards, discounts = (np.array(x) for x in zip(*stored))
    assert len(obs) == 60  # every iteration stores one transition per env, none is skipped
    np.testing.assert_array_equal(next_obs[:, 0], obs[:, 0] + 1)  # never a reset observation
    np.testing.assert_array_equal(next_obs[:, 1], obs[:, 1])
    ends_by_termination = (next_obs[:, 0] == 4) & (next_obs[:, 1] % 2 == 0)
    np.testing.assert_allclose(discounts, np.where(ends_by_termination, 0.0, 0.9), rtol=1e-6)  # truncation at t = 6 bootstraps
    assert (next_obs[:, 0] == 6).any()

    _, events = read_events(tmp_path)
    lengths = [e.value for e in events.Scalars("charts/episodic_length")]
    assert set(lengths) == {4, 6}
    assert [e.value for e in events.Scalars("reward_terms/alive")] == lengths
    assert [e.value for e in events.Scalars("reward_terms/bonus")] == [0.5 * n for n in lengths]


def short_run(module, exp_name: str, **flags) -> Path:
    """A short run of the script in the working directory, by default 200 steps on CounterEnv with a checkpoint at
    its end (flags override any of it); its run folder."""
    settings = dict(
        env_id="CounterEnv-v0", total_timesteps=200, learning_starts=10, batch_size=8, buffer_size=200,
        eval_interval=200, eval_episodes=1, cuda=False,
    )  # fmt: skip
    module.main(module.Args(exp_name=exp_name, **{**settings, **flags}))
    (run_dir,) = Path("runs").glob(f"*__{exp_name}__*")
    return run_dir.resolve()


def check_kappa_end(module, tmp_path: Path, monkeypatch, **size_args) -> None:
    """--kappa-end 0.3: the quantile Huber loss gets kappa 1 at every update before the run's last tenth (step 180 of
    200) and 0.3 from there on; without --kappa-end, 1 to the end."""
    monkeypatch.chdir(tmp_path)
    loss_fn = module.quantile_huber_loss
    kappas = []

    def recording_loss(*args, **kwargs):
        kappas.append(inspect.signature(loss_fn).bind(*args, **kwargs).arguments["kappa"])
        return loss_fn(*args, **kwargs)

    monkeypatch.setattr(module, "quantile_huber_loss", recording_loss)
    flags = dict(eval_interval=0, train_frequency=1, **size_args)
    short_run(module, "kappa_end", kappa_end=0.3, **flags)
    updates = 200 - 10 - 1  # one a step, from the step after --learning-starts (10) to the last (199)
    assert len(kappas) == updates and kappas == [1.0] * (180 - 11) + [0.3] * (updates - (180 - 11))
    kappas.clear()
    short_run(module, "kappa_throughout", **flags)
    assert kappas == [1.0] * updates
    args = module.Args(total_timesteps=1000, kappa_end=0.1)
    assert [module.huber_threshold(args, step) for step in (0, 899, 900, 999)] == [1.0, 1.0, 0.1, 0.1]


def check_n_step_cut_off_greedy(module, tmp_path: Path, monkeypatch, **size_args) -> None:
    """--n-step-cut off-greedy (with --policy-averaging 0.25 and ε 0.5): each step goes into the buffer marked as the
    one its n-step returns stop before exactly where its action is not the averaged network's greedy choice in that
    state at that step, so a random action that happens to be the greedy one does not stop them (the buffer's
    cutting itself: test_replay_buffer.py)."""
    agent_class = getattr(module, "FQF", None) or getattr(module, "QNetwork", None) or module.QuantileNetwork
    q_values, add, update = agent_class.q_values, module.ReplayBuffer.add, module.polyak_update
    events, averaged_networks = [], set()

    def recording_q_values(self, obs, *rest, **kwargs):
        values = q_values(self, obs, *rest, **kwargs)
        if len(obs) == 1:
            events.append(("choice", self, obs.numpy().copy(), values.argmax(1).item()))
        return values

    def recording_add(self, obs, actions, next_obs, rewards, terminations, truncations, fmu_errors, cut=None, **kw):
        events.append(("step", obs.copy(), int(actions[0]), bool(cut[0])))
        add(self, obs, actions, next_obs, rewards, terminations, truncations, fmu_errors, cut, **kw)

    def recording_update(online, averaged, weight):
        if weight == 0.25:
            averaged_networks.add(averaged)
        update(online, averaged, weight)

    monkeypatch.setattr(agent_class, "q_values", recording_q_values)
    monkeypatch.setattr(module.ReplayBuffer, "add", recording_add)
    monkeypatch.setattr(module, "polyak_update", recording_update)
    monkeypatch.chdir(tmp_path)
    short_run(
        module, "off_greedy", eval_interval=0, start_e=0.5, end_e=0.5, n_step=3, policy_averaging=0.25,
        n_step_cut="off-greedy", **size_args,
    )  # fmt: skip
    (averaged,) = averaged_networks
    marks, last_choice, averaged_reads = [], None, 0
    for event in events:
        if event[0] == "choice" and event[1] is averaged:
            last_choice, averaged_reads = event[2:], averaged_reads + 1
        elif event[0] == "step":
            _, obs, action, stops = event
            choice_obs, greedy_action = last_choice
            assert np.array_equal(choice_obs, obs)  # the choice was read in this step's state
            marks.append((action != greedy_action, stops))
    assert len(marks) == 200
    assert all(off_greedy == stops for off_greedy, stops in marks)
    assert 0 < sum(stops for _, stops in marks) < len(marks)
    # one read a step (IQN and FQF read the start state once more for its log at step 0)
    assert 200 <= averaged_reads <= 201


def check_policy_averaging(module, tmp_path: Path, monkeypatch, **size_args) -> None:
    """--policy-averaging 0.25: from a copy of the initial network, after every update the averaged weights move a
    quarter of the way towards the online ones (recomputed here in float64 from the online weights after each
    update); the evaluations during training act with the averaged network and the saved model is it, while the
    online network trains exactly as without the flag."""
    averaged_updates, evaluated = [], []
    update, greedy_returns = module.polyak_update, module.greedy_returns

    def recording_update(online, averaged, weight):
        if weight == 0.25:  # the target network's updates copy (--tau 1)
            if not averaged_updates:
                initial = [param.detach().double().clone() for param in averaged.parameters()]
                averaged_updates.append((averaged, initial))
            averaged_updates.append([param.detach().double().clone() for param in online.parameters()])
        update(online, averaged, weight)

    def recording_greedy_returns(model, *rest, **kwargs):
        evaluated.append(model)
        return greedy_returns(model, *rest, **kwargs)

    monkeypatch.setattr(module, "polyak_update", recording_update)
    monkeypatch.setattr(module, "greedy_returns", recording_greedy_returns)
    monkeypatch.chdir(tmp_path)
    plain_dir, averaged_dir = (
        short_run(
            module, f"averaging_{averaging}", eval_interval=100, eval_episodes=1, save_model=True,
            policy_averaging=averaging, **size_args,
        )
        for averaging in (0.0, 0.25)
    )  # fmt: skip
    (averaged, expected), *online_weights = averaged_updates
    assert len(online_weights) == (200 - 11) // 4  # an update every 4 steps after learning starts
    for weights in online_weights:
        expected = [average + 0.25 * (weight - average) for average, weight in zip(expected, weights)]
    for average, param in zip(expected, averaged.parameters()):
        assert torch.allclose(param.double(), average, rtol=0, atol=1e-6)

    assert evaluated[-2] is averaged and evaluated[-1] is averaged  # the last evaluation during training, and the final one
    saved, _ = module.load_model(str(averaged_dir / "averaging_0.25.pt"))
    averaged_state = averaged.state_dict()
    assert all(torch.equal(weights, averaged_state[name]) for name, weights in saved.state_dict().items())
    plain, with_averaging = (torch.load(path / "checkpoint.pt", weights_only=False) for path in (plain_dir, averaged_dir))
    assert "averaged_network" not in plain and "averaged_agent" not in plain
    for name, weights in plain["q_network"].items():
        assert torch.equal(weights, with_averaging["q_network"][name]), name


def record_transitions(module, monkeypatch) -> list[tuple]:
    """Every transition the script's replay buffer stores from now on: (obs, next_obs, reward, discount)."""
    stored = []
    store = module.ReplayBuffer._store

    def recording_store(self, pending, last_obs, terminated, demo):
        store(self, pending, last_obs, terminated, demo)
        i = (self.pos - 1) % self.capacity
        stored.append((self.obs[i].copy(), self.next_obs[i].copy(), float(self.rewards[i]), float(self.discounts[i])))

    monkeypatch.setattr(module.ReplayBuffer, "_store", recording_store)
    return stored


def check_n_step_transitions(module, tmp_path: Path, monkeypatch, **size_args) -> None:
    """--n-step 3 on CounterEnvs (reward 1 a step): s_t -> s_t+3 with 1 + γ + γ², γ³; fewer steps, and
    discount 0 after a termination, at the end of an episode; none past it."""
    stored = record_transitions(module, monkeypatch)
    monkeypatch.chdir(tmp_path)
    module.main(
        module.Args(
            env_id="CounterEnv-v0",
            total_timesteps=60,
            num_envs=2,
            learning_starts=10,
            batch_size=8,
            buffer_size=64,
            target_network_frequency=10,
            eval_interval=0,
            cuda=False,
            gamma=0.9,
            n_step=3,
            **size_args,
        )
    )
    assert len(stored) > 40
    for obs, next_obs, reward, discount in stored:
        assert next_obs[1] == obs[1]  # within one episode
        k = next_obs[0] - obs[0]
        episode_end = 4 if obs[1] % 2 == 0 else 6
        assert k == min(3, episode_end - obs[0])
        assert reward == pytest.approx(sum(0.9**i for i in range(int(k))))
        terminal = next_obs[0] == 4 and obs[1] % 2 == 0
        assert discount == pytest.approx(0.0 if terminal else 0.9**k)


class FailingBlowOutEnv(BlowOutEnv):
    """The real blow-out FMU, made to fail (a NaN leakage coefficient) at the 5th step of every second episode."""

    def __init__(self):
        super().__init__()
        self.episode, self.steps = -1, 0

    def reset(self, *, seed=None, options=None):
        self.episode, self.steps = self.episode + 1, 0
        return super().reset(seed=seed, options=options)

    def step(self, action):
        self.steps += 1
        if self.episode % 2 == 1 and self.steps == 5:
            self.set_values({"k_leak": -1.0})
        return super().step(action)


gym.register("FailingBlowOut-v0", entry_point=FailingBlowOutEnv, max_episode_steps=10)


def check_fmu_errors_stay_out_of_the_buffer(module, tmp_path: Path, monkeypatch, **size_args) -> None:
    """Episodes of 10 steps, every second one cut by an FMU error at its 5th step: the failed steps
    are counted and reported, and none of them is stored (there is no next state to learn from)."""
    stored = record_transitions(module, monkeypatch)
    monkeypatch.chdir(tmp_path)
    module.main(
        module.Args(
            env_id="FailingBlowOut-v0",
            total_timesteps=59,
            learning_starts=10,
            batch_size=8,
            buffer_size=64,
            target_network_frequency=10,
            eval_interval=0,
            cuda=False,
            **size_args,
        )
    )
    # 59 steps: episodes of 10, 5 (failed), 10, 5 (failed), 10, 5 (failed), 10, 4 (running)
    assert len(stored) == 59 - 3
    assert not any(np.array_equal(obs, next_obs) and reward == 0.0 for obs, next_obs, reward, _ in stored)
    _, events = read_events(tmp_path)
    assert [e.value for e in events.Scalars("charts/fmu_failures")] == [1, 2, 3]


def check_bad_flags(module, tmp_path: Path, monkeypatch, flags: list[str], message: str) -> None:
    """The flags stop the script before anything is written, with the message."""
    monkeypatch.chdir(tmp_path)
    env_flags = [] if "--env-id" in flags else ["--env-id", "CartPole-v1"]
    with pytest.raises(SystemExit) as exit_info:
        module.main(tyro.cli(module.Args, args=[*env_flags, *flags]))
    assert message in str(exit_info.value.code)
    assert not (tmp_path / "runs").exists()


def check_bad_flag_from_the_command_line(script: str, tmp_path: Path) -> None:
    result = run_script(script, tmp_path, "--env-id", "CartPole-v1", "--batch-size", "256", "--buffer-size", "128")
    assert result.returncode != 0
    assert "--batch-size (256) is larger than --buffer-size (128)" in result.stderr
    assert not (tmp_path / "runs").exists()


#: a blow-out run long enough to be stopped after training has started, reporting its step at every evaluation
INTERRUPT_FLAGS = [
    "--env-id",
    "BlowOut-v0",
    "--total-timesteps",
    "3000",
    "--learning-starts",
    "500",
    "--batch-size",
    "64",
    "--buffer-size",
    "3000",
    "--target-network-frequency",
    "500",
    "--eval-interval",  # a line every 500 steps at least: each signal is sent at a known point of the run
    "500",
    "--eval-episodes",
    "1",
    "--save-model",
    "--policy-averaging",  # the averaged network resumes too: the saved model is it
    "0.01",
]


def stop_with_signal(script: str, cwd: Path, signum: int, after_step: int, *flags: str) -> tuple[int, str]:
    """Start ``algos/{script}.py`` in ``cwd``, send it ``signum`` once a line it prints passes ``after_step``;
    its exit status and everything it printed."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    process = subprocess.Popen(
        [sys.executable, str(ALGOS_DIR / f"{script}.py"), *flags],
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    printed = []
    for line in process.stdout:
        printed.append(line)
        step = re.match(r"(?:global_)?step[ =](\d+)", line)
        if step and int(step.group(1)) >= after_step:
            process.send_signal(signum)
            break
    printed.append(process.stdout.read())
    return process.wait(timeout=120), "".join(printed)


def episodic_returns(run_dir: Path) -> list[tuple[int, float]]:
    events = EventAccumulator(str(run_dir), size_guidance={"scalars": 0})
    events.Reload()
    return [(e.step, e.value) for e in events.Scalars("charts/episodic_return")]


def check_interrupt_and_resume(script: str, module, tmp_path: Path, *flags: str) -> None:
    """Ctrl-C after training has started: exit status 130, the model, the checkpoint and the events are there and
    load; resumed, the run is stopped by SIGTERM (a scheduler's stop): exit status 143 with the model and a whole
    checkpoint (no temporary file left); resumed again, it ends with the same episodic returns and the same final
    weights, bit for bit, as the same run (same seed) left alone, on the real blow-out FMU (with `flags` added to
    INTERRUPT_FLAGS)."""
    alone, stopped = tmp_path / "alone", tmp_path / "stopped"
    alone.mkdir(), stopped.mkdir()
    result = run_script(script, alone, *INTERRUPT_FLAGS, *flags)
    assert result.returncode == 0, result.stderr[-3000:]
    (alone_dir,) = (alone / "runs").iterdir()

    status, printed = stop_with_signal(script, stopped, signal.SIGINT, 1200, *INTERRUPT_FLAGS, *flags)
    assert status == 130, printed[-3000:]
    (run_dir,) = (stopped / "runs").iterdir()
    checkpoint_path = run_dir / "checkpoint.pt"
    assert f"checkpoint to {run_dir.resolve()}/checkpoint.pt; resume with: python " in printed
    checkpoint = torch.load(checkpoint_path, weights_only=False)
    assert 1200 <= checkpoint["step"] < 3000 and checkpoint["replay_buffer"]["size"] > 500
    module.load_model(str(run_dir / f"{script}.pt"))
    module.load_model(str(run_dir / "best.pt"))  # the best greedy evaluation so far
    assert 0 < episodic_returns(run_dir)[-1][0] < checkpoint["step"]  # the events were written before it stopped

    resume = ("--resume", f"runs/{run_dir.name}/checkpoint.pt")
    status, printed = stop_with_signal(script, stopped, signal.SIGTERM, checkpoint["step"], *resume)
    assert status == 143, printed[-3000:]
    assert f"resuming {run_dir.resolve()} at step {checkpoint['step']}/3000" in printed
    assert "stopped by SIGTERM at step" in printed
    terminated = torch.load(checkpoint_path, weights_only=False)
    assert checkpoint["step"] < terminated["step"] < 3000
    assert terminated["replay_buffer"]["size"] > checkpoint["replay_buffer"]["size"]
    assert not (run_dir / "checkpoint.pt.tmp").exists()
    module.load_model(str(run_dir / f"{script}.pt"))

    result = run_script(script, stopped, *resume)
    assert result.returncode == 0, result.stderr[-3000:]
    assert f"resuming {run_dir.resolve()} at step {terminated['step']}/3000" in result.stdout
    assert [path.name for path in (stopped / "runs").iterdir()] == [run_dir.name]  # the same run directory
    assert episodic_returns(run_dir) == episodic_returns(alone_dir)
    final, resumed = (torch.load(path / f"{script}.pt", weights_only=True) for path in (alone_dir, run_dir))
    assert final["model_state_dict"].keys() == resumed["model_state_dict"].keys()
    for name, weights in final["model_state_dict"].items():
        assert torch.equal(weights, resumed["model_state_dict"][name]), name
    assert module.load_model(str(run_dir / f"{script}.pt"))[1]["args"]["total_timesteps"] == 3000


def check_bad_resume_and_run_directory(script: str, module, tmp_path: Path, monkeypatch) -> None:
    """A missing checkpoint, another script's checkpoint, demonstrations that fill the buffer and a run directory that
    cannot be written stop the run before training, saying so; none leaves a TensorBoard writer behind."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit, match="no such file"):
        module.main(module.Args(resume="runs/nothing/checkpoint.pt"))
    with pytest.raises(SystemExit, match="fill the whole buffer: enlarge --buffer-size"):
        module.main(module.Args(env_id="PumpStartUp-v0", demo_episodes=1, buffer_size=300, batch_size=32))
    (run_dir,) = (tmp_path / "runs").iterdir()
    # made and tried, no events (the empty crash record that this process leaves until it ends aside)
    assert run_dir.name.startswith("PumpStartUp-v0__") and [path.name for path in run_dir.iterdir()] == ["crash.txt"]
    shutil.rmtree(tmp_path / "runs")
    torch.save({"script": "another.py", "args": {}}, tmp_path / "other.pt")
    with pytest.raises(SystemExit, match=f"is not a checkpoint of {script}.py"):
        module.main(module.Args(resume="other.pt"))
    (tmp_path / "runs").write_text("a file where the run directories would go")
    with pytest.raises(SystemExit, match=r"cannot write the run directory /\S+/runs/CartPole-v1__"):
        module.main(module.Args(env_id="CartPole-v1"))


def check_end_to_end(script: str, tmp_path: Path, env_id: str, num_envs: int, *flags: str):
    """A smoke run: the CleanRL tags, the diagnostics, the evaluations, the reward terms of the project's
    environments and the distribution histograms are there; returns the run folder and events. On the pump
    start-up with an expert in the buffer, a fixed share of it in every batch and the margin loss on it."""
    pump = env_id.startswith("PumpStartUp")
    demo_flags = PUMP_DEMO_FLAGS if pump else []
    printed = run_in_process(
        script, tmp_path, "--env-id", env_id, "--num-envs", str(num_envs), *SMOKE_FLAGS, *demo_flags, *flags
    )
    run_dir, events = read_events(tmp_path)

    scalars = set(events.Tags()["scalars"])
    assert CLEANRL_TAGS | DIAGNOSTIC_TAGS <= scalars
    assert {f"start_q/{action}" for action in range(24 if pump else 2)} <= scalars
    if pump:  # the environment says which start-ups were done
        assert [e.step for e in events.Scalars("eval/success_rate")] == [e.step for e in events.Scalars("eval/greedy_return")]
        assert {e.value for e in events.Scalars("charts/demo_share")} == {0.5}
        assert "losses/margin_loss" in scalars
    else:
        assert "eval/success_rate" not in scalars and "losses/margin_loss" not in scalars
        assert {e.value for e in events.Scalars("charts/demo_share")} == {0.0}
    assert len(events.Scalars("eval/episodic_return")) == 2
    every_1000 = [0, 999, 1998] if num_envs == 3 else [0, 1000, 2000]
    assert [e.step for e in events.Scalars("eval/greedy_return")] == every_1000
    if env_id != "CartPole-v1":  # the project's environments report their reward terms in info
        assert any(tag.startswith("reward_terms/") for tag in scalars)
    assert [h.step for h in events.Histograms(HISTOGRAM_TAG)] == every_1000
    # the snapshot of the best greedy evaluation, saved as the final model is
    best, final = (torch.load(run_dir / name, weights_only=True) for name in ("best.pt", f"{script}.pt"))
    assert best["args"] == final["args"] and best["model_state_dict"].keys() == final["model_state_dict"].keys()
    final_return = np.mean([e.value for e in events.Scalars("eval/episodic_return")])
    best_return = max(final_return, *(e.value for e in events.Scalars("eval/greedy_return")))
    assert f"the best greedy evaluation ({best_return:.2f})" in printed
    return run_dir, events


def check_return_distribution(model, saved: dict, n_atoms: int):
    """The saved model's distributions are [batch, actions, atoms] with weights summing to 1;
    returns (values, weights, q_values) of 5 random observations for the script's own checks."""
    assert saved["args"]["env_kwargs"] == {}
    obs = torch.randn(5, saved["obs_dim"])
    with torch.no_grad():
        values, weights = model.return_distribution(obs)
        q_values = model.q_values(obs)
    assert values.shape == weights.shape == (5, saved["n_actions"], n_atoms)
    assert (weights >= 0).all()
    torch.testing.assert_close(weights.sum(-1), torch.ones(5, saved["n_actions"]))
    return values, weights, q_values


def check_env_kwargs(script: str, module, tmp_path: Path) -> None:
    """--env-kwargs go to gym.make, are saved with the model, and shape the evaluation episodes too."""
    run_in_process(
        script,
        tmp_path,
        "--env-id",
        "BlowOut-v0",
        "--env-kwargs",
        "max_episode_steps",
        "7",
        "--total-timesteps",
        "100",
        "--learning-starts",
        "50",
        "--batch-size",
        "16",
        "--buffer-size",
        "100",
        "--save-model",
        "--eval-episodes",
        "1",
    )
    run_dir, events = read_events(tmp_path)
    assert {e.value for e in events.Scalars("charts/episodic_length")} == {7}
    _, saved = module.load_model(str(run_dir / f"{script}.pt"))
    assert saved["args"]["env_kwargs"] == {"max_episode_steps": 7}
    eval_returns = [e.value for e in events.Scalars("eval/episodic_return")]
    model, saved = module.load_model(str(run_dir / f"{script}.pt"))
    env = make_env(saved["args"]["env_id"], saved["args"]["env_kwargs"], saved["args"]["action_repeat"])()
    assert module.greedy_returns(model, env, 1, seed=1)[0] == pytest.approx(eval_returns)


def check_learns(script: str, tmp_path: Path, *flags: str, measure: str, threshold: float):
    """A CartPole-v1 run learns: the best mean of 10 consecutive training episodes
    (``measure="training"``) or the best greedy evaluation (``"greedy"``) reaches the threshold.
    A random policy lasts 22 steps on average, the maximum is 500. Returns the events."""
    run_in_process(script, tmp_path, "--env-id", "CartPole-v1", *flags)
    _, events = read_events(tmp_path)
    if measure == "training":
        returns = np.array([e.value for e in events.Scalars("charts/episodic_return")])
        best = np.convolve(returns, np.ones(10) / 10, mode="valid").max()
        assert best >= threshold, f"best 10-episode mean {best:.0f}, last returns {returns[-10:]}"
    else:
        greedy_returns = [e.value for e in events.Scalars("eval/greedy_return")]
        assert max(greedy_returns) >= threshold, greedy_returns
    return events
