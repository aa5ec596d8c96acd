"""Environment instances in worker processes of their own, so that slow FMUs step side by side on every core and
a crashing or hanging export ends one episode instead of the training run.

`ProcessVectorEnv` is a Gymnasium vector environment (autoreset disabled, as `make_vector_env` makes its
`SyncVectorEnv`) whose instance i lives in worker process i. A step sends every worker its action before it waits
for any, so the instances compute at the same time. A worker that dies (a segmentation fault in the FMU, say) or
answers nothing within `step_timeout` seconds is killed and replaced by a fresh one: its episode ends as truncated
with the last observation it gave, reward 0, ``info["fmu_error"]`` saying what happened (the way `FMUEnv` ends an
episode on an FMU error) and ``info["episode"]`` its return and length so far (as `RecordEpisodeStatistics` gives
them), and the next reset of that instance runs in the new worker. A worker lost in a reset is replaced alike, and
the instance starts again on the fresh one (`RESET_ATTEMPTS` times in a row at most). A replacement's first episode
is seeded from the run's seed and the number of replacements so far, so a run whose FMU crashes at the same places
gives the same results again.

In one process (one instance, and the evaluation episodes) a crash in the FMU ends the run: `record_crashes` makes
the run leave the Python stack of that moment in its folder, and the next start says where it crashed and which
checkpoint to resume.
"""

from __future__ import annotations

import atexit
import faulthandler
import logging
import multiprocessing
import os
import re
import signal
import traceback
from copy import deepcopy
from glob import glob
from itertools import islice
from typing import Any, Callable

import cloudpickle
import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space, concatenate, create_empty_array, iterate

logger = logging.getLogger(__name__)


def _serve(connection, pickled_env_fn: bytes) -> None:
    """A worker: make the environment, then answer the parent's commands until it says close."""
    # Ctrl-C reaches the whole process group: the parent decides when the workers stop; and a fork inherits the
    # trainer's SIGTERM handler, which would keep the worker alive when the parent ends it
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    faulthandler.disable()  # a worker's crash is the parent's to report, not a crash of the run (`record_crashes`)
    try:
        env = cloudpickle.loads(pickled_env_fn)()
    except Exception as error:
        connection.send(("error", (error, traceback.format_exc())))
        return
    connection.send(("ok", None))
    while True:
        try:
            command, payload = connection.recv()
        except EOFError:  # the parent is gone
            return
        try:
            if command == "step":
                result = env.step(payload)
            elif command == "reset":
                result = env.reset(**payload)
            elif command == "get_attr":
                result = env.get_wrapper_attr(payload)
            elif command == "set_attr":
                result = env.set_wrapper_attr(*payload)
            elif command == "call":
                name, args, kwargs = payload
                result = env.get_wrapper_attr(name)(*args, **kwargs)
            else:  # close
                env.close()
                connection.send(("ok", None))
                return
        except Exception as error:
            connection.send(("error", (error, traceback.format_exc())))
        else:
            connection.send(("ok", result))


class WorkerLost(Exception):
    """A worker died or hung: what happened, in words."""


#: resets of an instance whose worker is lost each time before the run gives up (each on a fresh worker and seed)
RESET_ATTEMPTS = 3


class ProcessVectorEnv(gym.vector.VectorEnv):
    """`len(env_fns)` environments, each made by its function in a worker process of its own (see the module)."""

    def __init__(
        self,
        env_fns: list[Callable[[], gym.Env]],
        step_timeout: float = 60.0,
        start_timeout: float = 120.0,
        probe: gym.Env | None = None,
    ):
        """`probe`: an instance one of `env_fns` made already (`make_vector_env`'s), else one is made here (any error in
        making the environment comes before a worker starts); read for the spaces and closed before a worker forks."""
        self.num_envs, self.step_timeout, self.start_timeout = len(env_fns), step_timeout, start_timeout
        probe = env_fns[0]() if probe is None else probe
        self.single_observation_space, self.single_action_space = probe.observation_space, probe.action_space
        self.metadata, self.spec = probe.metadata, probe.spec
        probe.close()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._observations = create_empty_array(self.single_observation_space, self.num_envs)
        # fork where there is one (as Gymnasium's AsyncVectorEnv): a worker starts in milliseconds, where spawn would
        # import the training script and torch again in each
        self._context = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")  # fmt: skip
        self._pickled_env_fns = [cloudpickle.dumps(env_fn) for env_fn in env_fns]
        self._base_seed, self.replacements = 0, 0
        self._fresh_seed: list[int | None] = [None] * self.num_envs  # a replaced worker's first reset's seed
        # each episode's return and length so far: a lost worker's episode ends with them in info["episode"]
        self._episode_returns, self._episode_lengths = np.zeros(self.num_envs), np.zeros(self.num_envs, dtype=int)
        self._workers: list = [None] * self.num_envs
        for i in range(self.num_envs):
            self._start_worker(i)

    # ------------------------------------------------------------------ workers

    def _start_worker(self, i: int) -> None:
        parent_end, child_end = self._context.Pipe()
        process = self._context.Process(
            target=_serve, args=(child_end, self._pickled_env_fns[i]), name=f"env-worker-{i}", daemon=True
        )
        process.start()
        child_end.close()
        self._workers[i] = (process, parent_end)
        self._receive(i, "start", self.start_timeout)

    def _receive(self, i: int, command: str, timeout: float) -> Any:
        """The answer of worker i to `command`; WorkerLost if it dies or says nothing for `timeout` seconds, and the
        worker's own exception, with its traceback, if its environment raised one."""
        process, connection = self._workers[i]
        try:
            answered = connection.poll(timeout)
            status, result = connection.recv() if answered else (None, None)
        except (EOFError, ConnectionResetError):
            process.join(5.0)
            code = process.exitcode
            how = f"of {signal.Signals(-code).name}" if code is not None and code < 0 else f"with exit code {code}"
            raise WorkerLost(f"the worker of environment {i} (pid {process.pid}) died {how} during {command}")
        if status is None:
            raise WorkerLost(f"the worker of environment {i} (pid {process.pid}) answered nothing within {timeout:g} s of {command}")  # fmt: skip
        if status == "error":
            error, text = result
            error.add_note(f"in the worker of environment {i}:\n{text}")
            raise error
        return result

    def _replace_worker(self, i: int) -> None:
        """Kill worker i, whatever state it is in, and start a fresh one whose first episode has a seed of its own."""
        process, connection = self._workers[i]
        process.kill()
        process.join()
        connection.close()
        self.replacements += 1
        self._fresh_seed[i] = int(np.random.SeedSequence([self._base_seed, i, self.replacements]).generate_state(1)[0])
        self._start_worker(i)

    def _collect(self, command: str, indices: list[int]) -> list:
        """The answers of the workers of `indices` to `command`, each an answer or the exception `_receive` raised,
        every one collected (an answer left in a pipe would be taken for the answer to the next command), the lost
        workers replaced."""
        answers = []
        for i in indices:
            try:
                answers.append(self._receive(i, command, self.step_timeout))
            except Exception as error:
                answers.append(error)
        for i, answer in zip(indices, answers):
            if isinstance(answer, WorkerLost):
                self._replace_worker(i)
        return answers

    def _answers(self, command: str, payloads: list, indices: list[int] | None = None) -> list:
        """Send each worker of `indices` its payload and collect the answers; the first exception is raised."""
        indices = list(range(self.num_envs)) if indices is None else indices
        for i, payload in zip(indices, payloads):
            self._workers[i][1].send((command, payload))
        answers = self._collect(command, indices)
        for answer in answers:
            if isinstance(answer, Exception):
                raise answer
        return answers

    # ------------------------------------------------------------------ the vector environment

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        reset_mask = options.pop("reset_mask", np.ones(self.num_envs, dtype=bool))
        if isinstance(seed, int):
            self._base_seed, seed = seed, [seed + i for i in range(self.num_envs)]
        seeds = [None] * self.num_envs if seed is None else list(seed)
        indices, infos = [i for i in range(self.num_envs) if reset_mask[i]], {}
        for _ in range(RESET_ATTEMPTS):  # a worker lost in a reset is replaced, and its fresh worker starts afresh
            payloads = []
            for i in indices:
                payloads.append({"seed": seeds[i] if seeds[i] is not None else self._fresh_seed[i], "options": options})
                self._workers[i][1].send(("reset", payloads[-1]))
                seeds[i], self._fresh_seed[i] = None, None
            answers, lost = self._collect("reset", indices), []
            for i, answer in zip(indices, answers):
                if isinstance(answer, WorkerLost):
                    logger.warning(f"{answer}; a fresh worker takes its place and starts again")
                    lost.append(i)
                    last_loss = answer
                elif isinstance(answer, Exception):
                    raise answer
                else:
                    self._observations[i], self._episode_returns[i], self._episode_lengths[i] = answer[0], 0.0, 0
                    infos = self._add_info(infos, answer[1], i)
            if not lost:
                return deepcopy(self._observations), infos
            indices = lost
        raise WorkerLost(
            f"{last_loss}, in {RESET_ATTEMPTS} resets in a row, each on a fresh worker: the environment cannot start"
        )

    def step(self, actions):
        self.step_async(actions)
        return self.step_wait()

    def step_async(self, actions) -> None:
        """Send every worker its action: the instances compute while this process does what it will."""
        for i, action in enumerate(iterate(self.action_space, actions)):
            self._workers[i][1].send(("step", action))

    def step_wait(self):
        """The step `step_async` began: each instance's answer, a lost worker's episode ended (see the module)."""
        answers = self._collect("step", list(range(self.num_envs)))
        for answer in answers:
            if isinstance(answer, Exception) and not isinstance(answer, WorkerLost):
                raise answer
        rewards = np.zeros(self.num_envs, dtype=np.float64)
        terminations, truncations = np.zeros(self.num_envs, dtype=bool), np.zeros(self.num_envs, dtype=bool)
        observations, infos = [], {}
        for i, answer in enumerate(answers):
            if isinstance(answer, WorkerLost):
                message = f"{answer}; a fresh worker takes its place"
                logger.warning(message)
                # the instance keeps the last observation its worker gave
                observations.append(deepcopy(next(islice(iterate(self.observation_space, self._observations), i, None))))
                episode = {"r": self._episode_returns[i], "l": self._episode_lengths[i]}
                truncations[i], info = True, {"fmu_error": message, "fmu_status": "worker lost", "episode": episode}
            else:
                obs, rewards[i], terminations[i], truncations[i], info = answer
                observations.append(obs)
                self._episode_returns[i] += rewards[i]
                self._episode_lengths[i] += 1
            infos = self._add_info(infos, info, i)
        self._observations = concatenate(self.single_observation_space, observations, self._observations)
        return deepcopy(self._observations), rewards, terminations, truncations, infos

    def get_attr(self, name: str) -> tuple:
        """Each environment's (or its wrappers') attribute `name`."""
        return tuple(self._answers("get_attr", [name] * self.num_envs))

    def set_attr(self, name: str, values: list | tuple | Any) -> None:
        """Set `name` on each environment: `values` one per environment, or one value for all."""
        values = values if isinstance(values, (list, tuple)) else [values] * self.num_envs
        self._answers("set_attr", [(name, value) for value in values])

    def call(self, name: str, *args, **kwargs) -> tuple:
        """Each environment's method `name` called with these arguments: what each returned."""
        return tuple(self._answers("call", [(name, args, kwargs)] * self.num_envs))

    def close_extras(self, **kwargs) -> None:
        for i, worker in enumerate(self._workers):
            if worker is None:  # the constructor failed before starting it
                continue
            process, connection = worker
            try:
                connection.send(("close", None))
                self._receive(i, "close", 10.0)
            except Exception:  # a worker lost or an environment failing to close: it is killed below
                pass
            process.join(1.0)
            if process.is_alive():
                process.kill()
                process.join()
            connection.close()


CRASH_RECORD = "crash.txt"
_crash_record = None  # the open file faulthandler writes to, kept for the life of the process


def record_crashes(run_dir: str) -> None:
    """Say what each earlier run beside `run_dir` (in the same runs/ folder, this one's earlier life included) left in
    its crash record, once, and make this run leave one: should the process die of a fault (a segmentation fault in an
    FMU, say), faulthandler writes the Python stack of that moment to `run_dir/crash.txt`."""
    global _crash_record
    for record in sorted(glob(os.path.join(os.path.dirname(run_dir), "*", CRASH_RECORD))):
        with open(record) as file:
            text = file.read()
        if text.strip():
            print(describe_crash(os.path.dirname(record), text), flush=True)
            os.replace(record, record[: -len(".txt")] + "-reported.txt")
    if _crash_record is None:
        atexit.register(_close_crash_record)
    else:  # a second run in this process (tests, notebooks): the first one's record is done with
        _close_crash_record()
    path = os.path.join(run_dir, CRASH_RECORD)
    _crash_record = open(path, "w")
    faulthandler.enable(file=_crash_record)


def _close_crash_record() -> None:
    """At the end of the process (or of its run): a record that stayed empty goes."""
    faulthandler.disable()
    _crash_record.close()
    if os.path.isfile(_crash_record.name) and os.path.getsize(_crash_record.name) == 0:
        os.remove(_crash_record.name)


def describe_crash(run_dir: str, text: str) -> str:
    """One paragraph from a crash record: what the run died of, where (in an FMU call or not) and how to go on."""
    what = text.splitlines()[0].removeprefix("Fatal Python error: ")
    # faulthandler lists every thread; the one that crashed is the current one
    current = text.split("Current thread", 1)[-1]
    frames = re.findall(r'File "(.+)", line (\d+) in (\S+)', current)
    where = "at an unknown place"
    if frames:
        path, line, function = frames[0]
        in_fmu = os.path.basename(path) == "fmi_instance.py" or f"{os.sep}fmpy{os.sep}" in path
        callers = ", from ".join(f"{function} ({os.path.basename(path)}:{line})" for path, line, function in frames[1:3])
        where = f"{'in the FMU call' if in_fmu else 'in'} {function} ({os.path.basename(path)}:{line})"
        where += f", from {callers}" if callers else ""
    checkpoint = os.path.join(run_dir, "checkpoint.pt")
    if os.path.isfile(checkpoint):
        go_on = f"its last checkpoint is {checkpoint}: go on with the script that made it and --resume {checkpoint}"
    else:
        go_on = "it left no checkpoint (one is written every --eval-interval steps)"
    return f"note: the run in {run_dir} died of a {what.lower()} {where}; {go_on}. The whole stack: {os.path.join(run_dir, 'crash-reported.txt')}"
