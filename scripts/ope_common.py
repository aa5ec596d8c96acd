"""What the off-policy evaluation scripts share: policies with known action probabilities, the
logged-data format and its collection, the importance-sampling estimators and the lower
confidence bounds.

Not a script itself; ``scripts/ope_collect.py``, ``scripts/ope_is.py``, ``scripts/ope_fle.py``
and ``scripts/benchmarks/ope_coverage.py`` import it. The estimand is the finite-episode return
``J(pi) = E[sum_{t<T} gamma^t r_t]`` of an evaluation policy pi_e, estimated from episodes that
a behaviour policy pi_b logged together with its probability of every action it took.
Everything is computed in log space and float64.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import zipfile
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import gymnasium as gym
import numpy as np
import scipy.stats
import torch

from analysis_common import REPO, check_fits, load_saved_model
from envs import ActionRepeat
from envs.specs import closest_matches

#: what every logged-data file holds (``ope_collect.py`` writes them): per step, with their types,
#: then per episode
STEP_DTYPES = {
    "obs": np.float32,
    "next_obs": np.float32,
    "action": np.int64,
    "reward": np.float64,
    "terminated": bool,
    "truncated": bool,
    "episode": np.int32,
    "t": np.int32,
    "behaviour_logp": np.float64,
    "behaviour_probs": np.float32,
}
STEP_KEYS = tuple(STEP_DTYPES)
EPISODE_KEYS = ("episode_seed", "episode_return", "episode_length")

#: the policy kinds that read a saved model's expected returns
MODEL_KINDS = ("greedy", "epsilon-greedy", "softmax")

#: policy log-probabilities are computed over this many observations at a time, so that the
#: logged data and the truth rollouts see the same float rounding whatever their batch
CHUNK = 4096


@dataclass
class PolicySpec:
    """A stochastic policy over an environment's discrete actions whose probabilities are known."""

    kind: Literal["greedy", "epsilon-greedy", "softmax", "uniform", "threshold", "expert"] = "epsilon-greedy"
    """greedy, epsilon-greedy or softmax on a saved model's expected returns; uniform; threshold
    (BlowOut, model-free: the valve opens while the level is above --threshold); expert
    (PumpStartUp: the manual start-up sequence with epsilon-uniform noise; it keeps a state, so it is evaluated
    only on a log it made itself)"""
    model: str | None = None
    """the file an algos/ script's --save-model wrote (greedy, epsilon-greedy, softmax)"""
    epsilon: float = 0.05
    """the share of uniformly random actions (epsilon-greedy, threshold, expert)"""
    temperature: float = 1.0
    """the softmax temperature on the expected returns"""
    threshold: float = 0.6
    """threshold: the water level above which the valve opens, as a share of w_max"""

    def check(self, flag: str) -> None:
        if self.kind in MODEL_KINDS and not self.model:
            raise SystemExit(f"error: {flag}.kind {self.kind} reads a saved model: give {flag}.model")
        if self.kind not in MODEL_KINDS and self.model:
            raise SystemExit(f"error: {flag}.kind {self.kind} reads no model; {flag}.model is for {', '.join(MODEL_KINDS)}")
        if not 0.0 <= self.epsilon <= 1.0:
            raise SystemExit(f"error: {flag}.epsilon must lie in [0, 1], not {self.epsilon}")
        if self.temperature <= 0:
            raise SystemExit(f"error: {flag}.temperature must be > 0, not {self.temperature}")

    def describe(self) -> str:
        if self.kind == "greedy":
            return f"greedy({Path(self.model).name})"
        if self.kind == "softmax":
            return f"softmax({Path(self.model).name}, T={self.temperature:g})"
        if self.kind == "epsilon-greedy":
            return f"eps-greedy({Path(self.model).name}, eps={self.epsilon:g})"
        if self.kind == "threshold":
            return f"threshold({self.threshold:g}, eps={self.epsilon:g})"
        return self.kind if self.kind == "uniform" else f"expert(eps={self.epsilon:g})"


def epsilon_mixture(greedy: np.ndarray, n_actions: int, epsilon: float) -> np.ndarray:
    """Log-probabilities [B, A] of taking ``greedy`` with 1 - epsilon and a uniform action otherwise."""
    probs = np.full((len(greedy), n_actions), epsilon / n_actions)
    probs[np.arange(len(greedy)), greedy] += 1.0 - epsilon
    with np.errstate(divide="ignore"):
        return np.log(probs)


class Policy:
    """A `PolicySpec` made concrete for one environment id. ``log_probs(obs)`` gives [B, A]
    float64; the stateful expert also needs ``reset(slot, env)`` at every episode start and
    the slot of each observation."""

    def __init__(self, spec: PolicySpec, env_id: str, env: gym.Env, flag: str = "--policy"):
        spec.check(flag)
        self.spec, self.env_id = spec, env_id
        self.n_actions = int(env.action_space.n)
        self.model = self.saved = None
        self.experts: dict[int, object] = {}
        if spec.kind in MODEL_KINDS:
            self.model, self.saved = load_saved_model(spec.model)
            check_fits(env, self.saved, env_id)
        if spec.kind == "threshold":
            from envs.blow_out import BlowOutEnv

            if not isinstance(env.unwrapped, BlowOutEnv):
                raise SystemExit(f"error: {flag}.kind threshold reads the blow-out's water level; {env_id} is not a blow-out")
            self.level_threshold = spec.threshold * float(env.observation_space.high[0])
        if spec.kind == "expert":
            from envs.pump_start_up import PumpStartUpEnv

            if not isinstance(env.unwrapped, PumpStartUpEnv):
                raise SystemExit(
                    f"error: {flag}.kind expert is the pump start-up's manual sequence; {env_id} is not a pump start-up"
                )

    @property
    def stateful(self) -> bool:
        return self.spec.kind == "expert"

    def reset(self, slot: int, env: gym.Env) -> None:
        """A new episode starts in ``slot`` (only the expert keeps a state)."""
        if self.stateful:
            from envs.pump_start_up import ExpertPolicy

            self.experts[slot] = ExpertPolicy(env.unwrapped)  # the expert's own settings, as expert_baseline.py's defaults
            self.experts[slot].reset()

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """The model's expected returns [B, A] in float64, a fixed chunk at a time."""
        chunks = []
        with torch.inference_mode():
            for start in range(0, len(obs), CHUNK):
                batch = torch.as_tensor(np.asarray(obs[start : start + CHUNK], dtype=np.float32))
                chunks.append(self.model.q_values(batch).double().numpy())
        return np.concatenate(chunks) if chunks else np.zeros((0, self.n_actions))

    def log_probs(self, obs: np.ndarray, slots: Sequence[int] | None = None) -> np.ndarray:
        spec, n = self.spec, self.n_actions
        if spec.kind == "uniform":
            return np.full((len(obs), n), -math.log(n))
        if spec.kind == "threshold":
            return epsilon_mixture((obs[:, 0] > self.level_threshold).astype(np.int64), n, spec.epsilon)
        if spec.kind == "expert":
            if slots is None:
                raise SystemExit("error: the expert is stateful: it can be a behaviour policy only")
            greedy = np.array([int(self.experts[slot](o)) for slot, o in zip(slots, obs)], dtype=np.int64)
            return epsilon_mixture(greedy, n, spec.epsilon)
        q = self.q_values(obs)
        if spec.kind == "softmax":
            return scipy.special.log_softmax(q / spec.temperature, axis=1)
        return epsilon_mixture(q.argmax(1), n, 0.0 if spec.kind == "greedy" else spec.epsilon)

    def near_ties(self, obs: np.ndarray) -> int:
        """How many observations have their two best expected returns within float noise, where
        a greedy choice can flip with the batch (0 for model-free policies)."""
        if self.model is None or self.n_actions < 2:
            return 0
        top = np.sort(self.q_values(obs), axis=1)[:, -2:]
        return int((top[:, 1] - top[:, 0] < 1e-6 * (1 + np.abs(top[:, 1]))).sum())


def policy_metadata(spec: PolicySpec) -> dict:
    """The spec's fields and, for a model, the sha256 of its file (so logs say what acted)."""
    meta = asdict(spec)
    if spec.model:
        meta["model_sha256"] = hashlib.sha256(Path(spec.model).read_bytes()).hexdigest()
    return meta


def sample_actions(log_probs: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
    """One action per row of [B, A] log-probabilities, by inverting the cumulative probabilities
    at that row's uniform draw in [0, 1)."""
    cumulative = np.cumsum(np.exp(log_probs), axis=1)
    draws = np.asarray(uniforms) * cumulative[:, -1]
    return np.minimum((cumulative <= draws[:, None]).sum(1), log_probs.shape[1] - 1)


# ---------------------------------------------------------------------------- logged data


def load_data(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays and the metadata of a logged-data file, or a message saying what is wrong."""
    path = Path(path)
    if not path.is_file():
        raise SystemExit(f"error: data file {str(path)!r} does not exist (scripts/ope_collect.py writes them)")
    try:
        with np.load(path, allow_pickle=False) as npz:
            data = {key: npz[key] for key in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        # an empty file raises EOFError, a truncated one BadZipFile: both are a broken or foreign file
        raise SystemExit(
            f"error: {str(path)!r} is not a data file of scripts/ope_collect.py (empty, cut short or of another kind: "
            f"{type(error).__name__}: {error})"
        ) from None
    missing = [key for key in (*STEP_KEYS, *EPISODE_KEYS, "meta") if key not in data]
    if missing:
        raise SystemExit(f"error: {str(path)!r} lacks {', '.join(missing)}: not a data file of scripts/ope_collect.py")
    if not np.all(np.isfinite(data["behaviour_logp"])) or np.isnan(data["reward"]).any():
        raise SystemExit(
            f"error: {str(path)!r} logs an action its behaviour policy could not take (log-probability -inf) or a NaN reward"
        )
    if len(data["episode_return"]) < 2:
        raise SystemExit(
            f"error: {str(path)!r} holds {len(data['episode_return'])} episode(s); the estimators need at least 2"
        )
    return data, json.loads(str(data["meta"]))


@dataclass
class Episodes:
    """Logged steps as [n episodes, horizon] matrices, zero after each episode's end."""

    rewards: np.ndarray
    log_ratios: np.ndarray  #: log pi_e(a|o) - log pi_b(a|o) of the logged actions
    mask: np.ndarray  #: True on the logged steps
    rows: np.ndarray  #: [n, horizon] index into the flat step arrays (-1 after the end)

    @property
    def n(self) -> int:
        return len(self.rewards)


def by_episode(episode: np.ndarray, t: np.ndarray, horizon: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(rows, mask)``: where each (episode, step) of the flat arrays lies, as [n, horizon]."""
    _, index = np.unique(episode, return_inverse=True)
    horizon = max(int(t.max()) + 1, horizon or 0)
    rows = np.full((index.max() + 1, horizon), -1, dtype=np.int64)
    rows[index, t] = np.arange(len(t))
    return rows, rows >= 0


def episode_returns(data: dict[str, np.ndarray], gamma: float) -> np.ndarray:
    """Each logged episode's return, discounted by gamma, in the order of the per-episode arrays."""
    if gamma == 1:
        return data["episode_return"].astype(np.float64)
    rows, mask = by_episode(data["episode"], data["t"])
    rewards = np.where(mask, data["reward"][np.where(mask, rows, 0)], 0.0)
    return rewards @ discounts(rewards.shape[1], gamma)


def episodes(data: dict[str, np.ndarray], eval_logp: np.ndarray, horizon: int | None = None) -> Episodes:
    """The matrices of the logged data given log pi_e of each logged action."""
    rows, mask = by_episode(data["episode"], data["t"], horizon)
    take = np.where(mask, rows, 0)
    log_ratios = np.where(mask, eval_logp[take] - data["behaviour_logp"][take], 0.0)
    return Episodes(np.where(mask, data["reward"][take], 0.0), log_ratios, mask, rows)


# ---------------------------------------------------------------------------- estimators


def cumulative_log_weights(e: Episodes) -> np.ndarray:
    """log rho_{0:t} per episode and step; after the end it stays at its last value (absorbing)."""
    return np.cumsum(e.log_ratios, axis=1)


def discounts(horizon: int, gamma: float) -> np.ndarray:
    return gamma ** np.arange(horizon, dtype=np.float64)


def returns(e: Episodes, gamma: float) -> np.ndarray:
    return e.rewards @ discounts(e.rewards.shape[1], gamma)


def weighted_mean(log_w: np.ndarray, values: np.ndarray) -> float:
    """sum(w v) / sum(w) with w = exp(log_w), shifted by the largest log weight."""
    w = np.exp(log_w - log_w.max())
    return float((w * values).sum() / w.sum())


def scaled_mean_and_se(log_w: np.ndarray, values: np.ndarray) -> tuple[float, float]:
    """Mean and standard error of w v with w = exp(log_w), computed as exp(max) * mean(...)."""
    shift = log_w.max()
    terms = np.exp(log_w - shift) * values
    scale = math.exp(shift) if shift < 709 else math.inf
    return float(scale * terms.mean()), float(scale * terms.std(ddof=1) / math.sqrt(len(terms)))


def point_estimates(
    e: Episodes,
    gamma: float,
    dr_q: np.ndarray | None = None,
    dr_v: np.ndarray | None = None,
    bootstrap: int = 200,
    seed: int = 0,
) -> dict[str, tuple[float, float]]:
    """``{estimator: (estimate, standard error)}`` for IS, WIS, PDIS, WPDIS and, given the
    fitted values Q^_t(x_t, a_t) and V^_t(x_t) on the logged steps ([n, horizon]), DR, WDR and DM.
    The weighted estimators' errors come from an episode bootstrap."""
    log_w = cumulative_log_weights(e)
    discount = discounts(e.rewards.shape[1], gamma)
    g = returns(e, gamma)
    estimates = {"IS": scaled_mean_and_se(log_w[:, -1], g)}
    # per-decision: each reward weighted by the ratio up to its own step
    shift = log_w.max()
    per_decision = (np.exp(log_w - shift) * e.rewards) @ discount
    estimates["PDIS"] = scaled_mean_and_se(np.full(e.n, shift), per_decision)

    def wis(idx):
        return weighted_mean(log_w[idx, -1], g[idx])

    def wpdis(idx):
        lw = log_w[idx]
        w = np.exp(lw - lw.max(0))
        return float(discount @ ((w * e.rewards[idx]).sum(0) / w.sum(0)))

    weighted = {"WIS": wis, "WPDIS": wpdis}
    if dr_q is not None:
        previous = np.concatenate([np.zeros((e.n, 1)), log_w[:, :-1]], axis=1)  # log rho_{0:t-1}, rho_{0:-1} = 1
        q, v = np.where(e.mask, dr_q, 0.0), np.where(e.mask, dr_v, 0.0)
        dr_terms = (np.exp(log_w - shift) * (e.rewards - q) + np.exp(previous - shift) * v) @ discount
        estimates["DR"] = scaled_mean_and_se(np.full(e.n, shift), dr_terms)
        estimates["DM"] = (float(v[:, 0].mean()), float(v[:, 0].std(ddof=1) / math.sqrt(e.n)))

        def wdr(idx):
            lw, lp = log_w[idx], previous[idx]
            w = np.exp(lw - lw.max(0))
            wp = np.exp(lp - lp.max(0))
            w, wp = w / w.mean(0), wp / wp.mean(0)
            return float(((w * (e.rewards[idx] - q[idx]) + wp * v[idx]) @ discount).mean())

        weighted["WDR"] = wdr
    rng = np.random.default_rng(seed)
    resamples = [rng.integers(0, e.n, e.n) for _ in range(bootstrap)]
    everything = np.arange(e.n)
    for name, estimator in weighted.items():
        spread = np.std([estimator(idx) for idx in resamples], ddof=1) if bootstrap > 1 else math.nan
        estimates[name] = (estimator(everything), float(spread))
    return {name: estimates[name] for name in ("IS", "WIS", "PDIS", "WPDIS", "DR", "WDR", "DM") if name in estimates}


def weight_diagnostics(e: Episodes) -> dict[str, float]:
    """Effective sample size (sum rho)^2 / sum rho^2, the largest weight and the share of the
    weight that the top 1 % of the episodes hold."""
    log_w = cumulative_log_weights(e)[:, -1]
    w = np.exp(log_w - log_w.max())
    top = np.sort(w)[::-1][: max(1, e.n // 100)]
    return {
        "ess": float(w.sum() ** 2 / (w**2).sum()),
        "max_weight": float(np.exp(log_w.max())),
        "top1_share": float(top.sum() / w.sum()),
        "mean_weight": float(np.exp(log_w.max()) * w.mean()),
    }


# ---------------------------------------------------------------------------- lower bounds


def check_bound_inputs(x: np.ndarray, delta: float) -> None:
    if not 0 < delta < 1:
        raise SystemExit(f"error: --delta must lie in (0, 1), not {delta}")
    if len(x) < 2:
        raise SystemExit(f"error: a bound needs at least 2 episodes, got {len(x)}")
    if np.any(x < 0):
        raise SystemExit("error: the concentration bound needs X >= 0: a return lies below --return-min")


def ch_bound(x: np.ndarray, c: float, delta: float, m: int | None = None) -> float:
    """Thomas et al. (2015), Theorem 1 (the thesis's Theorem 4, eq. 33) with one threshold c for all samples, in
    its short form: with probability at least 1 - delta the mean of the X_i is at least this. With ``m`` it is
    the prediction, from a small sample, of the bound that m samples would give (to choose c)."""
    x = np.asarray(x, float)
    check_bound_inputs(x, delta)
    m = m or len(x)
    y, log_term = np.minimum(x, c), math.log(2 / delta)
    return float(y.mean() - 7 * c * log_term / (3 * (m - 1)) - math.sqrt(2 * log_term * y.var(ddof=1) / m))


def choose_threshold(x_pre: np.ndarray, m: int, delta: float) -> float:
    """The c that maximises the bound predicted for m samples, among quantiles of the held-out
    part and multiples of its largest value."""
    candidates = np.concatenate([np.quantile(x_pre, np.linspace(0.3, 1.0, 50)), x_pre.max() * np.array([1.5, 2, 4, 8])])
    candidates = candidates[candidates > 0]
    if len(candidates) == 0:
        return 1.0  # every X is 0: any c gives the bound 0
    return float(max(candidates, key=lambda c: ch_bound(x_pre, c, delta, m)))


@dataclass
class HighConfidenceBound:
    lower: float  #: the lower bound on E X (not clipped at 0)
    c: float  #: the threshold, chosen on the held-out part
    post: np.ndarray  #: the X the bound was computed on


def ch_lower_bound(x: np.ndarray, delta: float, split: float, rng: np.random.Generator) -> HighConfidenceBound:
    """Thomas et al.'s high-confidence lower bound on E X: a random ``split`` share of the samples
    (at least 2) chooses c, the rest apply the bound, so c does not depend on them."""
    x = np.asarray(x, float)
    check_bound_inputs(x, delta)
    n_pre = max(2, int(round(split * len(x))))
    if len(x) - n_pre < 2:
        raise SystemExit(f"error: {len(x)} episodes are too few to hold out {n_pre} for choosing c and bound with the rest")
    order = rng.permutation(len(x))
    pre, post = x[order[:n_pre]], x[order[n_pre:]]
    c = choose_threshold(pre, len(post), delta)
    return HighConfidenceBound(ch_bound(post, c, delta), c, post)


def ch_confidence(post: np.ndarray, c: float, mu: float) -> float:
    """The confidence 1 - delta with which the bound says E X >= mu (the inverse of the bound;
    the thesis prints k3 wrongly, here k3 = mu sum 1/c - sum Y/c)."""
    m, y = len(post), np.minimum(post, c) / c
    k1 = 7 * m / (3 * (m - 1))
    k2 = math.sqrt(max(2 * (m * (y**2).sum() - y.sum() ** 2) / (m - 1), 0.0))
    k3 = mu * m / c - y.sum()
    discriminant = k2**2 - 4 * k1 * k3
    if discriminant < 0:
        return 0.0
    zeta = (-k2 + math.sqrt(discriminant)) / (2 * k1)
    return 1.0 - min(1.0, 2 * math.exp(-(zeta**2))) if zeta > 0 else 0.0


def t_lower_bound(x: np.ndarray, delta: float) -> float:
    """Student-t one-sided lower bound on E X (approximate: heavy-tailed weights under-cover)."""
    x = np.asarray(x, float)
    return float(x.mean() - scipy.stats.t.ppf(1 - delta, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))


def bca_lower_bound(x: np.ndarray, delta: float, seed: int) -> float:
    """The lower end of a BCa bootstrap interval at 1 - 2 delta (approximate)."""
    x = np.asarray(x, float)
    if np.ptp(x) == 0:
        return float(x[0])
    result = scipy.stats.bootstrap(
        (x,), np.mean, method="BCa", confidence_level=1 - 2 * delta, n_resamples=2000, random_state=np.random.default_rng(seed)
    )
    return float(result.confidence_interval.low)


def return_bounds(
    meta: dict, horizon: int, gamma: float, return_min: float | None, return_max: float | None
) -> tuple[tuple[float, float], tuple[float, float] | None]:
    """``((G_min, G_max), (r_min, r_max) or None)``: the bounds on an episode's return that make
    IS-CH's X lie in [0, 1], from --return-min/--return-max, the env's return_range or its
    reward_range times the discounted horizon; and the per-step reward bounds that PDIS-CH needs,
    None where the env declares a return_range: there the per-step bounds hold one-time
    penalties (the pump start-up's trip, air and timeout) and, times the horizon, would make
    PDIS-CH vacuous."""
    reward_range = meta.get("reward_range")
    per_step = tuple(reward_range) if reward_range and all(map(math.isfinite, reward_range)) else None
    if meta.get("return_range") is not None:
        per_step = None
    total = float(discounts(horizon, gamma).sum())
    declared = meta.get("return_range") if gamma == 1 else None
    if declared is None and per_step is not None:
        declared = (per_step[0] * total, per_step[1] * total)
    low = return_min if return_min is not None else (declared[0] if declared else None)
    high = return_max if return_max is not None else (declared[1] if declared else None)
    if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
        raise SystemExit(
            f"error: {meta['env_id']} declares no finite reward_range or return_range: give --return-min and --return-max"
        )
    if not low < high:
        raise SystemExit(f"error: needs --return-min < --return-max, got {low} and {high}")
    return (float(low), float(high)), per_step


def git_commit() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=REPO, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def resolve_env(spec: PolicySpec, env_id: str | None, env_kwargs: dict | None) -> tuple[str, dict, int]:
    """The environment id and keyword arguments (the ones given, else the policy's model's) and
    how many steps each decision is held: the model's --action-repeat, 1 for the others."""
    saved_args = load_saved_model(spec.model)[1]["args"] if spec.model else {}
    env_id = env_id or saved_args.get("env_id")
    if env_id is None:
        raise SystemExit(f"error: a {spec.kind} policy has no model to take the environment from: give --env-id")
    if env_id not in gym.registry:
        raise SystemExit(f"error: unknown environment id {env_id!r}{closest_matches(env_id, list(gym.registry))}")
    kwargs = dict(env_kwargs if env_kwargs else saved_args.get("env_kwargs", {}))
    return env_id, kwargs, int(saved_args.get("action_repeat", 1))


def horizon(env: gym.Env, action_repeat: int) -> int | None:
    """The most decisions an episode can have: the time limit, or an environment's own end (the
    pump start-up's ``episode_steps``), over the action repeat. The per-decision bound needs it
    fixed, not read off the data."""
    steps = env.spec.max_episode_steps if env.spec is not None else None
    steps = steps if steps is not None else getattr(env.unwrapped, "episode_steps", None)
    return None if steps is None else math.ceil(steps / action_repeat)


def collect(
    env_id: str | None,
    spec: PolicySpec,
    episodes: int,
    seed: int = 0,
    num_envs: int = 16,
    env_kwargs: dict | None = None,
    log_outputs: bool = True,
) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)`` of ``episodes`` logged episodes (the file format of ``ope_collect.py``)."""
    if episodes < 1 or num_envs < 1:
        raise SystemExit(f"error: --episodes and --num-envs must be >= 1, got {episodes} and {num_envs}")
    spec.check("--policy")
    env_id, env_kwargs, action_repeat = resolve_env(spec, env_id, env_kwargs)
    try:
        envs = [gym.make(env_id, **env_kwargs) for _ in range(min(num_envs, episodes))]
    except TypeError as error:
        raise SystemExit(f"error: cannot make {env_id} with --env-kwargs {env_kwargs}: {error}") from None
    if action_repeat > 1:  # as the model was trained: each decision held for that many steps
        envs = [ActionRepeat(env, action_repeat) for env in envs]
    if not isinstance(envs[0].action_space, gym.spaces.Discrete):
        raise SystemExit(
            f"error: {env_id} has action space {envs[0].action_space}; off-policy evaluation here needs discrete actions"
        )
    policy = Policy(spec, env_id, envs[0])
    steps: dict[str, list] = {key: [] for key in (*STEP_KEYS, "outputs", "next_outputs")}
    output_names: list[str] = []
    finished: dict[int, tuple[float, int]] = {}
    failures = 0
    # per slot: the episode it runs, that episode's generator, the step, its observation and outputs
    slots: list[dict] = []
    next_episode = 0

    def start(slot: int) -> dict | None:
        nonlocal next_episode
        if next_episode >= episodes:
            return None
        index, next_episode = next_episode, next_episode + 1
        obs, info = envs[slot].reset(seed=seed + index)
        policy.reset(slot, envs[slot])
        return {
            "episode": index,
            "rng": np.random.default_rng((seed, index)),
            "t": 0,
            "obs": obs,
            "outputs": info.get("outputs", {}),
            "return": 0.0,
            "steps": {key: [] for key in steps},
        }

    def outputs_row(outputs: dict) -> list[float]:
        if not output_names:
            output_names.extend(outputs)
        return [float(outputs.get(name, np.nan)) for name in output_names]

    slots = [start(i) for i in range(len(envs))]
    while any(slots):
        active = [i for i, s in enumerate(slots) if s is not None]
        obs = np.stack([slots[i]["obs"] for i in active]).astype(np.float32)
        log_probs = policy.log_probs(obs, active)
        actions = sample_actions(log_probs, np.array([slots[i]["rng"].random() for i in active]))
        probs = np.exp(log_probs).astype(np.float32)
        for row, i in enumerate(active):
            s, action = slots[i], int(actions[row])
            next_obs, reward, terminated, truncated, info = envs[i].step(action)
            if "fmu_error" in info:  # cut short: dropped, counted
                failures += 1
                slots[i] = start(i)
                continue
            record = s["steps"]
            for key, value in (
                ("obs", obs[row]),
                ("next_obs", np.asarray(next_obs, dtype=np.float32)),
                ("action", action),
                ("reward", float(reward)),
                ("terminated", terminated),
                ("truncated", truncated),
                ("episode", s["episode"]),
                ("t", s["t"]),
                ("behaviour_logp", log_probs[row, action]),
                ("behaviour_probs", probs[row]),
            ):
                record[key].append(value)
            if log_outputs:
                record["outputs"].append(outputs_row(s["outputs"]))
                record["next_outputs"].append(outputs_row(info.get("outputs", {})))
            s["return"] += float(reward)
            s["t"] += 1
            s["obs"], s["outputs"] = next_obs, info.get("outputs", {})
            if terminated or truncated:
                for key, values in record.items():
                    steps[key].extend(values)
                finished[s["episode"]] = (s["return"], s["t"])
                slots[i] = start(i)
    for env in envs:
        env.close()
    if failures > 0.01 * (failures + len(finished)):
        raise SystemExit(
            f"error: {failures} of {failures + len(finished)} episodes ended in an FMU error; dropping more "
            "than 1 % would bias every estimator (it keeps only the episodes that survived)"
        )
    arrays = {key: np.array(steps[key], dtype=dtype) for key, dtype in STEP_DTYPES.items()}
    kept = sorted(finished)
    arrays["episode_seed"] = np.array([seed + i for i in kept], dtype=np.int64)
    arrays["episode_return"] = np.array([finished[i][0] for i in kept], dtype=np.float64)
    arrays["episode_length"] = np.array([finished[i][1] for i in kept], dtype=np.int32)
    if log_outputs and output_names:
        arrays["outputs"] = np.array(steps["outputs"], dtype=np.float32)
        arrays["next_outputs"] = np.array(steps["next_outputs"], dtype=np.float32)
        arrays["output_names"] = np.array(output_names)
    unwrapped = envs[0].unwrapped
    reward_range = getattr(unwrapped, "reward_range", None)
    return_range = getattr(unwrapped, "return_range", None)
    meta = {
        "env_id": env_id,
        "env_kwargs": env_kwargs,
        "policy": policy_metadata(spec),
        "seed": seed,
        "reward_range": [float(v) for v in reward_range] if reward_range is not None else None,
        "return_range": [float(v) for v in return_range] if return_range is not None else None,
        "max_episode_steps": horizon(envs[0], action_repeat),
        "action_repeat": action_repeat,
        "n_actions": policy.n_actions,
        "fmu_failures": failures,
        "git_commit": git_commit(),
    }
    return arrays, meta


def save(path: str | Path, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **arrays)
    return path


CSV_COLUMNS = [
    "estimator",
    "estimate",
    "se",
    "lower_bound_ch",
    "lower_bound_t",
    "lower_bound_bca",
    "delta",
    "ess",
    "max_weight",
    "n",
    "truth",
    "truth_se",
    "clip",
]


@dataclass(kw_only=True)
class EstimateSettings:
    """How the estimators and bounds are computed: the flags of ``ope_is.py``, whose ``Args`` adds the data,
    the truth and the output folder to them (``ope_coverage.py`` sets them for each of its trials)."""

    eval: PolicySpec = field(default_factory=PolicySpec)
    """the policy to evaluate"""
    gamma: float = 1.0
    """the discount of the estimated return (1: the plain episode return)"""
    delta: float = 0.05
    """the bounds hold with probability at least 1 - delta"""
    bounds: tuple[Literal["ch", "t", "bca"], ...] = ("ch", "t", "bca")
    """which lower bounds: ch (exact), t and bca (approximate)"""
    hcope_split: float = 0.05
    """the share of the episodes (at least 2) held out to choose the concentration bound's threshold c"""
    return_min: float | None = None
    """the lowest return an episode can have (default: from the environment's return or reward range)"""
    return_max: float | None = None
    """the highest return an episode can have (default: likewise)"""
    clip: float | None = None
    """truncate every weight at this value (truncated IS: lower variance, biased; the CSV says so)"""
    dr_values: str | None = None
    """Q^ and V^ of the logged steps (fle_values.npz of scripts/ope_fle.py) for DR, WDR and DM"""
    threshold_return: float | None = None
    """also print the confidence with which the ch bound says J(pi_e) >= this return"""
    seed: int = 0
    """the seed of the held-out split and the bootstraps"""


@dataclass
class Bounded:
    """One estimator's per-episode terms in [0, 1] units, whose mean is (J - G_min) / (G_max - G_min)."""

    name: str
    x: np.ndarray
    g_min: float
    g_max: float

    def in_return_units(self, normalised: float) -> float:
        return self.g_min + (self.g_max - self.g_min) * normalised


def concentration_terms(
    e: Episodes, gamma: float, g_range: tuple[float, float], reward_range: tuple[float, float] | None
) -> list[Bounded]:
    """IS's X = rho (G - G_min)/(G_max - G_min) and, given per-step reward bounds, PDIS's
    X = sum_t gamma^t rho_{0:t} (r_t - r_min)/(G_max - G_min), with G_min = r_min sum_t gamma^t."""
    low, high = g_range
    log_w = np.cumsum(e.log_ratios, axis=1)
    terms = [Bounded("IS", np.exp(log_w[:, -1]) * (returns(e, gamma) - low) / (high - low), low, high)]
    if reward_range is not None:
        discount = discounts(e.rewards.shape[1], gamma)
        r_min = reward_range[0]
        g_min, g_max = r_min * discount.sum(), reward_range[1] * discount.sum()
        # past an episode's end r = 0 and rho stays: r - r_min >= 0 there too, and E X stays exact
        x = (np.exp(log_w) * (e.rewards - r_min)) @ discount / (g_max - g_min)
        terms.append(Bounded("PDIS", x, g_min, g_max))
    return terms


def check_settings(args: EstimateSettings) -> None:
    if args.clip is not None and args.clip <= 0:
        raise SystemExit(f"error: --clip must be > 0, not {args.clip}")
    if not 0 < args.hcope_split < 1:
        raise SystemExit(f"error: --hcope-split must lie in (0, 1), not {args.hcope_split}")
    if not 0 < args.gamma <= 1:
        raise SystemExit(f"error: --gamma must lie in (0, 1], not {args.gamma}")
    if not 0 < args.delta < 1:
        raise SystemExit(f"error: --delta must lie in (0, 1), not {args.delta}")


def evaluation_policy(spec: PolicySpec, meta: dict, obs_shape: tuple) -> Policy:
    """The policy to evaluate, made for the data's environment, which it must fit."""
    env = gym.make(meta["env_id"], **meta.get("env_kwargs", {}))
    policy = Policy(spec, meta["env_id"], env, "--eval")
    if policy.stateful and not (meta["policy"]["kind"] == "expert" and meta["policy"]["epsilon"] < 1):
        raise SystemExit(
            "error: --eval.kind expert acts on its whole history, which the log holds only where the "
            "expert itself logged the data (with epsilon < 1)"
        )
    if obs_shape != env.observation_space.shape:
        raise SystemExit(
            f"error: the data's observations have shape {obs_shape}, {meta['env_id']}'s {env.observation_space.shape}"
        )
    env.close()
    return policy


def mean_return(data: dict[str, np.ndarray], gamma: float) -> tuple[float, float]:
    """The mean discounted return of logged episodes and its standard error."""
    values = episode_returns(data, gamma)
    return float(values.mean()), float(values.std(ddof=1) / math.sqrt(len(values)))


def evaluation_log_probs(policy: Policy, data: dict[str, np.ndarray]) -> np.ndarray:
    """log pi_e(.|o) [N, A] of the logged steps. The expert's choice depends on its history, not
    the observation; in data it logged itself, its choice is each step's most likely action."""
    if policy.stateful:
        return epsilon_mixture(data["behaviour_probs"].argmax(1), policy.n_actions, policy.spec.epsilon)
    return policy.log_probs(data["obs"])


def estimate(
    data: dict[str, np.ndarray],
    meta: dict,
    eval_log_probs: np.ndarray,
    args: EstimateSettings,
    truth: tuple[float, float] = (math.nan, math.nan),
) -> tuple[list[dict], Episodes]:
    """One row per estimator (the CSV's columns) and the episodes' matrices, given log pi_e [N, A]
    of the logged steps (`evaluation_log_probs`)."""
    # importance sampling sees only what the behaviour could do: where the evaluation policy may take an
    # action the behaviour could not, every estimator here is biased, by an amount the log cannot tell
    uncovered = int(((eval_log_probs > -np.inf) & (data["behaviour_probs"] <= 0)).any(1).sum())
    if uncovered:
        raise SystemExit(
            f"error: at {uncovered} of the {len(data['action'])} logged steps the evaluation policy "
            f"({args.eval.describe()}) may take an action that the behaviour ({meta['policy']['kind']}) could not "
            "(probability 0): no importance-sampling estimate or bound from this log is valid; log with a "
            "behaviour that can take every action the evaluation policy can (e.g. --policy.epsilon > 0)"
        )
    e = episodes(data, eval_log_probs[np.arange(len(data["action"])), data["action"]], meta.get("max_episode_steps"))
    if args.clip is not None:
        # truncate each episode's cumulative weight, step by step, at the clip
        e.log_ratios = np.diff(np.minimum(np.cumsum(e.log_ratios, axis=1), math.log(args.clip)), axis=1, prepend=0.0)
    g_range, reward_range = return_bounds(meta, e.rewards.shape[1], args.gamma, args.return_min, args.return_max)
    g = returns(e, args.gamma)
    if g.min() < g_range[0] - 1e-9 or g.max() > g_range[1] + 1e-9:
        raise SystemExit(
            f"error: logged returns lie in [{g.min():.3f}, {g.max():.3f}], outside the bounds "
            f"[{g_range[0]:.3f}, {g_range[1]:.3f}]: give --return-min/--return-max that hold"
        )
    dr_q = dr_v = None
    if args.dr_values:
        with np.load(args.dr_values) as values:
            if "q" not in values or "v" not in values or len(values["q"]) != len(data["action"]):
                raise SystemExit(f"error: {args.dr_values} holds no q and v for the {len(data['action'])} logged steps")
            take = np.where(e.mask, e.rows, 0)
            dr_q, dr_v = values["q"][take], values["v"][take]
    estimates = point_estimates(e, args.gamma, dr_q, dr_v, seed=args.seed)
    diagnostics = weight_diagnostics(e)
    rng = np.random.default_rng(args.seed)
    bounds: dict[str, dict[str, float]] = {}
    for terms in concentration_terms(e, args.gamma, g_range, reward_range):
        found = {}
        if "ch" in args.bounds:
            hc = ch_lower_bound(terms.x, args.delta, args.hcope_split, rng)
            found["ch"] = terms.in_return_units(max(hc.lower, 0.0))
            if args.threshold_return is not None:
                threshold = (args.threshold_return - terms.g_min) / (terms.g_max - terms.g_min)
                confidence = ch_confidence(hc.post, hc.c, threshold)
                print(f"{terms.name}-CH: J(pi_e) >= {args.threshold_return:g} with confidence {confidence:.4f}")
        if "t" in args.bounds:
            found["t"] = terms.in_return_units(t_lower_bound(terms.x, args.delta))
        if "bca" in args.bounds:
            found["bca"] = terms.in_return_units(bca_lower_bound(terms.x, args.delta, args.seed))
        bounds[terms.name] = found
    rows = []
    for name, (value, se) in estimates.items():
        found = bounds.get(name, {})
        rows.append(
            {
                "estimator": name,
                "estimate": value,
                "se": se,
                "lower_bound_ch": found.get("ch", math.nan),
                "lower_bound_t": found.get("t", math.nan),
                "lower_bound_bca": found.get("bca", math.nan),
                "delta": args.delta,
                "ess": diagnostics["ess"],
                "max_weight": diagnostics["max_weight"],
                "n": e.n,
                "truth": truth[0],
                "truth_se": truth[1],
                "clip": "" if args.clip is None else f"{args.clip:g} (truncated: biased)",
            }
        )
    return rows, e
