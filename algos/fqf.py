"""FQF: fully parameterized quantile function (Yang et al., 2019), thesis Algorithm 5.

A fraction proposal network ξ gives each state N + 1 fractions 0 = τ_0 < ... < τ_N = 1; the quantile network ψ (IQN's:
state embedding ⊙ cosine embedding of a level, thesis eq. 25) evaluates F⁻¹ at their midpoints τ̂_i = (τ_i + τ_i+1) / 2,
so the return distribution of (s, a) is Σ_i (τ_i+1 - τ_i) δ_F⁻¹(τ̂_i | s, a) (thesis eq. 26). ψ learns by the quantile
Huber loss against the target r + γ F⁻¹_target(τ̂ | s', a*) at the same (detached) τ̂; ξ, fed a detached state
embedding and trained by its own optimizer, follows the 1-Wasserstein gradient of the fractions (thesis eq. 28).
"""

import copy
import os
import random
import signal
import sys
import tempfile
import time
from collections import deque
from dataclasses import dataclass, field
from functools import partial
from types import SimpleNamespace
from typing import Literal, NamedTuple, Optional, Union

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter

from envs import make_env, make_vector_env, record_crashes  # importing envs registers the environments
from envs.recipes import recipe_words

RECIPE_TABLE = "fqf"  # the table of a --recipe file whose flags this script takes over the shared ones (a copy keeps it)


@dataclass
class Args:
    """The defaults are ours for the blow-out (BENCHMARKS.md §4); Table 7.1 is the thesis's, which
    scripts/benchmarks/reproduce_thesis.py runs. The pump start-up needs --recipe recipes/pump_start_up.toml."""

    exp_name: str = os.path.basename(__file__)[: -len(".py")]  # the name of this experiment
    seed: int = 1  # seed of the experiment
    cuda: bool = True  # if toggled, cuda will be used when available
    save_model: bool = False  # save the model to `runs/{run_name}`, evaluate it, and keep the best evaluated one as `best.pt`
    resume: Optional[str] = None  # go on with the run of this checkpoint (`runs/{run_name}/checkpoint.pt`), with its flags
    recipe: Optional[str] = None  # a TOML file of tuned flags (recipes/pump_start_up.toml); the command line's override it
    eval_interval: int = 10_000  # every this many steps a greedy evaluation, the start state's distribution and a checkpoint
    eval_episodes: int = 10  # the number of greedy episodes of each evaluation

    # Algorithm specific arguments
    env_id: str = "BlowOut-v0"  # the id of the environment
    env_kwargs: dict[str, Union[bool, int, float, str]] = field(default_factory=dict)  # of gym.make: `--env-kwargs w3 0.5`
    total_timesteps: int = 60_000  # total timesteps of the experiments (Table 7.1: 305,000)
    learning_rate: float = 1e-3  # the learning rate of the quantile network's Adam (Table 7.1: 0.02)
    num_envs: int = 1  # the number of parallel environments feeding the replay buffer
    num_fractions: int = 32  # N, the fractions of each state (Table 7.1: 128; the FQF paper's 32 cost a quarter)
    fraction_lr: float = 2.5e-5  # the learning rate of the fraction proposal network's RMSprop (Table 7.1: 1e-8)
    risk: str = "neutral"  # the actions' distortion β: neutral, cvar, wang, cpw, pow, η as in cvar:0.1 (RISK_ETA's by default)
    buffer_size: int = 122_880  # the replay memory buffer size
    gamma: float = 0.99  # the discount factor gamma (Table 7.1: 0.9995)
    target_network_frequency: int = 1_000  # the timesteps it takes to update the target network (Table 7.1: 10,000)
    batch_size: int = 128  # the batch size of sample from the replay memory (Table 7.1: 1024)
    start_e: float = 1.0  # the starting epsilon for exploration (Table 7.1: 0.6)
    end_e: float = 0.0  # the ending epsilon for exploration
    exploration_fraction: float = 0.3  # the fraction of `total-timesteps` it takes from start-e to go end-e (Table 7.1: 0.5)
    learning_starts: int = 1_000  # timestep to start learning (Table 7.1: 30,700)
    train_frequency: int = 4  # the frequency of training (Table 7.1: 8)
    action_repeat: int = 1  # hold each action for this many env steps; the other flags count decisions
    n_step: int = 1  # the rewards in each target: r_t + γ r_t+1 + ... + γ^(n-1) r_t+n-1 + γ^n Z(s_t+n)
    n_step_cut: Literal["none", "exploration", "off-greedy"] = "none"  # stop n-step returns before random/non-greedy actions
    demo_episodes: int = 0  # episodes of the env's expert (`expert_policy()`) in the replay buffer for good, as in DQfD
    demo_batch_share: Optional[float] = None  # the demonstrations' share of every batch (None: uniform over the buffer)
    demo_n_step: Optional[int] = None  # the demonstrations' returns bootstrap after this many steps (None: --n-step)
    demo_margin: float = 0.0  # DQfD's margin loss: the expert's action's expected return above the others' by this
    demo_margin_fade: Optional[float] = None  # the margin loss's weight falls from 1 to 0 over this share of the run
    policy_averaging: float = 0.0  # the greedy policy: the online weights' moving average, this far towards them each update


def check_args(args: Args) -> None:
    """Stop before anything runs on flag values that cannot work, saying what to change."""
    errors = common_arg_errors(args)
    if args.num_fractions < 2:
        errors.append(f"--num-fractions is {args.num_fractions}: at least 2 are needed for a fraction to move.")
    if args.fraction_lr < 0:
        errors.append(f"--fraction-lr ({args.fraction_lr}) must not be negative (0 freezes the fractions).")
    try:
        parse_risk(args.risk)
    except ValueError as error:
        errors.append(str(error))
    if errors:
        raise SystemExit("error: " + "\n       ".join(errors))


RISK_ETA = {"neutral": None, "cvar": 0.25, "wang": -0.75, "cpw": 0.71, "pow": -2.0}  # Dabney et al.'s η of each measure


def parse_risk(risk: str) -> tuple[str, Optional[float]]:
    """--risk as (measure, η): "wang:-0.5", or "wang" for the measure's default η; a ValueError says what is wrong."""
    measure, colon, eta_text = risk.partition(":")
    if measure not in RISK_ETA or (colon and measure == "neutral"):
        raise ValueError(f"--risk {risk!r}: the measure is neutral, cvar, wang, cpw or pow, the last four with an optional :eta.")  # fmt: skip
    try:
        eta = float(eta_text) if colon else RISK_ETA[measure]
    except ValueError:
        eta = np.nan
    if eta is not None and not np.isfinite(eta):
        raise ValueError(f"--risk {risk!r}: the η after the colon must be a number, as in cvar:0.25.")
    if measure == "cvar" and not 0 < eta <= 1:
        raise ValueError(f"--risk {risk!r}: cvar's η is the fraction of worst returns: it must lie in (0, 1].")
    if measure == "cpw" and eta < 0.28:
        raise ValueError(f"--risk {risk!r}: cpw's η must be >= 0.28, below that the weighting is not monotone.")
    return measure, eta


def distort(taus: torch.Tensor, risk_measure: str, eta: Optional[float]) -> torch.Tensor:
    """β(τ) of the distortion risk measures of Dabney et al. (2018); E[F⁻¹(β(τ))] is the distorted expectation."""
    if risk_measure == "cvar":  # the mean of the worst η-fraction of returns
        return eta * taus
    if risk_measure == "wang":  # shifts the normal score of τ; η < 0 is risk-averse
        return torch.special.ndtr(torch.special.ndtri(taus) + eta)
    if risk_measure == "cpw":  # Tversky and Kahneman's probability weighting, monotone for η >= 0.28
        return taus**eta / (taus**eta + (1 - taus) ** eta) ** (1 / eta)
    if risk_measure == "pow":  # η < 0 is risk-averse, η > 0 risk-seeking
        exponent = 1 / (1 + abs(eta))
        return taus**exponent if eta >= 0 else 1 - (1 - taus) ** exponent
    return taus  # neutral


def midpoints(n: int, device=None) -> torch.Tensor:
    """The levels (2i + 1) / 2n, i = 0..n-1: n equally likely quantile levels, a deterministic sample of U[0, 1]."""
    return (torch.arange(n, dtype=torch.float32, device=device) + 0.5) / n


EMBEDDING_DIM = 64  # the width of the state embedding, which both networks read
NUM_COSINES = 64  # cos(π i τ), i = 1..64, embed a level τ (thesis eq. 25; i = 0's constant is the bias)


class QuantileNetwork(nn.Module):
    """ψ: F⁻¹(τ | s, a) for every action, from the state embedding ⊙ the cosine embedding of τ."""

    def __init__(self, obs_dim: int, n_actions: int):
        super().__init__()
        self.state_embedding = nn.Sequential(nn.Linear(obs_dim, 64), nn.ReLU(), nn.Linear(64, EMBEDDING_DIM), nn.ReLU())
        self.tau_embedding = nn.Sequential(nn.Linear(NUM_COSINES, EMBEDDING_DIM), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(EMBEDDING_DIM, 64), nn.ReLU(), nn.Linear(64, n_actions))
        self.register_buffer("frequencies", torch.pi * torch.arange(1, NUM_COSINES + 1), persistent=False)

    def forward(self, embedding: torch.Tensor, taus: torch.Tensor) -> torch.Tensor:
        """Quantiles [batch, n_taus, n_actions] at the levels taus [batch, n_taus] of the states `embedding` stands for."""
        return self.head(embedding[:, None] * self.tau_embedding(torch.cos(taus[..., None] * self.frequencies)))


class FractionProposalNetwork(nn.Module):
    """ξ: the fractions 0 = τ_0 < τ_1 < ... < τ_N = 1 of a state, as cumulative sums of a softmax."""

    def __init__(self, num_fractions: int):
        super().__init__()
        self.logits = nn.Linear(EMBEDDING_DIM, num_fractions)
        nn.init.xavier_uniform_(self.logits.weight, gain=0.01)  # near-zero logits: QR-DQN's uniform fractions first
        nn.init.zeros_(self.logits.bias)
        # every interval keeps 1% of its uniform width: the fractions stay strictly increasing in float32
        self.min_width = 0.01 / num_fractions

    def forward(self, embedding: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The fractions [batch, N + 1] and the entropy [batch] of the widths τ_i+1 - τ_i."""
        n = self.logits.out_features
        widths = self.min_width + (1 - n * self.min_width) * torch.softmax(self.logits(embedding), dim=1)
        zeros, ones = torch.zeros_like(widths[:, :1]), torch.ones_like(widths[:, :1])
        return torch.cat([zeros, torch.cumsum(widths[:, :-1], dim=1), ones], dim=1), -(widths * widths.log()).sum(1)


def distorted_q(quantile_network, embedding, taus: torch.Tensor, risk_measure: str, eta) -> torch.Tensor:
    """Q_β(s, a) = Σ_i (τ_i+1 - τ_i) F⁻¹(β(τ̂_i) | s, a) [batch, n_actions] on the fractions taus [batch, N + 1]: the
    midpoint rule for E[F⁻¹(β(τ))] (thesis eq. 23) on the proposed partition; neutral β gives Algorithm 5's Q."""
    quantiles = quantile_network(embedding, distort((taus[:, :-1] + taus[:, 1:]) / 2, risk_measure, eta))
    return (taus.diff(dim=1)[:, :, None] * quantiles).sum(1)


class FQF(nn.Module):
    """The agent as --save-model stores it: ψ and ξ, acting on the distorted expected return."""

    def __init__(self, quantile_network, fraction_network, risk_measure: str, risk_eta: Optional[float]):
        super().__init__()
        self.quantile_network, self.fraction_network, self.risk = quantile_network, fraction_network, (risk_measure, risk_eta)

    def fractions(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The states' embeddings and fractions."""
        embedding = self.quantile_network.state_embedding(obs)
        return embedding, self.fraction_network(embedding)[0]

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Distorted expected returns [batch, n_actions]; their argmax is the greedy action."""
        return distorted_q(self.quantile_network, *self.fractions(obs), *self.risk)

    def return_distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The quantiles at τ̂ and their probabilities τ_i+1 - τ_i, both [batch, n_actions, N] (thesis eq. 26)."""
        embedding, taus = self.fractions(obs)
        values = self.quantile_network(embedding, (taus[:, :-1] + taus[:, 1:]) / 2).transpose(1, 2)
        return values, taus.diff(dim=1)[:, None].expand_as(values)


def quantile_huber_loss(quantiles, tau_hats, target_quantiles, target_weights, kappa: float = 1.0) -> torch.Tensor:
    """Quantile Huber loss of quantiles [batch, N] at the levels tau_hats [batch, N] against the target Σ_j w_j δ_target_j
    (target_quantiles, target_weights [batch, N']): with δ_ij = target_j - pred_i, |τ̂_i - 1{δ_ij < 0}| L_κ(δ_ij) / κ
    summed over i, over j with the w_j (the target's τ_j+1 - τ_j, not Yang et al.'s 1/N), averaged over the batch."""
    # [batch, N, N'] views, no copies: huber_loss forms δ in the same pass
    pred, target = torch.broadcast_tensors(quantiles[:, :, None], target_quantiles[:, None, :])
    weight = torch.where(target < pred, 1 - tau_hats[:, :, None], tau_hats[:, :, None])
    per_target = (weight * F.huber_loss(pred, target, reduction="none", delta=kappa)).sum(1)
    return (per_target * target_weights).sum(1).mean() / kappa


def fraction_loss(taus: torch.Tensor, quantiles_at_taus: torch.Tensor, quantiles: torch.Tensor) -> torch.Tensor:
    """A loss whose gradient in τ_1..τ_N-1 (taus [batch, N + 1]) is W_1's, |F⁻¹(τ_i) - F⁻¹(τ̂_i-1)| - |F⁻¹(τ_i) - F⁻¹(τ̂_i)|
    (quantiles_at_taus [batch, N - 1] at τ_i, quantiles [batch, N] at τ̂), averaged over the batch: thesis eq. 28 where
    F⁻¹ is monotone; where a learnt F⁻¹ crosses, eq. 28 pushes fractions the wrong way (it diverged on CartPole-v1)."""
    w1_gradient = (quantiles_at_taus - quantiles[:, :-1]).abs() - (quantiles_at_taus - quantiles[:, 1:]).abs()
    return (w1_gradient.detach() * taus[:, 1:-1]).sum(1).mean()


def log_start_distribution(writer: SummaryWriter, agent: FQF, start_obs: torch.Tensor, step: int) -> None:
    """Each action's distorted expected return at the start, and the favoured one's staircase (eq. 26) at 1000 midpoints."""
    with torch.no_grad():
        values, weights = agent.return_distribution(start_obs)
        start_q = agent.q_values(start_obs)[0]
    for action, value in enumerate(start_q.tolist()):  # which action the start favours, by how much
        writer.add_scalar(f"start_q/{action}", value, step)
    values, cumulative = values[0, start_q.argmax()], weights[0, start_q.argmax()].cumsum(0)
    steps = torch.searchsorted(cumulative, midpoints(1000, start_obs.device)).clamp(max=len(cumulative) - 1)
    writer.add_histogram("distributions/start_state_return", values[steps], step)


class Batch(NamedTuple):
    obs: torch.Tensor
    actions: torch.Tensor
    next_obs: torch.Tensor
    rewards: torch.Tensor
    discounts: torch.Tensor
    demos: torch.Tensor  # 1 for the expert's transitions (--demo-episodes), else 0


class ReplayBuffer:
    """n-step transitions (s_t, a_t, s_t+k, sum_{i<k} γ^i r_t+i, γ^k) in preallocated arrays, the oldest overwritten
    (demonstrations stay for good), sampled uniformly: k = n_step, or fewer where the episode ends (discount 0 at a
    terminal state), before a cut action (`cut_returns`) or past `demo_n_step`; a step that ended with an FMU error
    is none, the steps before it bootstrap from the last state the FMU computed."""

    def __init__(self, capacity, obs_dim, device, num_envs, n_step, gamma, cut_returns=False, demo_n_step=None):
        self.obs, self.next_obs = np.zeros((capacity, obs_dim), np.float32), np.zeros((capacity, obs_dim), np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.rewards, self.discounts, self.demos = (np.zeros(capacity, dtype=np.float32) for _ in range(3))
        self.capacity, self.device, self.pos, self.size = capacity, device, 0, 0
        self.n_step, self.discount_powers = n_step, gamma ** np.arange(n_step + 1)  # γ^0 .. γ^n
        self.cut_returns, self.demo_n_step = cut_returns, demo_n_step
        self.demo_size = 0  # the demonstrations fill [0, demo_size), which the ring never overwrites
        self.pending = [deque() for _ in range(num_envs)]  # per env: the last < n_step (obs, action, reward, cut)

    def add(self, obs, actions, next_obs, rewards, terminations, truncations, fmu_errors, cut=None, demo=False) -> None:
        """One step of every environment (arrays with a leading env axis); `cut`: the actions n-step returns stop
        before (None: none); `demo`: the expert's steps, one environment's (the first's queue) at a time."""
        for i, pending in zip(range(len(obs)), self.pending):
            if not fmu_errors[i]:
                pending.append((obs[i], actions[i], rewards[i], cut is not None and bool(cut[i])))
            if fmu_errors[i] or terminations[i] or truncations[i]:
                last_obs, terminated = (obs[i], False) if fmu_errors[i] else (next_obs[i], bool(terminations[i]))
                while pending:
                    self._store(pending, last_obs, terminated, demo)
                    pending.popleft()
            elif len(pending) == self.n_step:
                self._store(pending, next_obs[i], False, demo)
                pending.popleft()

    def _store(self, pending: deque, last_obs, terminated: bool, demo: bool) -> None:
        """The transition from the oldest pending step to `last_obs`, or to where its return is cut."""
        steps = len(pending)
        if self.cut_returns:
            steps = next((k for k in range(1, len(pending)) if pending[k][3]), steps)
        if demo and self.demo_n_step is not None:
            steps = min(steps, self.demo_n_step)
        if steps < len(pending):
            last_obs, terminated = pending[steps][0], False
        self.obs[self.pos], self.actions[self.pos], self.next_obs[self.pos] = pending[0][0], pending[0][1], last_obs
        self.rewards[self.pos] = sum(step[2] * discount for step, discount in zip(pending, self.discount_powers[:steps]))
        self.discounts[self.pos] = 0.0 if terminated else self.discount_powers[steps]
        self.demos[self.pos] = demo
        self.pos = self.pos + 1 if self.pos + 1 < self.capacity else self.demo_size
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch_size: int, demo_share: Optional[float] = None) -> Batch:
        """A batch drawn uniformly, or a `demo_share` of it from the demonstrations and the rest from the agent's own."""
        if demo_share is None or not 0 < self.demo_size < self.size:
            idx = np.random.randint(0, self.size, size=batch_size)
        else:
            n_demos = round(demo_share * batch_size)
            demos = np.random.randint(0, self.demo_size, size=n_demos)
            idx = np.concatenate([demos, np.random.randint(self.demo_size, self.size, size=batch_size - n_demos)])
        return Batch(*(torch.from_numpy(getattr(self, name)[idx]).to(self.device) for name in Batch._fields))

    def state_dict(self) -> dict:
        """The stored transitions, the write position and the steps still pending, for a checkpoint."""
        arrays = {name: getattr(self, name)[: self.size] for name in Batch._fields}
        pending = [list(steps) for steps in self.pending]
        return {**arrays, "pos": self.pos, "size": self.size, "demo_size": self.demo_size, "pending": pending}

    def load_state_dict(self, state: dict) -> None:
        for name in Batch._fields:
            getattr(self, name)[: state["size"]] = state[name]
        self.pos, self.size, self.demo_size = state["pos"], state["size"], state["demo_size"]
        self.pending = [deque(steps) for steps in state["pending"]]


def add_demonstrations(rb: ReplayBuffer, env: gym.Env, episodes: int, seed: int) -> None:
    """The environment's expert's `episodes` episodes (seeds seed, seed + 1, ...), every step into the buffer for good."""
    policy, episodic_returns = env.unwrapped.expert_policy(), []
    for episode in range(episodes):
        (obs, _), done, episodic_return = env.reset(seed=seed + episode), False, 0.0
        policy.reset()
        while not done:
            action = policy(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            step = (obs[None], np.array([action]), next_obs[None], np.array([reward]), [terminated], [truncated])
            rb.add(*step, ["fmu_error" in info], demo=True)
            obs, episodic_return, done = next_obs, episodic_return + float(reward), terminated or truncated
        episodic_returns.append(episodic_return)
    if rb.size >= rb.capacity:
        raise SystemExit(f"error: the demonstrations ({rb.size} transitions) fill the whole buffer: enlarge --buffer-size.")
    rb.demo_size = rb.size
    print(f"{episodes} expert episodes in the buffer ({rb.size} transitions), mean return {np.mean(episodic_returns):.2f}")


def margin_loss(q_values: torch.Tensor, actions: torch.Tensor, demos: torch.Tensor, margin: float) -> torch.Tensor:
    """DQfD's large-margin loss, max_a [Q(s, a) + margin 1{a != a_E}] - Q(s, a_E), over the expert's transitions only."""
    margins = torch.full_like(q_values, margin).scatter_(1, actions[:, None], 0.0)
    return (((q_values + margins).max(1).values - q_values.gather(1, actions[:, None])[:, 0]) * demos).mean()


def main(args: Args) -> None:
    checkpoint = load_checkpoint(args.resume) if args.resume else None
    if checkpoint is not None:
        args = Args(**{**checkpoint["args"], "resume": args.resume})
    check_args(args)
    device = set_up_torch(args)
    envs = make_vector_env(args.env_id, args.env_kwargs, args.action_repeat, args.num_envs, args.demo_episodes > 0)
    risk_measure, risk_eta = parse_risk(args.risk)
    args.risk = risk_measure if risk_eta is None else f"{risk_measure}:{risk_eta}"  # as trained, the default η spelled out
    obs_dim, n_actions = envs.single_observation_space.shape[0], int(envs.single_action_space.n)
    run_dir = make_run_dir(args, checkpoint)

    quantile_network, fraction_network = QuantileNetwork(obs_dim, n_actions), FractionProposalNetwork(args.num_fractions)
    q_network = FQF(quantile_network, fraction_network, risk_measure, risk_eta).to(device)  # the agent: ψ and ξ
    # fused: one kernel for all parameters, a third of an update's time on small networks
    optimizer = torch.optim.Adam(quantile_network.parameters(), lr=args.learning_rate, eps=0.01 / args.batch_size, fused=True)
    # the FQF paper's optimizer for ξ: RMSprop, whose steps are about lr whatever the gradient's scale
    fraction_optimizer = torch.optim.RMSprop(fraction_network.parameters(), lr=args.fraction_lr, alpha=0.95, eps=1e-5)
    target_network = copy.deepcopy(q_network)
    trained = {"q_network": q_network, "target_network": target_network, "optimizer": optimizer}  # what a checkpoint holds
    trained["fraction_optimizer"] = fraction_optimizer
    target_quantile_network = target_network.quantile_network  # the target's ξ goes unused: s' takes the online fractions
    # the greedy policy that evaluations and the saved model act with; training's actions are the online network's
    policy_network = q_network
    if args.policy_averaging > 0:
        policy_network = trained["averaged_network"] = copy.deepcopy(q_network)
    cut_returns = args.n_step_cut != "none"
    rb = ReplayBuffer(args.buffer_size, obs_dim, device, args.num_envs, args.n_step, args.gamma, cut_returns, args.demo_n_step)
    eval_env = make_env(args.env_id, args.env_kwargs, args.action_repeat)()
    if checkpoint is None:
        if args.demo_episodes:
            add_demonstrations(rb, eval_env, args.demo_episodes, seed=args.seed + 1_000_000)
        obs, _ = envs.reset(seed=args.seed)
        envs.action_space.seed(args.seed)
        start_step, book = 0, start_bookkeeping(obs, device)
    else:
        start_step, obs, book = resume_run(checkpoint, trained, rb, envs)
        print(f"resuming {run_dir} at step {start_step}/{args.total_timesteps}, with the flags it was started with")
    writer = open_writer(run_dir, args, checkpoint)
    save = partial(save_model, network=policy_network, args=args, obs_dim=obs_dim, n_actions=n_actions)
    batch_idx, no_fmu_errors = torch.arange(args.batch_size, device=device), np.zeros(args.num_envs, dtype=bool)
    margin_fade_steps = (args.demo_margin_fade or np.inf) * args.total_timesteps  # never: the weight stays 1

    stop, steps_done = StopSignal(), start_step
    # global_step counts transitions; each iteration adds one per environment
    for global_step in range(start_step, args.total_timesteps, args.num_envs):
        # ALGO LOGIC: ε-greedy, a coin per environment; uniformly random until learning starts (as in SB3)
        epsilon = linear_schedule(args.start_e, args.end_e, args.exploration_fraction * args.total_timesteps, global_step)
        epsilon = 1.0 if global_step < args.learning_starts else epsilon
        actions = envs.action_space.sample()
        explore = np.random.random(args.num_envs) < epsilon
        obs_tensor = torch.as_tensor(obs, dtype=torch.float32, device=device)
        if not explore.all():
            with torch.no_grad():
                q_values = q_network.q_values(obs_tensor)
            actions = np.where(explore, actions, q_values.argmax(1).cpu().numpy())
        cut = explore  # the actions the n-step returns stop before
        if args.n_step_cut == "off-greedy":  # all those the evaluated policy would not take
            if explore.all() or policy_network is not q_network:
                with torch.no_grad():
                    q_values = policy_network.q_values(obs_tensor)
            cut = actions != q_values.argmax(1).cpu().numpy()

        # the instances step (in worker processes: side by side) while the network trains on the steps before
        envs.step_async(actions)

        # ALGO LOGIC: training
        if global_step > args.learning_starts:
            # with several envs an iteration spans several steps, so it may owe more than one update
            n_updates = n_multiples(global_step, args.num_envs, args.train_frequency)
            for _ in range(n_updates):
                data = rb.sample(args.batch_size, args.demo_batch_share)
                embedding = quantile_network.state_embedding(data.obs)
                taus, entropy = fraction_network(embedding.detach())  # ξ's loss must not move ψ
                tau_hats, widths = ((taus[:, :-1] + taus[:, 1:]) / 2).detach(), taus.diff(dim=1).detach()
                all_quantiles = quantile_network(embedding, tau_hats)
                quantiles = all_quantiles[batch_idx, :, data.actions]
                with torch.no_grad():
                    # a* maximises the target network's distorted Q on the fractions ξ proposes for s'
                    _, next_taus = q_network.fractions(data.next_obs)
                    next_embedding = target_quantile_network.state_embedding(data.next_obs)
                    next_q = distorted_q(target_quantile_network, next_embedding, next_taus, risk_measure, risk_eta)
                    # the target distribution on the prediction's τ̂, with their probabilities
                    next_quantiles = target_quantile_network(next_embedding, tau_hats)[batch_idx, :, next_q.argmax(1)]
                    target_quantiles = data.rewards[:, None] + data.discounts[:, None] * next_quantiles
                    quantiles_at_taus = quantile_network(embedding, taus[:, 1:-1])[batch_idx, :, data.actions]
                td_loss = quantile_huber_loss(quantiles, tau_hats, target_quantiles, widths)
                loss, demo_loss = td_loss, None
                if args.demo_margin > 0:  # on the expected return, the fraction-weighted quantiles
                    batch_q_values = (widths[:, :, None] * all_quantiles).sum(1)
                    demo_loss = margin_loss(batch_q_values, data.actions, data.demos, args.demo_margin)
                    loss = loss + linear_schedule(1.0, 0.0, margin_fade_steps, global_step) * demo_loss
                fraction_objective = fraction_loss(taus, quantiles_at_taus, quantiles)

                fraction_optimizer.zero_grad()  # the two losses' graphs and parameters are apart: either may step first
                fraction_objective.backward()
                fraction_optimizer.step()
                optimizer.zero_grad()
                loss.backward()
                optimizer.step()
                if args.policy_averaging > 0:
                    polyak_update(q_network, policy_network, args.policy_averaging)

            if n_updates and n_multiples(global_step, args.num_envs, 100):
                with torch.no_grad():  # expected returns: the prediction's, its target's, the target network's
                    q_taken, target_q = (widths * quantiles).sum(1), (widths * target_quantiles).sum(1)
                    target_taken = target_quantile_network(target_quantile_network.state_embedding(data.obs), tau_hats)
                    target_network_q = (widths * target_taken[batch_idx, :, data.actions]).sum(1)
                log_losses(writer, global_step, loss, td_loss, demo_loss, q_taken, target_q, target_network_q, data.demos)
                writer.add_scalar("losses/fraction_loss", fraction_objective.item(), global_step)
                # log N for uniform fractions, towards 0 as they collapse onto one interval
                writer.add_scalar("losses/fraction_entropy", entropy.mean().item(), global_step)
                writer.add_scalar("charts/fraction_max_width", widths.max(1).values.mean().item(), global_step)

            if n_multiples(global_step, args.num_envs, args.target_network_frequency):
                target_network.load_state_dict(q_network.state_dict())

        next_obs, rewards, terminations, truncations, infos = envs.step_wait()
        # Bootstrapping stops only at a true terminal state, not at a time-limit truncation.
        rb.add(obs, actions, next_obs, rewards, terminations, truncations, infos.get("_fmu_error", no_fmu_errors), cut)
        dones = terminations | truncations
        record_step(writer, book, infos, dones, global_step)
        if dones.any():
            next_obs, _ = envs.reset(options={"reset_mask": dones})
        obs = next_obs

        if n_multiples(global_step, args.num_envs, 100):
            writer.add_scalar("charts/SPS", int((global_step + args.num_envs) / (time.time() - book.start_time)), global_step)
            writer.add_scalar("charts/epsilon", epsilon, global_step)
        if args.eval_interval and n_multiples(global_step, args.num_envs, args.eval_interval):
            evaluate_during_training(policy_network, eval_env, args, writer, book, global_step, save, device)
            log_start_distribution(writer, q_network, book.start_obs, global_step)

        steps_done = global_step + args.num_envs
        print_progress(book, start_step, steps_done, args.total_timesteps, epsilon)
        if stop.signum is not None or (args.eval_interval and n_multiples(global_step + 1, args.num_envs, args.eval_interval)):
            save_checkpoint(f"{run_dir}/checkpoint.pt", args, steps_done, obs, book, trained, rb, envs)
        if stop.signum is not None:
            break
    stop.restore()
    envs.close()
    finish_run(args, run_dir, stop, steps_done, writer, book, save, policy_network, eval_env, device)


# --- the run machinery: the same words in every algos/ script (tests/test_scripts_agree.py) --------------------------


def common_arg_errors(args) -> list[str]:
    """What is wrong with the flags that every script has, a line each."""
    checks = [
        (args.batch_size > args.buffer_size, f"--batch-size ({args.batch_size}) is larger than --buffer-size ({args.buffer_size}): lower the batch size or enlarge the buffer."),
        (args.learning_starts >= args.total_timesteps, f"--learning-starts ({args.learning_starts}) must be below --total-timesteps ({args.total_timesteps}), or training never starts."),
        (not 0 < args.gamma <= 1, f"--gamma ({args.gamma}) must lie in (0, 1]."),
        (not args.learning_rate > 0, f"--learning-rate ({args.learning_rate}) must be positive."),
        (not 0 <= args.start_e <= 1 or not 0 <= args.end_e <= 1, f"--start-e ({args.start_e}) and --end-e ({args.end_e}) must lie in [0, 1]."),
        (args.exploration_fraction < 0, f"--exploration-fraction ({args.exploration_fraction}) must be >= 0."),
        (args.eval_episodes < 1, f"--eval-episodes ({args.eval_episodes}) must be >= 1."),
        (args.eval_interval < 0, f"--eval-interval ({args.eval_interval}) must be >= 0 (0: no evaluations and checkpoints)."),
        (min(args.num_envs, args.train_frequency, args.target_network_frequency) < 1, "--num-envs, --train-frequency and --target-network-frequency must be >= 1."),
        (min(args.action_repeat, args.n_step) < 1, f"--action-repeat ({args.action_repeat}) and --n-step ({args.n_step}) must be >= 1."),
        (min(args.demo_episodes, args.demo_margin) < 0, f"--demo-episodes ({args.demo_episodes}) and --demo-margin ({args.demo_margin}) must be >= 0."),
        (not 0 <= (args.demo_batch_share or 0) <= 1, f"--demo-batch-share ({args.demo_batch_share}) must lie in [0, 1]."),
        (args.demo_n_step is not None and args.demo_n_step < 1, f"--demo-n-step ({args.demo_n_step}) must be >= 1 (None: --n-step)."),
        (not 0 < (1 if args.demo_margin_fade is None else args.demo_margin_fade) <= 1, f"--demo-margin-fade ({args.demo_margin_fade}) must lie in (0, 1] (None: no fade)."),
        (not 0 <= args.policy_averaging <= 1, f"--policy-averaging ({args.policy_averaging}) must be in [0, 1] (0: the online network acts)."),
        (not args.demo_episodes and args.demo_batch_share is not None, "--demo-batch-share needs --demo-episodes (0) to put demonstrations in the buffer."),
        (not args.demo_episodes and args.demo_n_step is not None, "--demo-n-step needs --demo-episodes (0) to put demonstrations in the buffer."),
    ]  # fmt: skip
    return [message for wrong, message in checks if wrong]


def set_up_torch(args) -> torch.device:
    """Seed every generator, take one thread (as fast for these small networks, and beside other runs), pick the device."""
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = True
    torch.set_num_threads(1)
    # Adam's moments of the untaken actions' outputs decay into denormal floats, many times slower on a CPU
    torch.set_flush_denormal(True)
    return torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")


def linear_schedule(start_e: float, end_e: float, duration: float, t: int) -> float:
    """Moves linearly from start_e to end_e over `duration` steps, then stays at end_e: ε, and the margin's weight."""
    return end_e if t >= duration else start_e + (end_e - start_e) * t / duration


def n_multiples(start: int, length: int, interval: int) -> int:
    """How many multiples of `interval` lie in [start, start + length): one iteration of `length` envs."""
    return (start + length - 1) // interval - (start - 1) // interval


def polyak_update(online: nn.Module, averaged: nn.Module, weight: float) -> None:
    """Move each of `averaged`'s weights `weight` of the way towards `online`'s: --policy-averaging's moving average."""
    with torch.no_grad():
        for param, averaged_param in zip(online.parameters(), averaged.parameters()):
            averaged_param.lerp_(param, weight)


def log_losses(writer, step: int, loss, td_loss, demo_loss, q_taken, target_q, target_network_q, demos) -> None:
    """Why a run learns or not: losses, expected returns, their TD error and distance from the target network's."""
    writer.add_scalar("losses/loss", loss.item(), step)
    writer.add_scalar("losses/td_loss", td_loss.item(), step)
    if demo_loss is not None:
        writer.add_scalar("losses/margin_loss", demo_loss.item(), step)
    writer.add_scalar("losses/q_values", q_taken.mean().item(), step)
    writer.add_scalar("losses/td_error", (target_q - q_taken).abs().mean().item(), step)
    writer.add_scalar("losses/target_gap", (target_network_q - q_taken).abs().mean().item(), step)
    writer.add_scalar("charts/demo_share", demos.mean().item(), step)


def start_bookkeeping(obs: np.ndarray, device: torch.device) -> SimpleNamespace:
    """What the loop keeps besides the networks, the buffer and the environments, in the checkpoints too."""
    return SimpleNamespace(
        start_obs=torch.tensor(obs[:1], dtype=torch.float32, device=device),  # whose return distribution is logged
        fmu_failures=0,
        best_greedy_return=-np.inf,  # best.pt's
        last_evaluation=None,  # (greedy return, step)
        start_time=time.time(),
        last_lines=[time.time()] * 2,  # when the terminal last had a progress line and an episode's return
    )


def record_step(writer, book: SimpleNamespace, infos: dict, dones: np.ndarray, step: int) -> None:
    """One step of every environment: FMU failures, and each finished episode's return, length and reward terms."""
    if "fmu_error" in infos:
        for message in infos["fmu_error"][infos["_fmu_error"]]:
            book.fmu_failures += 1
            print(f"global_step={step}, FMU error: {message}")
        writer.add_scalar("charts/fmu_failures", book.fmu_failures, step)
    for i in np.flatnonzero(dones):
        if time.time() - book.last_lines[1] >= 1.0:  # short episodes would flood the terminal
            print(f"global_step={step}, episodic_return={infos['episode']['r'][i]}")
            book.last_lines[1] = time.time()
        writer.add_scalar("charts/episodic_return", infos["episode"]["r"][i], step)
        writer.add_scalar("charts/episodic_length", infos["episode"]["l"][i], step)
        for name, sums in infos.get("episode_reward_terms", {}).items():
            if not name.startswith("_"):  # "_name" masks the envs that have the term
                writer.add_scalar(f"reward_terms/{name}", sums[i], step)


def print_progress(book: SimpleNamespace, start_step: int, steps_done: int, total: int, epsilon: float) -> None:
    """Every 10 s: the step, SPS, the time left, ε, the last evaluation and the FMU failures."""
    if time.time() - book.last_lines[0] >= 10.0:
        sps = (steps_done - start_step) / (time.time() - book.start_time)
        minutes, seconds = divmod(int((total - steps_done) / sps), 60)
        evaluation = "none yet" if book.last_evaluation is None else "%.2f at step %d" % book.last_evaluation
        print(f"step {steps_done}/{total}, {sps:.0f} SPS, {minutes}m{seconds:02d}s left, epsilon {epsilon:.3f}, greedy return {evaluation}, {book.fmu_failures} FMU failures", flush=True)  # fmt: skip
        book.last_lines[0] = time.time()


class StopSignal:
    """SIGINT (Ctrl-C) or SIGTERM stops the loop after its step, the model and a checkpoint saved; a second, at once."""

    def __init__(self):
        self.signum = None
        self.previous = {signum: signal.signal(signum, self.handle) for signum in (signal.SIGINT, signal.SIGTERM)}

    def handle(self, signum, frame) -> None:
        if self.signum is not None:
            os._exit(128 + signum)
        self.signum = signum
        print(f"{signal.Signals(signum).name}: saving the model and a checkpoint after this step (again: stop at once)")

    def restore(self) -> None:
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)


def make_run_dir(args, checkpoint: Optional[dict]) -> str:
    """runs/{env_id}__{exp_name}__{seed}__{time} (a resumed run's own), made and tried before anything slow runs."""
    run_dir = f"runs/{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    # absolute: TensorBoard's writer thread writes there even if the working directory changes
    run_dir = os.path.abspath(run_dir if checkpoint is None else os.path.dirname(args.resume) or ".")
    try:
        os.makedirs(run_dir, exist_ok=True)
        tempfile.TemporaryFile(dir=run_dir).close()
    except OSError as error:
        raise SystemExit(f"error: cannot write the run directory {run_dir}: {error}")
    record_crashes(run_dir)  # says where an earlier run beside it crashed, and has this one say it
    return run_dir


def open_writer(run_dir: str, args, checkpoint: Optional[dict]) -> SummaryWriter:
    """TensorBoard's writer, opened just before training; a resumed run hides what was logged after its checkpoint."""
    writer = SummaryWriter(run_dir, purge_step=None if checkpoint is None else checkpoint["step"])
    if checkpoint is None:
        table = "\n".join([f"|{key}|{value}|" for key, value in vars(args).items()])
        writer.add_text("hyperparameters", f"|param|value|\n|-|-|\n{table}")
    return writer


def save_checkpoint(path: str, args, step: int, obs, book: SimpleNamespace, trained: dict, rb, envs) -> None:
    """All the run needs to go on from `step` as if it had not stopped, written whole or not at all (renamed into place)."""
    rng = {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state()}
    rng["cuda"] = torch.cuda.get_rng_state_all() if torch.cuda.is_available() else []
    rng["action_space"] = envs.action_space.np_random.bit_generator.state
    parts = {name: part.state_dict() for name, part in trained.items()}
    state = {"script": os.path.basename(__file__), "args": dict(vars(args)), "step": step, "rng": rng, "obs": obs}
    episodes = envs.get_attr("episode")  # what each environment's episode so far is made of
    torch.save({**state, **parts, "replay_buffer": rb.state_dict(), "book": vars(book), "episodes": episodes}, path + ".tmp")
    os.replace(path + ".tmp", path)


def load_checkpoint(path: str) -> dict:
    """The checkpoint --resume names, with a clear error for a missing file or another script's."""
    if not os.path.isfile(path):
        raise SystemExit(f"error: --resume {path}: no such file (a run writes runs/<run>/checkpoint.pt).")
    checkpoint, script = torch.load(path, map_location="cpu", weights_only=False), os.path.basename(__file__)
    if not isinstance(checkpoint, dict) or checkpoint.get("script") != script:
        raise SystemExit(f"error: --resume {path} is not a checkpoint of {script}.")
    return checkpoint


def resume_run(checkpoint: dict, trained: dict, rb, envs) -> tuple[int, np.ndarray, SimpleNamespace]:
    """Networks, optimizers, buffer, bookkeeping and every random generator as the checkpoint left them, and each
    environment's episode replayed to where it was. The checkpoint's step, observations and bookkeeping."""
    for name, part in trained.items():
        part.load_state_dict(checkpoint[name])
    rb.load_state_dict(checkpoint["replay_buffer"])
    book = SimpleNamespace(**{**checkpoint["book"], "start_time": time.time(), "last_lines": [time.time()] * 2})
    envs.set_attr("episode", list(checkpoint["episodes"]))
    for i, obs in enumerate(envs.call("replay")):
        if not np.array_equal(obs, checkpoint["obs"][i]):
            raise SystemExit(f"error: environment {i} did not return to the checkpoint's state: --resume needs an environment whose episodes depend only on its seed and actions.")  # fmt: skip
    random.setstate(checkpoint["rng"]["python"])
    np.random.set_state(checkpoint["rng"]["numpy"])
    torch.set_rng_state(checkpoint["rng"]["torch"])
    if torch.cuda.is_available():
        torch.cuda.set_rng_state_all(checkpoint["rng"]["cuda"])
    envs.action_space.np_random.bit_generator.state = checkpoint["rng"]["action_space"]
    return checkpoint["step"], checkpoint["obs"], book


def save_model(path: str, network: nn.Module, args, obs_dim: int, n_actions: int) -> None:
    """Weights and flags, all that `load_model` needs."""
    model = {"args": dict(vars(args)), "obs_dim": obs_dim, "n_actions": n_actions}
    torch.save({**model, "model_state_dict": network.state_dict()}, path)


def load_model(path: str, device: str = "cpu") -> tuple[FQF, dict]:
    """Rebuild the agent saved by --save-model (ψ and ξ) from the file alone, in eval mode."""
    saved = torch.load(path, map_location=device)
    args = saved["args"]
    networks = QuantileNetwork(saved["obs_dim"], saved["n_actions"]), FractionProposalNetwork(args["num_fractions"])
    model = FQF(*networks, *parse_risk(args["risk"])).to(device)
    model.load_state_dict(saved["model_state_dict"])
    return model.eval(), saved


def greedy_returns(model, env: gym.Env, episodes: int, seed: int, device: str = "cpu") -> tuple[list[float], list[bool]]:
    """Returns of greedy episodes (seeds seed, seed + 1, ...), and their `info["is_success"]` where the env says it."""
    episodic_returns, successes = [], []
    for episode in range(episodes):
        (obs, _), done, episodic_return = env.reset(seed=seed + episode), False, 0.0
        while not done:
            with torch.no_grad():
                action = model.q_values(torch.as_tensor(obs, dtype=torch.float32, device=device)[None]).argmax(1).item()
            obs, reward, terminated, truncated, info = env.step(action)
            episodic_return, done = episodic_return + float(reward), terminated or truncated
        episodic_returns.append(episodic_return)
        if "is_success" in info:
            successes.append(bool(info["is_success"]))
    return episodic_returns, successes


def evaluate_during_training(network, eval_env, args, writer, book: SimpleNamespace, step: int, save, device) -> None:
    """Greedy episodes on an env of their own, logged; with --save-model the best so far is best.pt (returns dip mid-run)."""
    returns, successes = greedy_returns(network, eval_env, args.eval_episodes, args.seed, str(device))
    writer.add_scalar("eval/greedy_return", np.mean(returns), step)
    if successes:
        writer.add_scalar("eval/success_rate", np.mean(successes), step)
    print(f"global_step={step}, greedy_return={np.mean(returns)}", flush=True)
    book.last_evaluation = (float(np.mean(returns)), step)
    if args.save_model and np.mean(returns) > book.best_greedy_return:
        book.best_greedy_return = float(np.mean(returns))
        save(f"{writer.log_dir}/best.pt")


def finish_run(args, run_dir: str, stop: StopSignal, steps: int, writer, book, save, network, eval_env, device) -> None:
    """Stopped by a signal: save the model, say how to resume, exit 128 + signal; else with --save-model save and judge it."""
    model_path, checkpoint_path = f"{run_dir}/{args.exp_name}.pt", f"{run_dir}/checkpoint.pt"
    if stop.signum is not None:
        save(model_path)
        writer.close()
        name, script = signal.Signals(stop.signum).name, os.path.relpath(__file__)
        print(f"stopped by {name} at step {steps}: model saved to {model_path}, checkpoint to {checkpoint_path}; resume with: python {script} --resume {checkpoint_path}", flush=True)  # fmt: skip
        sys.exit(128 + stop.signum)
    if args.save_model:
        save(model_path)
        episodic_returns, _ = greedy_returns(network, eval_env, args.eval_episodes, args.seed, str(device))
        for idx, episodic_return in enumerate(episodic_returns):
            writer.add_scalar("eval/episodic_return", episodic_return, idx)
        if np.mean(episodic_returns) > book.best_greedy_return:  # on the evaluations' seeds: the final model is the best
            book.best_greedy_return = float(np.mean(episodic_returns))
            save(f"{run_dir}/best.pt")
        print(f"the best greedy evaluation ({book.best_greedy_return:.2f}) saved to {run_dir}/best.pt")
        print(f"model saved to {model_path}, greedy return {np.mean(episodic_returns):.2f} over {args.eval_episodes} episodes; evaluate it with: python scripts/evaluate_policy.py --model {model_path}")  # fmt: skip
    eval_env.close()
    writer.close()


def parse_args(argv: Optional[list[str]] = None) -> Args:
    """The command line's flags (sys.argv by default), over those of the --recipe file if it names one."""
    argv = sys.argv[1:] if argv is None else argv
    args = tyro.cli(Args, args=argv)
    return args if args.recipe is None else tyro.cli(Args, args=recipe_words(args.recipe, RECIPE_TABLE, Args) + argv)


if __name__ == "__main__":
    main(parse_args())
