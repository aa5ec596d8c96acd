"""FQF: fully parameterized quantile function (Yang et al., 2019), thesis Algorithm 5.

A fraction proposal network ξ gives each state N + 1 fractions 0 = τ_0 < ... < τ_N = 1; the quantile
network ψ (IQN's: state embedding ⊙ cosine embedding of a level, thesis eq. 25) evaluates F⁻¹ at
their midpoints τ̂_i = (τ_i + τ_{i+1}) / 2, so the return distribution of (s, a) is
Σ_i (τ_{i+1} - τ_i) δ_{F⁻¹(τ̂_i | s, a)} (thesis eq. 26). ψ learns by the quantile Huber loss against
the target r + γ F⁻¹_target(τ̂ | s', a*) at the same τ̂ (detached); ξ, fed a detached state embedding
and trained by its own optimizer, follows the 1-Wasserstein gradient of the fractions (thesis eq. 28).
"""

import copy
import os
import random
import signal
import sys
import tempfile
import time
from collections import defaultdict, deque
from dataclasses import dataclass, field, fields
from itertools import islice
from typing import Literal, NamedTuple, Optional, Union

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
import tyro
from torch.utils.tensorboard import SummaryWriter

from envs import ActionRepeat  # importing envs registers the project's environments
from envs.recipes import recipe_words

EMBEDDING_DIM = 64  # the width of the state embedding, which both networks read


@dataclass
class Args:
    """The defaults are ours for the blow-out (95 % of the best schedule within two minutes of training,
    BENCHMARKS.md §4); where the thesis's Table 7.1 differs, a flag's help gives the table's value, and
    scripts/benchmarks/reproduce_thesis.py runs the table."""

    exp_name: str = os.path.basename(__file__)[: -len(".py")]
    """the name of this experiment"""
    seed: int = 1
    """seed of the experiment"""
    torch_deterministic: bool = True
    """if toggled, `torch.backends.cudnn.deterministic=True`"""
    cuda: bool = True
    """if toggled, cuda will be used when available"""
    torch_threads: int = 1
    """torch's threads on the CPU (0: torch's default, one per core); these networks are small, so one is about as fast alone and keeps its speed beside other runs, where more threads on shared cores spin and wait"""
    save_model: bool = False
    """whether to save the model (weights and args) to `runs/{run_name}`, evaluate it, and keep the best evaluated one as `best.pt`"""
    checkpoint_interval: int = 10_000
    """every this many steps, write `runs/{run_name}/checkpoint.pt` for --resume, replacing the last one (0: only when SIGINT or SIGTERM stops the run)"""
    checkpoint_buffer: bool = True
    """whether checkpoints hold the replay buffer (--no-checkpoint-buffer for huge buffers: a run resumed without it collects --learning-starts steps into an empty buffer before it trains again)"""
    resume: Optional[str] = None
    """continue the run of this checkpoint (`runs/{run_name}/checkpoint.pt`) in its run directory, with the flags it was started with"""
    recipe: Optional[str] = None
    """a TOML file of tuned flags (e.g. recipes/pump_start_up.toml); the flags given on the command line override it"""
    progress_interval: float = 10.0
    """every this many seconds, print the step, SPS, time left, ε, the last greedy evaluation and the FMU failures (0: never)"""
    eval_episodes: int = 10
    """the number of greedy episodes the evaluation of the saved model runs"""
    distribution_log_interval: int = 10_000
    """every this many steps, log the predicted return distribution at the start state as a histogram"""
    eval_interval: int = 10_000
    """every this many steps, log the mean return of --eval-episodes greedy episodes as `eval/greedy_return` (0: never)"""

    # Algorithm specific arguments
    env_id: str = "BlowOut-v0"
    """the id of the environment"""
    env_kwargs: dict[str, Union[bool, int, float, str]] = field(default_factory=dict)
    """keyword arguments of `gym.make`, e.g. `--env-kwargs w3 0.5` or, for `FMU-v0`, `--env-kwargs description my.toml`"""
    total_timesteps: int = 60_000
    """total timesteps of the experiments (Table 7.1: 305,000)"""
    learning_rate: float = 1e-3
    """the learning rate of the quantile network's Adam (Table 7.1: 0.02; README.md says why not)"""
    anneal_lr: bool = False
    """if toggled, the learning rate falls linearly to 0 over the run, so that the learnt distributions settle at the end instead of moving by a constant step"""
    num_envs: int = 1
    """the number of parallel environments feeding the replay buffer"""
    fraction_lr: float = 2.5e-5
    """the learning rate of the fraction proposal network's RMSprop (Table 7.1: 1e-8; README.md says why not)"""
    num_fractions: int = 32
    """the number N of fractions per state (not Table 7.1's 128: the FQF paper's 32, at a quarter of the cost)"""
    ent_coef: float = 0.0
    """the weight of the fractions' entropy bonus in the fraction loss (> 0 counters collapsing fractions)"""
    num_cosines: int = 64
    """the number n of cosines cos(π i τ) embedding a level τ (thesis eq. 25)"""
    kappa: float = 1.0
    """the threshold kappa of the quantile Huber loss (quadratic for |error| <= kappa, linear beyond)"""
    kappa_end: Optional[float] = None
    """kappa over the run's last --kappa-end-fraction (None: --kappa to the end). Inside kappa the loss is quadratic and pulls each quantile towards the middle: at the tails that lifts what early failures left, but backup after backup the distribution ends narrower than the return's (BENCHMARKS.md §5); a small kappa at the end lets it widen back"""
    kappa_end_fraction: float = 0.1
    """the share of the run, at its end, that trains with --kappa-end"""
    risk_measure: Literal["neutral", "cvar", "wang", "cpw", "pow"] = "neutral"
    """the distortion risk measure β of the actions (greedy and target), applied to the fractions they use"""
    risk_eta: Optional[float] = None
    """the parameter η of the risk measure (default: Dabney et al.'s CVaR 0.25, Wang -0.75, CPW 0.71, Pow -2)"""
    buffer_size: int = 122_880
    """the replay memory buffer size"""
    gamma: float = 0.99
    """the discount factor gamma (Table 7.1: 0.9995)"""
    target_network_frequency: int = 1_000
    """the timesteps it takes to update the target network (Table 7.1: 10,000)"""
    tau: float = 1.0
    """the soft update coefficient of the target network (1: copy the weights); not a fraction"""
    batch_size: int = 128
    """the batch size of sample from the replay memory (Table 7.1: 1024)"""
    start_e: float = 1.0
    """the starting epsilon for exploration (Table 7.1: 0.6)"""
    end_e: float = 0.0
    """the ending epsilon for exploration"""
    exploration_fraction: float = 0.3
    """the fraction of `total-timesteps` it takes from start-e to go end-e (Table 7.1: 0.5)"""
    learning_starts: int = 1_000
    """timestep to start learning (Table 7.1: 30,700)"""
    train_frequency: int = 4
    """the frequency of training (Table 7.1: 8)"""
    gradient_steps: int = 1
    """the number of gradient steps each training round"""
    action_repeat: int = 1
    """hold each action for this many environment steps (a decision interval that many times the env's step); the step counts of the other flags count decisions"""
    n_step: int = 1
    """the number of rewards in each target (n-step returns): r_t + γ r_t+1 + ... + γ^(n-1) r_t+n-1 + γ^n Z(s_t+n)"""
    demo_episodes: int = 0
    """pre-fill the replay buffer with this many episodes of the environment's expert (its `expert_policy()`), as in DQfD; they stay while the buffer holds them"""
    demo_margin: float = 0.0
    """DQfD's large-margin loss on the expert's transitions: each other action's expected return is pushed this far (in reward units) below the expert's (0: off)"""
    demo_margin_weight: float = 1.0
    """the margin loss's weight beside the distributional loss (DQfD's λ2 is 1)"""
    demo_margin_fade: Optional[float] = None
    """fade the margin loss's weight linearly to 0 over this fraction of --total-timesteps (e.g. 0.5): it leads the agent to the expert's commands early and lets go of them later; None: the weight stays"""
    demo_batch_share: Optional[float] = None
    """the share of every batch drawn from the demonstrations, e.g. 0.25 (DQfD keeps them in every batch); None: uniform over the whole buffer, where their share falls as the agent's own steps fill it"""
    n_step_stop_at_exploration: bool = False
    """if toggled, an n-step return stops before the first random (ε) action after its first step and bootstraps from the state there (Watkins's Q(λ)), so that it is the greedy policy's return, not the exploring one's"""
    n_step_stop_off_greedy: bool = False
    """if toggled, an n-step return stops before the first action after its first step that the evaluated greedy policy (the averaged agent under --policy-averaging) would not have taken there, a random action or a flip of the online agent's alike (Watkins's Q(λ) against the evaluated policy); one forward pass more a step"""
    demo_return_bound: float = 0.0
    """the weight of a loss that keeps the expected return of each expert transition at least the discounted return its episode went on to get (self-imitation learning's lower bound, Oh et al. 2018): what the expert showed a state to be worth, the agent's values cannot sink below; 0: off"""
    demo_n_step: Optional[int] = None
    """the demonstrations' returns stop after this many steps and bootstrap there (1: no target carries the expert's own later actions, whose return is not the greedy policy's); None: --n-step, as the agent's own"""
    demo_td_loss: bool = True
    """the demonstrations' transitions in the distributional loss; --no-demo-td-loss counts them zero in its mean over the batch, so that no expert return reaches a learnt distribution and the demonstrations act only through --demo-margin and --demo-return-bound"""
    max_grad_norm: float = 0.0
    """clip the norm of each update's gradient to this (0: no clipping)"""
    policy_averaging: float = 0.0
    """the greedy policy (evaluations during training, the saved models) acts with a moving average of the online network's weights, moved this far towards them after every update (e.g. 0.001: over about the last 1,000 updates; Polyak-Ruppert averaging, which steadies a policy whose greedy actions flip from one update to the next); 0: the online network itself"""
    act_with_averaged: bool = False
    """if toggled (with --policy-averaging), the averaged network takes the agent's greedy actions in training too, so that the replay buffer holds the evaluated policy's returns: the online network's actions flip between updates, and an n-step target carries such a flip's cost into the greedy action's distribution"""


DEFAULT_RISK_ETA = {"neutral": None, "cvar": 0.25, "wang": -0.75, "cpw": 0.71, "pow": -2.0}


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


def check_args(args: Args) -> None:
    """Stop before anything runs on flag values that cannot work, saying what to change."""
    errors = []
    if args.num_fractions < 2:
        errors.append(f"--num-fractions is {args.num_fractions}: at least 2 are needed for a fraction to move.")
    if args.num_cosines < 1:
        errors.append(f"--num-cosines is {args.num_cosines}: at least 1 cosine is needed.")
    if args.fraction_lr < 0:
        errors.append(f"--fraction-lr ({args.fraction_lr}) must not be negative (0 freezes the fractions).")
    if args.ent_coef < 0:
        errors.append(f"--ent-coef ({args.ent_coef}) must not be negative: it rewards spread-out fractions.")
    if args.kappa <= 0:
        errors.append(f"--kappa ({args.kappa}) must be positive (a small kappa approaches the plain quantile loss).")
    if args.kappa_end is not None and not args.kappa_end > 0:
        errors.append(f"--kappa-end ({args.kappa_end}) must be positive (None: --kappa to the end).")
    if not 0 < args.kappa_end_fraction <= 1:
        errors.append(f"--kappa-end-fraction ({args.kappa_end_fraction}) must lie in (0, 1].")
    if args.risk_measure == "cvar" and not 0 < args.risk_eta <= 1:
        errors.append(f"--risk-eta ({args.risk_eta}) of cvar is the fraction of worst returns: it must lie in (0, 1].")
    if args.risk_measure == "cpw" and args.risk_eta < 0.28:
        errors.append(f"--risk-eta ({args.risk_eta}) of cpw must be >= 0.28, below that the weighting is not monotone.")
    if not 0 < args.tau <= 1:
        errors.append(f"--tau ({args.tau}) must lie in (0, 1].")
    if args.batch_size > args.buffer_size:
        errors.append(
            f"--batch-size ({args.batch_size}) is larger than --buffer-size ({args.buffer_size}): "
            "lower the batch size or enlarge the buffer."
        )
    if args.learning_starts >= args.total_timesteps:
        errors.append(
            f"--learning-starts ({args.learning_starts}) must be below --total-timesteps "
            f"({args.total_timesteps}), or training never starts."
        )
    if not 0 < args.gamma <= 1:
        errors.append(f"--gamma ({args.gamma}) must lie in (0, 1].")
    if not args.learning_rate > 0:
        errors.append(f"--learning-rate ({args.learning_rate}) must be positive.")
    if not (0 <= args.start_e <= 1 and 0 <= args.end_e <= 1 and args.exploration_fraction >= 0):
        errors.append(
            f"--start-e ({args.start_e}) and --end-e ({args.end_e}) must lie in [0, 1], "
            f"--exploration-fraction ({args.exploration_fraction}) >= 0."
        )
    if args.eval_episodes < 1:
        errors.append(f"--eval-episodes ({args.eval_episodes}) must be >= 1.")
    if (
        min(
            args.num_envs,
            args.train_frequency,
            args.gradient_steps,
            args.target_network_frequency,
            args.distribution_log_interval,
        )
        < 1
    ):
        errors.append(
            "--num-envs, --train-frequency, --gradient-steps, --target-network-frequency "
            "and --distribution-log-interval must be >= 1."
        )
    if args.eval_interval < 0:
        errors.append(f"--eval-interval ({args.eval_interval}) must be >= 0 (0: no greedy evaluation during training).")
    if args.checkpoint_interval < 0 or args.progress_interval < 0:
        errors.append(
            f"--checkpoint-interval ({args.checkpoint_interval}) and --progress-interval ({args.progress_interval}) "
            "must be >= 0 (0: never)."
        )
    if min(args.action_repeat, args.n_step) < 1 or args.demo_episodes < 0:
        errors.append(
            f"--action-repeat ({args.action_repeat}) and --n-step ({args.n_step}) must be >= 1, "
            f"--demo-episodes ({args.demo_episodes}) >= 0."
        )
    if not args.demo_return_bound >= 0 or (args.demo_return_bound and not args.demo_episodes):
        errors.append(
            f"--demo-return-bound ({args.demo_return_bound}) must be >= 0, and needs --demo-episodes "
            f"({args.demo_episodes}) to put demonstrations in the buffer."
        )
    if args.demo_n_step is not None and not (1 <= args.demo_n_step and args.demo_episodes):
        errors.append(
            f"--demo-n-step ({args.demo_n_step}) must be >= 1 (None: --n-step), and needs --demo-episodes "
            f"({args.demo_episodes}) to put demonstrations in the buffer."
        )
    if args.demo_batch_share is not None and not (0 <= args.demo_batch_share <= 1 and args.demo_episodes):
        errors.append(
            f"--demo-batch-share ({args.demo_batch_share}) must lie in [0, 1], and needs --demo-episodes "
            f"({args.demo_episodes}) to put demonstrations in the buffer."
        )
    if args.max_grad_norm < 0:
        errors.append(f"--max-grad-norm ({args.max_grad_norm}) must be >= 0 (0: no clipping).")
    if not 0 <= args.policy_averaging <= 1:
        errors.append(f"--policy-averaging ({args.policy_averaging}) must be in [0, 1] (0: the online network acts).")
    if args.act_with_averaged and not args.policy_averaging:
        errors.append("--act-with-averaged needs --policy-averaging > 0: without it there is no averaged network.")
    if args.torch_threads < 0:
        errors.append(f"--torch-threads ({args.torch_threads}) must be >= 0 (0: torch's default).")
    if args.demo_margin < 0 or args.demo_margin_weight < 0:
        errors.append(f"--demo-margin ({args.demo_margin}) and --demo-margin-weight ({args.demo_margin_weight}) must be >= 0.")
    if args.demo_margin_fade is not None and not 0 < args.demo_margin_fade <= 1:
        errors.append(f"--demo-margin-fade ({args.demo_margin_fade}) must lie in (0, 1] (None: no fade).")
    if errors:
        raise SystemExit("error: " + "\n       ".join(errors))


def check_spaces(envs: gym.vector.VectorEnv, env_id: str) -> None:
    """The script needs a Discrete action space and flat Box observations."""
    if not isinstance(envs.single_action_space, gym.spaces.Discrete):
        raise SystemExit(
            f"error: {env_id} has action space {envs.single_action_space}; this script needs a Discrete one: pick another --env-id."
        )
    if not isinstance(envs.single_observation_space, gym.spaces.Box) or len(envs.single_observation_space.shape) != 1:
        raise SystemExit(
            f"error: {env_id} has observation space {envs.single_observation_space}; this script needs a 1-D Box."
        )


def make_env(env_id: str, env_kwargs: dict, action_repeat: int = 1):
    def thunk():
        env = gym.make(env_id, **env_kwargs)
        if action_repeat > 1:
            env = ActionRepeat(env, action_repeat)
        return gym.wrappers.RecordEpisodeStatistics(env)

    return thunk


def set_up_torch(args: Args) -> torch.device:
    """Seed every generator, set torch's threads, and pick the device."""
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.backends.cudnn.deterministic = args.torch_deterministic
    if args.torch_threads:
        torch.set_num_threads(args.torch_threads)
    # Adam's moments for weights that get no gradient (the outputs of actions not taken) decay into denormal
    # floats, on which a CPU computes many times slower: an update of the pump's 24 actions took 2 ms longer
    torch.set_flush_denormal(True)
    return torch.device("cuda" if torch.cuda.is_available() and args.cuda else "cpu")


def make_vector_env(args: Args) -> gym.vector.SyncVectorEnv:
    """--num-envs copies of the environment. Autoreset disabled: the observation a step returns is always the one that
    step produced (the last one of an episode included), and the training loop resets finished environments itself."""
    try:
        envs = gym.vector.SyncVectorEnv(
            [make_env(args.env_id, args.env_kwargs, args.action_repeat) for _ in range(args.num_envs)],
            autoreset_mode=gym.vector.AutoresetMode.DISABLED,
        )
    except (gym.error.Error, TypeError) as error:  # unknown id, or a keyword the environment does not take
        raise SystemExit(f"error: cannot make --env-id {args.env_id} with --env-kwargs {args.env_kwargs}: {error}")
    check_spaces(envs, args.env_id)
    return envs


class QuantileNetwork(nn.Module):
    """ψ: F⁻¹(τ | s, a) for every action, from the state embedding ⊙ the cosine embedding of τ."""

    def __init__(self, obs_dim: int, n_actions: int, num_cosines: int):
        super().__init__()
        self.state_embedding = nn.Sequential(nn.Linear(obs_dim, 64), nn.ReLU(), nn.Linear(64, EMBEDDING_DIM), nn.ReLU())
        self.tau_embedding = nn.Sequential(nn.Linear(num_cosines, EMBEDDING_DIM), nn.ReLU())
        self.head = nn.Sequential(nn.Linear(EMBEDDING_DIM, 64), nn.ReLU(), nn.Linear(64, n_actions))
        # cos(π i τ) for i = 1..n: the i = 0 term of eq. 25 is a constant, which the bias already is
        self.register_buffer("frequencies", torch.pi * torch.arange(1, num_cosines + 1), persistent=False)

    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """The state embedding [batch, EMBEDDING_DIM], which the fraction proposal network reads too."""
        return self.state_embedding(obs)

    def forward(self, embedding: torch.Tensor, taus: torch.Tensor) -> torch.Tensor:
        """Quantiles [batch, n_taus, n_actions] at the levels taus [batch, n_taus]."""
        cosines = torch.cos(taus[..., None] * self.frequencies)
        return self.head(embedding[:, None] * self.tau_embedding(cosines))


class FractionProposalNetwork(nn.Module):
    """ξ: the fractions 0 = τ_0 < τ_1 < ... < τ_N = 1 of a state, as cumulative sums of a softmax."""

    def __init__(self, num_fractions: int):
        super().__init__()
        self.logits = nn.Linear(EMBEDDING_DIM, num_fractions)
        # near-zero logits: training starts from uniform fractions, QR-DQN's
        nn.init.xavier_uniform_(self.logits.weight, gain=0.01)
        nn.init.zeros_(self.logits.bias)
        # every interval keeps at least 1% of its uniform width, so the fractions stay strictly
        # increasing in float32 however far the logits drift
        self.min_width = 0.01 / num_fractions

    def forward(self, embedding: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The fractions [batch, N + 1] and the entropy [batch] of the widths τ_{i+1} - τ_i."""
        n = self.logits.out_features
        widths = self.min_width + (1 - n * self.min_width) * torch.softmax(self.logits(embedding), dim=1)
        zeros, ones = torch.zeros_like(widths[:, :1]), torch.ones_like(widths[:, :1])
        taus = torch.cat([zeros, torch.cumsum(widths[:, :-1], dim=1), ones], dim=1)
        return taus, -(widths * widths.log()).sum(1)


def distorted_q(quantile_network: QuantileNetwork, embedding, taus, risk_measure: str, risk_eta) -> torch.Tensor:
    """Q_β(s, a) = Σ_i (τ_{i+1} - τ_i) F⁻¹(β(τ̂_i) | s, a) [batch, n_actions] on the fractions taus [batch, N + 1]:
    the midpoint rule for E[F⁻¹(β(τ))] (thesis eq. 23) on the proposed partition; neutral β gives Algorithm 5's Q."""
    tau_hats = (taus[:, :-1] + taus[:, 1:]) / 2
    quantiles = quantile_network(embedding, distort(tau_hats, risk_measure, risk_eta))
    return (taus.diff(dim=1)[:, :, None] * quantiles).sum(1)


class FQF(nn.Module):
    """The agent as --save-model stores it: ψ and ξ, acting on the distorted expected return."""

    def __init__(
        self, quantile_network: QuantileNetwork, fraction_network: FractionProposalNetwork, risk_measure: str, risk_eta
    ):
        super().__init__()
        self.quantile_network, self.fraction_network = quantile_network, fraction_network
        self.risk_measure, self.risk_eta = risk_measure, risk_eta

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """Distorted expected returns [batch, n_actions]; their argmax is the greedy action."""
        embedding = self.quantile_network.embed(obs)
        taus, _ = self.fraction_network(embedding)
        return distorted_q(self.quantile_network, embedding, taus, self.risk_measure, self.risk_eta)

    def return_distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The quantiles at τ̂ and their probabilities τ_{i+1} - τ_i, both [batch, n_actions, N] (thesis eq. 26)."""
        embedding = self.quantile_network.embed(obs)
        taus, _ = self.fraction_network(embedding)
        values = self.quantile_network(embedding, (taus[:, :-1] + taus[:, 1:]) / 2).transpose(1, 2)
        return values, taus.diff(dim=1)[:, None].expand_as(values)


def quantile_huber_loss(
    quantiles, tau_hats, target_quantiles, target_weights, kappa: float, weights: Optional[torch.Tensor] = None
) -> torch.Tensor:
    """Quantile Huber loss of quantiles [batch, N] at the levels tau_hats [batch, N] against the target
    distribution Σ_j w_j δ_{target_j}, target_quantiles and target_weights [batch, N']. With
    δ[b, i, j] = target_j - pred_i, ρ = |τ̂_i - 1{δ < 0}| L_κ(δ) / κ is summed over i, averaged over j
    with the weights w_j and over the batch, each transition weighted by weights [batch] where given (0: it
    counts zero in the mean). The w_j are the target's probabilities τ_{j+1} - τ_j: Yang et al.'s 1/N
    equals them only while the fractions are uniform."""
    n, n_target = quantiles.shape[1], target_quantiles.shape[1]
    # [batch, N, N'] views, no copies: huber_loss forms δ in the same pass
    pred = quantiles[:, :, None].expand(-1, -1, n_target)
    target = target_quantiles[:, None, :].expand(-1, n, -1)
    weight = torch.where(target < pred, 1 - tau_hats[:, :, None], tau_hats[:, :, None])
    per_target = (weight * F.huber_loss(pred, target, reduction="none", delta=kappa)).sum(1)
    per_transition = (per_target * target_weights).sum(1)
    if weights is not None:
        per_transition = per_transition * weights
    return per_transition.mean() / kappa


def fraction_loss(taus: torch.Tensor, quantiles_at_taus: torch.Tensor, quantiles: torch.Tensor) -> torch.Tensor:
    """A loss whose gradient with respect to the inner fractions τ_1..τ_{N-1} is the 1-Wasserstein gradient
    |F⁻¹(τ_i) - F⁻¹(τ̂_{i-1})| - |F⁻¹(τ_i) - F⁻¹(τ̂_i)|, averaged over the batch; taus [batch, N + 1],
    quantiles_at_taus [batch, N - 1] at τ_1..τ_{N-1} and quantiles [batch, N] at τ̂. Where F⁻¹ is monotone
    this is thesis eq. 28, 2 F⁻¹(τ_i) - F⁻¹(τ̂_i) - F⁻¹(τ̂_{i-1}); where a learnt F⁻¹ crosses, eq. 28 no longer
    is the derivative of W_1 and can push fractions the wrong way, which diverged an FQF on CartPole-v1."""
    w1_gradient = (quantiles_at_taus - quantiles[:, :-1]).abs() - (quantiles_at_taus - quantiles[:, 1:]).abs()
    return (w1_gradient.detach() * taus[:, 1:-1]).sum(1).mean()


class Batch(NamedTuple):
    obs: torch.Tensor
    actions: torch.Tensor
    next_obs: torch.Tensor
    rewards: torch.Tensor
    discounts: torch.Tensor
    demos: torch.Tensor  # 1 for the expert's transitions (--demo-episodes), else 0
    demo_returns: torch.Tensor  # the discounted return an expert transition's episode went on to get, else -inf


class ReplayBuffer:
    """n-step transitions in preallocated numpy arrays, overwriting the oldest; uniform sampling with replacement.

    Each stored transition is (s_t, a_t, s_t+k, sum_{i<k} γ^i r_t+i, γ^k), with k = n_step, or fewer where the episode
    ends first; the discount is 0 where it ended in a terminal state, so that the target is r + discount Z(s').
    With `stop_at_exploration`, k also ends before the first random action after s_t (Watkins's Q(λ)); a
    demonstration's k is at most `demo_n_step`.
    A step that ended with an FMU error is no transition: it is dropped, and the steps before it bootstrap from the
    last state the FMU computed. The demonstrations, stored first, stay for good: the ring overwrites only what follows.
    """

    def __init__(
        self,
        capacity: int,
        obs_dim: int,
        device: torch.device,
        num_envs: int,
        n_step: int,
        gamma: float,
        stop_at_exploration: bool = False,
        demo_n_step: Optional[int] = None,
    ):
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.actions = np.zeros(capacity, dtype=np.int64)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.rewards = np.zeros(capacity, dtype=np.float32)
        self.discounts = np.zeros(capacity, dtype=np.float32)
        self.demos = np.zeros(capacity, dtype=np.float32)
        self.demo_returns = np.full(capacity, -np.inf, dtype=np.float32)
        self.capacity, self.device, self.pos, self.size = capacity, device, 0, 0
        self.n_step, self.discount_powers = n_step, gamma ** np.arange(n_step + 1)  # γ^0 .. γ^n
        self.stop_at_exploration, self.demo_n_step = stop_at_exploration, demo_n_step
        self.demo_size = 0  # the demonstrations fill [0, demo_size), which the ring never overwrites
        self.pending = [deque() for _ in range(num_envs)]  # per env: the last < n_step (obs, action, reward, explored)

    def add(
        self, obs, actions, next_obs, rewards, terminations, truncations, fmu_errors, explored=None, demo: bool = False
    ) -> None:
        """Record one step of every environment (arrays with a leading env axis); `explored`: which actions were
        random (ε), None for none; `demo`: the expert's steps, one environment's (the first's queue) at a time."""
        for i, pending in zip(range(len(obs)), self.pending):
            if fmu_errors[i]:
                self._flush(pending, obs[i], False, demo)
                continue
            pending.append((obs[i], actions[i], rewards[i], explored is not None and bool(explored[i])))
            if terminations[i] or truncations[i]:
                self._flush(pending, next_obs[i], bool(terminations[i]), demo)
            elif len(pending) == self.n_step:
                self._store(pending, next_obs[i], False, demo)
                pending.popleft()

    def _flush(self, pending: deque, last_obs, terminated: bool, demo: bool) -> None:
        while pending:
            self._store(pending, last_obs, terminated, demo)
            pending.popleft()

    def _store(self, pending: deque, last_obs, terminated: bool, demo: bool) -> None:
        """The transition from the oldest pending step to `last_obs`, or to the state before the first random action
        after it, or (a demonstration) to the state `demo_n_step` steps on."""
        steps = len(pending)
        if self.stop_at_exploration:
            steps = next((k for k in range(1, len(pending)) if pending[k][3]), steps)
        if demo and self.demo_n_step is not None:
            steps = min(steps, self.demo_n_step)
        if steps < len(pending):
            last_obs, terminated = pending[steps][0], False
        self.obs[self.pos], self.actions[self.pos] = pending[0][0], pending[0][1]
        self.next_obs[self.pos] = last_obs
        self.rewards[self.pos] = sum(
            step[2] * discount for step, discount in zip(islice(pending, steps), self.discount_powers)
        )
        self.discounts[self.pos] = 0.0 if terminated else self.discount_powers[steps]
        self.demos[self.pos] = demo
        self.pos = self.pos + 1 if self.pos + 1 < self.capacity else self.demo_size
        self.size = min(self.size + 1, self.capacity)

    def set_demo_returns(self, first: int, rewards: list[float]) -> None:
        """The transitions first, first + 1, ... of one expert episode, which ended in a terminal state, get the
        discounted return from each of them to its end."""
        returns, total = np.zeros(len(rewards), dtype=np.float32), 0.0
        for t in reversed(range(len(rewards))):
            total = rewards[t] + self.discount_powers[1] * total
            returns[t] = total
        self.demo_returns[first : first + len(rewards)] = returns

    def keep_demonstrations(self) -> None:
        """What the buffer holds now (the demonstrations) stays for good."""
        if self.size >= self.capacity:
            raise SystemExit(
                f"error: the demonstrations ({self.size} transitions) fill the whole buffer: enlarge --buffer-size."
            )
        self.demo_size = self.size

    def sample(self, batch_size: int, demo_share: Optional[float] = None) -> Batch:
        """A batch drawn uniformly, or with a `demo_share` of it from the demonstrations and the rest from the
        agent's own transitions."""
        if demo_share is None or not 0 < self.demo_size < self.size:
            idx = np.random.randint(0, self.size, size=batch_size)
        else:
            n_demos = round(demo_share * batch_size)
            idx = np.concatenate(
                [
                    np.random.randint(0, self.demo_size, size=n_demos),
                    np.random.randint(self.demo_size, self.size, size=batch_size - n_demos),
                ]
            )
        arrays = (self.obs, self.actions, self.next_obs, self.rewards, self.discounts, self.demos, self.demo_returns)
        return Batch(*(torch.from_numpy(array[idx]).to(self.device) for array in arrays))

    def state_dict(self) -> dict:
        """The stored transitions, the write position and the steps still pending, for a checkpoint."""
        arrays = {name: getattr(self, name)[: self.size] for name in Batch._fields}
        return {
            **arrays,
            "pos": self.pos,
            "size": self.size,
            "demo_size": self.demo_size,
            "pending": [list(pending) for pending in self.pending],
        }

    def load_state_dict(self, state: dict) -> None:
        for name in Batch._fields:
            if name in state:  # checkpoints written before the demonstrations' returns: no bound
                getattr(self, name)[: state["size"]] = state[name]
        self.pos, self.size, self.demo_size = state["pos"], state["size"], state.get("demo_size", 0)
        # checkpoints written before the explored flag: every pending step taken as greedy
        self.pending = [deque(tuple(step) + (False,) * (4 - len(step)) for step in pending) for pending in state["pending"]]


def add_demonstrations(rb: ReplayBuffer, env: gym.Env, policy, episodes: int, seed: int) -> list[float]:
    """Run the expert `policy` for `episodes` episodes (seeds seed, seed + 1, ...), every step into the buffer; their returns."""
    episodic_returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        policy.reset()
        done, episodic_return, first, rewards = False, 0.0, rb.pos, []
        while not done:
            action = policy(obs)
            next_obs, reward, terminated, truncated, info = env.step(action)
            rewards.append(float(reward))
            rb.add(
                obs[None],
                np.array([action]),
                next_obs[None],
                np.array([reward]),
                [terminated],
                [truncated],
                ["fmu_error" in info],
                demo=True,
            )
            obs, episodic_return, done = next_obs, episodic_return + float(reward), terminated or truncated
        # an episode cut short (a time limit, an FMU error) bounds nothing, its continuation unknown; one that
        # overfills the buffer is refused by keep_demonstrations below
        if terminated and first + len(rewards) <= rb.capacity:
            rb.set_demo_returns(first, rewards)
        episodic_returns.append(episodic_return)
    rb.keep_demonstrations()
    return episodic_returns


def margin_loss(q_values: torch.Tensor, actions: torch.Tensor, demos: torch.Tensor, margin: float) -> torch.Tensor:
    """DQfD's large-margin loss (Hester et al., 2018), max_a [Q(s, a) + margin 1{a != a_E}] - Q(s, a_E), averaged over
    the batch with the agent's own transitions (demos 0) counting zero."""
    margins = torch.full_like(q_values, margin).scatter_(1, actions[:, None], 0.0)
    return (((q_values + margins).max(1).values - q_values.gather(1, actions[:, None])[:, 0]) * demos).mean()


def return_bound_loss(q_taken: torch.Tensor, demo_returns: torch.Tensor) -> torch.Tensor:
    """Self-imitation learning's lower bound (Oh et al., 2018), max(0, G - Q(s, a_E)) with G the discounted return the
    expert's episode went on to get from s, averaged over the batch; transitions without one (G = -inf) count zero."""
    return (demo_returns - q_taken).clamp(min=0).mean()


class StopSignal:
    """SIGINT (Ctrl-C) and SIGTERM (a scheduler's stop) ask the training loop to stop after the current step,
    so that the model and a checkpoint are saved; a second one stops at once."""

    def __init__(self):
        self.signum = None
        self.previous = {signum: signal.signal(signum, self.handle) for signum in (signal.SIGINT, signal.SIGTERM)}

    def handle(self, signum, frame) -> None:
        if self.signum is not None:
            os._exit(128 + signum)
        self.signum = signum
        print(
            f"{signal.Signals(signum).name}: saving the model and a checkpoint after this step (again: stop at once)",
            flush=True,
        )

    def restore(self) -> None:
        for signum, handler in self.previous.items():
            signal.signal(signum, handler)


def make_run_dir(args: Args, checkpoint: Optional[dict]) -> str:
    """The run's directory, runs/{env_id}__{exp_name}__{seed}__{time} (a resumed run goes on in its own), made and
    tried before anything slow: a directory that cannot be written stops the run at once, not at its first save."""
    if checkpoint is None:
        run_dir = f"runs/{args.env_id}__{args.exp_name}__{args.seed}__{int(time.time())}"
    else:
        run_dir = os.path.dirname(args.resume) or "."
    run_dir = os.path.abspath(run_dir)  # TensorBoard's writer thread writes there even if the working directory changes
    try:
        os.makedirs(run_dir, exist_ok=True)
        tempfile.TemporaryFile(dir=run_dir).close()
    except OSError as error:
        raise SystemExit(f"error: cannot write the run directory {run_dir}: {error}")
    return run_dir


def open_writer(run_dir: str, args: Args, checkpoint: Optional[dict]) -> SummaryWriter:
    """The run's TensorBoard writer, opened once the run is about to train: a run stopped by a bad input before
    leaves no writer behind. A resumed run hides whatever the interrupted one logged after its checkpoint."""
    writer = SummaryWriter(run_dir, purge_step=None if checkpoint is None else checkpoint["step"])
    if checkpoint is None:
        writer.add_text(
            "hyperparameters",
            "|param|value|\n|-|-|\n%s" % ("\n".join([f"|{key}|{value}|" for key, value in vars(args).items()])),
        )
    return writer


@dataclass
class Bookkeeping:
    """What the training loop keeps besides the networks, the buffer and the observations; a checkpoint holds it."""

    start_obs: torch.Tensor
    """the first observation: the start state whose return distribution is logged"""
    episode_starts: list
    """how each environment's episode began (its reset seed, or its generator's state) ..."""
    episode_actions: list
    """... and its actions since: what a resumed run replays"""
    reward_term_sums: defaultdict
    """each reward term, summed over each environment's episode so far"""
    fmu_failures: int = 0
    best_greedy_return: float = -np.inf
    """the best greedy evaluation so far, best.pt's"""
    last_evaluation: Optional[tuple] = None
    """(greedy return, step) of the latest evaluation"""

    @classmethod
    def start(cls, obs: np.ndarray, seed: int, device: torch.device) -> "Bookkeeping":
        """Before the first step: the environments were reset with seeds seed, seed + 1, ..."""
        num_envs = len(obs)
        return cls(
            start_obs=torch.tensor(obs[:1], dtype=torch.float32, device=device),
            episode_starts=[{"seed": seed + i} for i in range(num_envs)],
            episode_actions=[[] for _ in range(num_envs)],
            reward_term_sums=defaultdict(lambda: np.zeros(num_envs)),
        )


def save_checkpoint(
    path: str, args: Args, step: int, obs: np.ndarray, book: Bookkeeping, trained: dict, rb: ReplayBuffer, envs
) -> None:
    """Everything the run needs to go on from `step` exactly as if it had not stopped. Written to a temporary file,
    then renamed: a run killed while writing leaves the last checkpoint whole."""
    rng = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else [],
        "action_space": envs.action_space.np_random.bit_generator.state,
    }
    state = {
        "script": os.path.basename(__file__),
        "args": dict(vars(args)),
        "step": step,
        "rng": rng,
        **{name: part.state_dict() for name, part in trained.items()},
        "replay_buffer": rb.state_dict() if args.checkpoint_buffer else None,
        "obs": obs,
        **vars(book),
        "reward_term_sums": dict(book.reward_term_sums),  # a defaultdict's factory does not pickle
    }
    torch.save(state, path + ".tmp")
    os.replace(path + ".tmp", path)


def load_checkpoint(path: str) -> dict:
    """The checkpoint --resume names, with a clear error for a missing file or another script's."""
    if not os.path.isfile(path):
        raise SystemExit(f"error: --resume {path}: no such file (a run writes runs/<run>/checkpoint.pt).")
    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    script = os.path.basename(__file__)
    if not isinstance(checkpoint, dict) or checkpoint.get("script") != script:
        raise SystemExit(f"error: --resume {path} is not a checkpoint of {script}.")
    return checkpoint


def replay_episodes(envs: gym.vector.SyncVectorEnv, episode_starts: list, episode_actions: list, obs: np.ndarray) -> None:
    """Bring every environment back to where the checkpoint left it: begin its episode as it began (the same seed,
    or the same state of its random generator) and take the same actions; the observation must come out the same."""
    for i, env in enumerate(envs.envs):
        if "seed" in episode_starts[i]:
            env_obs, _ = env.reset(seed=episode_starts[i]["seed"])
        else:
            env.unwrapped.np_random.bit_generator.state = episode_starts[i]["generator"]
            env_obs, _ = env.reset(options={})
        for action in episode_actions[i]:
            env_obs, *_ = env.step(action)
        if not np.array_equal(env_obs, obs[i]):
            raise SystemExit(
                f"error: environment {i} did not return to the checkpoint's state: --resume needs an environment "
                "whose episodes depend only on its seed and actions."
            )


def resume_run(checkpoint: dict, trained: dict, rb: ReplayBuffer, envs) -> tuple[int, np.ndarray, Bookkeeping]:
    """Networks, optimizers, buffer (where the checkpoint holds it), bookkeeping and every random generator as the
    checkpoint left them, the environments brought back to its state; its step and observations."""
    for name, part in trained.items():
        part.load_state_dict(checkpoint[name])
    if checkpoint["replay_buffer"] is not None:
        rb.load_state_dict(checkpoint["replay_buffer"])
    book = Bookkeeping(**{entry.name: checkpoint[entry.name] for entry in fields(Bookkeeping)})
    book.reward_term_sums = defaultdict(lambda: np.zeros(envs.num_envs), book.reward_term_sums)
    replay_episodes(envs, book.episode_starts, book.episode_actions, checkpoint["obs"])
    random.setstate(checkpoint["rng"]["python"])
    np.random.set_state(checkpoint["rng"]["numpy"])
    torch.set_rng_state(checkpoint["rng"]["torch"])
    if torch.cuda.is_available():
        torch.cuda.set_rng_state_all(checkpoint["rng"]["cuda"])
    envs.action_space.np_random.bit_generator.state = checkpoint["rng"]["action_space"]
    return checkpoint["step"], checkpoint["obs"], book


def duration(seconds: float) -> str:
    """1h02m, 3m05s or 45s."""
    minutes, seconds = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{seconds:02d}s" if minutes else f"{seconds}s"


def polyak_update(online: nn.Module, averaged: nn.Module, weight: float) -> None:
    """Move each of `averaged`'s weights `weight` of the way towards `online`'s (1: a copy): the target network's
    update, and the moving average --policy-averaging acts with."""
    with torch.no_grad():
        for param, averaged_param in zip(online.parameters(), averaged.parameters()):
            averaged_param.lerp_(param, weight)


def linear_schedule(start_e: float, end_e: float, duration: float, t: int) -> float:
    """ε moves linearly from start_e to end_e over `duration` steps, then stays at end_e."""
    return end_e if t >= duration else start_e + (end_e - start_e) * t / duration


def huber_threshold(args: Args, step: int) -> float:
    """The quantile Huber loss's kappa at this step: --kappa, then --kappa-end over the run's last --kappa-end-fraction."""
    if args.kappa_end is not None and step >= (1 - args.kappa_end_fraction) * args.total_timesteps:
        return args.kappa_end
    return args.kappa


def n_multiples(start: int, length: int, interval: int) -> int:
    """How many multiples of `interval` lie in [start, start + length): one iteration of `length` envs."""
    return (start + length - 1) // interval - (start - 1) // interval


def load_model(path: str, device: str = "cpu") -> tuple[FQF, dict]:
    """Rebuild the quantile and fraction networks saved by --save-model from the file alone, in eval mode."""
    saved = torch.load(path, map_location=device)
    args = saved["args"]
    quantile_network = QuantileNetwork(saved["obs_dim"], saved["n_actions"], args["num_cosines"])
    quantile_network.load_state_dict(saved["model_state_dict"])
    fraction_network = FractionProposalNetwork(args["num_fractions"])
    fraction_network.load_state_dict(saved["fraction_state_dict"])
    model = FQF(quantile_network, fraction_network, args["risk_measure"], args["risk_eta"]).to(device)
    return model.eval(), saved


def greedy_returns(model, env: gym.Env, episodes: int, seed: int, device: str = "cpu") -> tuple[list[float], list[bool]]:
    """Returns of `episodes` greedy (ε = 0) episodes of `model` on `env`, reset with seeds seed, seed + 1, ..., and
    whether each succeeded, where the environment says so (`info["is_success"]` at the end, as in SB3; else [])."""
    episodic_returns, successes = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, episodic_return = False, 0.0
        while not done:
            with torch.no_grad():
                action = model.q_values(torch.as_tensor(obs, dtype=torch.float32, device=device)[None]).argmax(1).item()
            obs, reward, terminated, truncated, info = env.step(action)
            episodic_return += float(reward)
            done = terminated or truncated
        episodic_returns.append(episodic_return)
        if "is_success" in info:
            successes.append(bool(info["is_success"]))
    return episodic_returns, successes


def evaluate(model_path: str, eval_episodes: int, seed: int, device: str = "cpu") -> list[float]:
    """Returns of `eval_episodes` greedy episodes of the saved model, on the environment it was trained on."""
    model, saved = load_model(model_path, device)
    env = make_env(saved["args"]["env_id"], saved["args"]["env_kwargs"], saved["args"].get("action_repeat", 1))()
    episodic_returns, _ = greedy_returns(model, env, eval_episodes, seed, device)
    env.close()
    return episodic_returns


def evaluate_final_model(model_path: str, args: Args, writer, book: Bookkeeping, save_model, device) -> None:
    """Greedy episodes of the model a run ends with, logged; it becomes best.pt where it beats every evaluation before."""
    episodic_returns = evaluate(model_path, args.eval_episodes, args.seed, device=str(device))
    for idx, episodic_return in enumerate(episodic_returns):
        writer.add_scalar("eval/episodic_return", episodic_return, idx)
    best_path = os.path.join(os.path.dirname(model_path), "best.pt")
    if np.mean(episodic_returns) > book.best_greedy_return:  # evaluated on the same seeds: the final model is the best
        book.best_greedy_return = float(np.mean(episodic_returns))
        save_model(best_path)
    print(f"the best greedy evaluation ({book.best_greedy_return:.2f}) saved to {best_path}")
    print(
        f"model saved to {model_path}, greedy return {np.mean(episodic_returns):.2f} over {args.eval_episodes} "
        f"episodes; evaluate it with: python scripts/evaluate_policy.py --model {model_path}"
    )


def main(args: Args) -> None:
    checkpoint = load_checkpoint(args.resume) if args.resume else None
    if checkpoint is not None:
        args = Args(**{**checkpoint["args"], "resume": args.resume})
    if args.risk_eta is None:
        args.risk_eta = DEFAULT_RISK_ETA[args.risk_measure]
    check_args(args)
    device = set_up_torch(args)
    envs = make_vector_env(args)
    obs_dim, n_actions = envs.single_observation_space.shape[0], int(envs.single_action_space.n)

    expert_policy = getattr(envs.envs[0].unwrapped, "expert_policy", None)
    if args.demo_episodes and expert_policy is None:
        raise SystemExit(f"error: --demo-episodes needs an environment with an expert policy; {args.env_id} has none.")

    run_dir = make_run_dir(args, checkpoint)

    q_network = QuantileNetwork(obs_dim, n_actions, args.num_cosines).to(device)
    fraction_network = FractionProposalNetwork(args.num_fractions).to(device)
    agent = FQF(q_network, fraction_network, args.risk_measure, args.risk_eta)
    # fused: one kernel for all parameters, a third of an update's time on small networks
    optimizer = torch.optim.Adam(q_network.parameters(), lr=args.learning_rate, eps=0.01 / args.batch_size, fused=True)
    # the FQF paper's optimizer for ξ: RMSprop, whose steps are about lr whatever the gradient's scale
    fraction_optimizer = torch.optim.RMSprop(fraction_network.parameters(), lr=args.fraction_lr, alpha=0.95, eps=1e-5)
    target_network = copy.deepcopy(q_network)
    trained = {
        "q_network": q_network,
        "target_network": target_network,
        "optimizer": optimizer,
        "fraction_network": fraction_network,
        "fraction_optimizer": fraction_optimizer,
    }  # what a checkpoint holds
    greedy_agent = agent  # ψ and ξ both
    if args.policy_averaging > 0:
        greedy_agent = trained["averaged_agent"] = copy.deepcopy(agent)
    acting_agent = greedy_agent if args.act_with_averaged else agent
    # where the acting agent is the evaluated one, its values of a step tell --n-step-stop-off-greedy its choice too
    acting_values_are_greedy = acting_agent is greedy_agent
    rb = ReplayBuffer(
        args.buffer_size,
        obs_dim,
        device,
        args.num_envs,
        args.n_step,
        args.gamma,
        args.n_step_stop_at_exploration or args.n_step_stop_off_greedy,
        args.demo_n_step,
    )
    eval_env = make_env(args.env_id, args.env_kwargs, args.action_repeat)()
    buffer_restored = checkpoint is not None and checkpoint["replay_buffer"] is not None
    if args.demo_episodes and not buffer_restored:
        demo_returns = add_demonstrations(rb, eval_env, expert_policy(), args.demo_episodes, seed=args.seed + 1_000_000)
        print(
            f"{args.demo_episodes} expert episodes in the replay buffer ({rb.size} transitions), mean return {np.mean(demo_returns):.2f}"
        )
    batch_idx = torch.arange(args.batch_size, device=device)

    if checkpoint is None:
        obs, _ = envs.reset(seed=args.seed)
        envs.action_space.seed(args.seed)
        start_step, book = 0, Bookkeeping.start(obs, args.seed, device)
    else:
        start_step, obs, book = resume_run(checkpoint, trained, rb, envs)
        print(f"resuming {run_dir} at step {start_step}/{args.total_timesteps}, with the flags it was started with")
    writer = open_writer(run_dir, args, checkpoint)
    # a run resumed without its buffer refills it before it trains again
    learning_starts = args.learning_starts if checkpoint is None or buffer_restored else start_step + args.learning_starts
    model_path, checkpoint_path = f"{run_dir}/{args.exp_name}.pt", f"{run_dir}/checkpoint.pt"

    def save_model(path: str) -> None:
        """Weights and flags, all that `load_model` needs."""
        torch.save(
            {
                "args": dict(vars(args)),
                "obs_dim": obs_dim,
                "n_actions": n_actions,
                "model_state_dict": greedy_agent.quantile_network.state_dict(),
                "fraction_state_dict": greedy_agent.fraction_network.state_dict(),
            },
            path,
        )

    no_fmu_errors = np.zeros(args.num_envs, dtype=bool)
    stop, steps_done = StopSignal(), start_step
    start_time = last_episode_line = time.time()
    next_progress_line = start_time + args.progress_interval
    # global_step counts transitions; each iteration adds one per environment
    for global_step in range(start_step, args.total_timesteps, args.num_envs):
        # ALGO LOGIC: ε-greedy on the distorted expected returns, a coin per environment;
        # the untrained network has nothing to exploit, so actions are uniformly random until learning starts
        epsilon = linear_schedule(args.start_e, args.end_e, args.exploration_fraction * args.total_timesteps, global_step)
        epsilon = 1.0 if global_step < learning_starts else epsilon
        actions = envs.action_space.sample()
        explore = np.random.random(args.num_envs) < epsilon
        obs_tensor = torch.as_tensor(obs, dtype=torch.float32, device=device)
        if not explore.all():
            with torch.no_grad():
                q_values = acting_agent.q_values(obs_tensor)
            actions = np.where(explore, actions, q_values.argmax(1).cpu().numpy())
        off_greedy = explore
        if args.n_step_stop_off_greedy:  # the actions the n-step returns stop before
            if explore.all() or not acting_values_are_greedy:
                with torch.no_grad():
                    q_values = greedy_agent.q_values(obs_tensor)
            off_greedy = actions != q_values.argmax(1).cpu().numpy()

        next_obs, rewards, terminations, truncations, infos = envs.step(actions)
        for i, action in enumerate(actions.tolist()):
            book.episode_actions[i].append(action)
        # Bootstrapping stops only at a true terminal state, not at a time-limit truncation.
        fmu_errors = infos.get("_fmu_error", no_fmu_errors)
        rb.add(obs, actions, next_obs, rewards, terminations, truncations, fmu_errors, off_greedy)

        for name, values in infos.get("reward_terms", {}).items():
            if not name.startswith("_"):  # "_name" masks the envs that reported the term
                book.reward_term_sums[name] += np.where(infos["reward_terms"]["_" + name], values, 0.0)
        if "fmu_error" in infos:
            for message in infos["fmu_error"][infos["_fmu_error"]]:
                book.fmu_failures += 1
                print(f"global_step={global_step}, FMU error: {message}")
            writer.add_scalar("charts/fmu_failures", book.fmu_failures, global_step)
        dones = terminations | truncations
        if dones.any():
            for i in np.flatnonzero(dones):
                if time.time() - last_episode_line >= 1.0:  # short episodes would flood the terminal
                    print(f"global_step={global_step}, episodic_return={infos['episode']['r'][i]}")
                    last_episode_line = time.time()
                writer.add_scalar("charts/episodic_return", infos["episode"]["r"][i], global_step)
                writer.add_scalar("charts/episodic_length", infos["episode"]["l"][i], global_step)
                for name, sums in book.reward_term_sums.items():
                    writer.add_scalar(f"reward_terms/{name}", sums[i], global_step)
                    sums[i] = 0.0
                book.episode_starts[i] = {"generator": envs.envs[i].unwrapped.np_random.bit_generator.state}
                book.episode_actions[i] = []
            next_obs, _ = envs.reset(options={"reset_mask": dones})
        obs = next_obs

        # ALGO LOGIC: training
        if global_step > learning_starts:
            if args.anneal_lr:
                remaining = 1.0 - global_step / args.total_timesteps
                optimizer.param_groups[0]["lr"] = args.learning_rate * remaining
                fraction_optimizer.param_groups[0]["lr"] = args.fraction_lr * remaining
            # with several envs an iteration spans several steps, so it may owe more than one update
            n_updates = n_multiples(global_step, args.num_envs, args.train_frequency)
            for _ in range(n_updates * args.gradient_steps):
                data = rb.sample(args.batch_size, args.demo_batch_share)
                embedding = q_network.embed(data.obs)
                # ξ reads a detached embedding: the fraction loss must not move ψ
                taus, entropy = fraction_network(embedding.detach())
                tau_hats = ((taus[:, :-1] + taus[:, 1:]) / 2).detach()
                all_quantiles = q_network(embedding, tau_hats)
                quantiles = all_quantiles[batch_idx, :, data.actions]
                with torch.no_grad():
                    # a* maximises the target network's distorted Q on the fractions ξ proposes for s'
                    next_taus, _ = fraction_network(q_network.embed(data.next_obs))
                    next_embedding = target_network.embed(data.next_obs)
                    next_q = distorted_q(target_network, next_embedding, next_taus, args.risk_measure, args.risk_eta)
                    # the target distribution on the same τ̂ as the prediction, with their probabilities
                    next_quantiles = target_network(next_embedding, tau_hats)[batch_idx, :, next_q.argmax(1)]
                    target_quantiles = data.rewards[:, None] + data.discounts[:, None] * next_quantiles
                    quantiles_at_taus = q_network(embedding, taus[:, 1:-1])[batch_idx, :, data.actions]
                widths = taus.diff(dim=1).detach()  # the probabilities of the levels τ̂
                demo_weights = None if args.demo_td_loss else 1 - data.demos
                td_loss = quantile_huber_loss(
                    quantiles, tau_hats, target_quantiles, widths, huber_threshold(args, global_step), demo_weights
                )
                loss = td_loss
                if args.demo_margin > 0:  # on the expected return, the fraction-weighted quantiles
                    q_values = (widths[:, :, None] * all_quantiles).sum(1)
                    demo_loss = margin_loss(q_values, data.actions, data.demos, args.demo_margin)
                    margin_weight = args.demo_margin_weight
                    if args.demo_margin_fade is not None:
                        fade_steps = args.demo_margin_fade * args.total_timesteps
                        margin_weight = linear_schedule(margin_weight, 0.0, fade_steps, global_step)
                    loss = loss + margin_weight * demo_loss
                if args.demo_return_bound > 0:
                    bound_loss = return_bound_loss((widths * quantiles).sum(1), data.demo_returns)
                    loss = loss + args.demo_return_bound * bound_loss
                fraction_objective = fraction_loss(taus, quantiles_at_taus, quantiles) - args.ent_coef * entropy.mean()

                optimizer.zero_grad()
                loss.backward()
                if args.max_grad_norm > 0:
                    nn.utils.clip_grad_norm_(q_network.parameters(), args.max_grad_norm)
                optimizer.step()
                fraction_optimizer.zero_grad()
                fraction_objective.backward()
                fraction_optimizer.step()
                if args.policy_averaging > 0:
                    polyak_update(agent, greedy_agent, args.policy_averaging)

            if n_updates and n_multiples(global_step, args.num_envs, 100):
                writer.add_scalar("losses/loss", loss.item(), global_step)
                writer.add_scalar("losses/q_values", quantiles.detach().mean().item(), global_step)
                writer.add_scalar("losses/td_loss", td_loss.item(), global_step)
                if args.demo_margin > 0:
                    writer.add_scalar("losses/margin_loss", demo_loss.item(), global_step)
                if args.demo_return_bound > 0:
                    writer.add_scalar("losses/return_bound_loss", bound_loss.item(), global_step)
                writer.add_scalar("charts/demo_share", data.demos.mean().item(), global_step)
                with torch.no_grad():  # expected returns: the TD error, and how far the online network ran from the target
                    q_taken = (widths * quantiles).sum(1)
                    td_error = (widths * target_quantiles).sum(1) - q_taken
                    target_taken = target_network(target_network.embed(data.obs), tau_hats)[batch_idx, :, data.actions]
                    target_gap = ((widths * target_taken).sum(1) - q_taken).abs().mean()
                writer.add_scalar("losses/td_error", td_error.abs().mean().item(), global_step)
                writer.add_scalar("losses/target_gap", target_gap.item(), global_step)
                writer.add_scalar("losses/fraction_loss", fraction_objective.item(), global_step)
                # log N for uniform fractions, towards 0 as they collapse onto one interval
                writer.add_scalar("losses/fraction_entropy", entropy.mean().item(), global_step)
                writer.add_scalar("charts/fraction_max_width", taus.diff(dim=1).max(1).values.mean().item(), global_step)

            if n_multiples(global_step, args.num_envs, args.target_network_frequency):
                polyak_update(q_network, target_network, args.tau)

        if n_multiples(global_step, args.num_envs, 100):
            writer.add_scalar("charts/SPS", int((global_step + args.num_envs) / (time.time() - start_time)), global_step)
            writer.add_scalar("charts/epsilon", epsilon, global_step)
        if args.eval_interval and n_multiples(global_step, args.num_envs, args.eval_interval):
            # on an environment of its own, so that the training episodes run on undisturbed
            returns, successes = greedy_returns(greedy_agent, eval_env, args.eval_episodes, args.seed, str(device))
            writer.add_scalar("eval/greedy_return", np.mean(returns), global_step)
            if successes:
                writer.add_scalar("eval/success_rate", np.mean(successes), global_step)
            print(f"global_step={global_step}, greedy_return={np.mean(returns)}", flush=True)
            book.last_evaluation = (float(np.mean(returns)), global_step)
            if args.save_model and np.mean(returns) > book.best_greedy_return:  # greedy returns dip mid-run: keep the best
                book.best_greedy_return = float(np.mean(returns))
                save_model(f"{run_dir}/best.pt")
        if n_multiples(global_step, args.num_envs, args.distribution_log_interval):
            # 1000 equally likely returns: the staircase quantile function of eq. 26 at 1000 midpoint levels
            with torch.no_grad():
                values, weights = agent.return_distribution(book.start_obs)
                start_q = agent.q_values(book.start_obs)[0]
                greedy = start_q.argmax().item()
            for action, value in enumerate(start_q.tolist()):  # which action the start favours, by how much
                writer.add_scalar(f"start_q/{action}", value, global_step)
            steps = torch.searchsorted(weights[0, greedy].cumsum(0), midpoints(1000, device)).clamp(max=args.num_fractions - 1)
            writer.add_histogram("distributions/start_state_return", values[0, greedy][steps], global_step)

        steps_done = global_step + args.num_envs
        if args.progress_interval and time.time() >= next_progress_line:
            sps = (steps_done - start_step) / (time.time() - start_time)
            evaluation = "none yet" if book.last_evaluation is None else "%.2f at step %d" % book.last_evaluation
            print(
                f"step {steps_done}/{args.total_timesteps}, {sps:.0f} SPS, {duration((args.total_timesteps - steps_done) / sps)} "
                f"left, epsilon {epsilon:.3f}, greedy return {evaluation}, {book.fmu_failures} FMU failures",
                flush=True,
            )
            next_progress_line = time.time() + args.progress_interval
        if stop.signum is not None or (
            args.checkpoint_interval and n_multiples(global_step + 1, args.num_envs, args.checkpoint_interval)
        ):
            save_checkpoint(checkpoint_path, args, steps_done, obs, book, trained, rb, envs)
        if stop.signum is not None:
            break
    stop.restore()

    envs.close()
    eval_env.close()
    if stop.signum is not None:
        save_model(model_path)
        writer.close()
        print(
            f"stopped by {signal.Signals(stop.signum).name} at step {steps_done}: model saved to {model_path}, checkpoint "
            f"to {checkpoint_path}; resume with: python {os.path.relpath(__file__)} --resume {checkpoint_path}",
            flush=True,
        )
        sys.exit(128 + stop.signum)
    if args.save_model:
        save_model(model_path)
        evaluate_final_model(model_path, args, writer, book, save_model, device)

    writer.close()


def parse_args(argv: Optional[list[str]] = None) -> Args:
    """The command line's flags (sys.argv by default), over those of the --recipe file if it names one."""
    argv = sys.argv[1:] if argv is None else argv
    args = tyro.cli(Args, args=argv)
    if args.recipe is None:
        return args
    return tyro.cli(Args, args=recipe_words(args.recipe, os.path.basename(__file__)[: -len(".py")], Args) + argv)


if __name__ == "__main__":
    main(parse_args())
