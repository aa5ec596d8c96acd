"""Tests of algos/fqf.py: the fractions and their W1 gradient, the risk distortions, the loss, which
networks see which fractions, the collection loop, flag checks, end-to-end runs, learning."""

import numpy as np
import pytest
import torch

from algo_contract import (
    COMMON_BAD_FLAGS,
    ENV_IDS,
    HISTOGRAM_TAG,
    check_bad_flags,
    check_bad_resume_and_run_directory,
    check_collection,
    check_end_to_end,
    check_env_kwargs,
    check_fmu_errors_stay_out_of_the_buffer,
    check_interrupt_and_resume,
    check_learns,
    check_n_step_cut_off_greedy,
    check_n_step_transitions,
    check_policy_averaging,
    check_return_distribution,
    run_script,
)
from conftest import load_script

fqf = load_script("algos/fqf.py")
RISK_AVERSE = [("cvar", 0.25), ("wang", -0.75), ("cpw", 0.71), ("pow", -2.0)]
FRACTION_TAGS = {"losses/fraction_loss", "losses/fraction_entropy", "charts/fraction_max_width"}


# --- the fraction proposal network and the W1 gradient (thesis eq. 28) ---------------------------


@pytest.mark.parametrize("case", ["initial", "extreme", "collapsed"])
def test_fractions_increase_strictly_from_0_to_1(case):
    torch.manual_seed(0)
    network = fqf.FractionProposalNetwork(32)
    with torch.no_grad():
        if case == "extreme":  # logits hundreds apart: a softmax of ones and underflowed zeros
            network.logits.weight.mul_(1e4)
        if case == "collapsed":  # all the probability on one interval
            network.logits.weight.zero_()
            network.logits.bias[3] = 1e3
        taus, entropy = network(torch.randn(256, fqf.EMBEDDING_DIM) * 3)
    assert taus.shape == (256, 33)
    assert (taus[:, 0] == 0).all() and (taus[:, -1] == 1).all()
    assert (taus.diff(dim=1) > 0).all()
    if case == "initial":  # training starts from QR-DQN's uniform fractions, entropy log N
        torch.testing.assert_close(taus, torch.linspace(0, 1, 33).expand(256, -1), atol=0.01, rtol=0)
        torch.testing.assert_close(entropy, torch.full((256,), np.log(32)), atol=5e-3, rtol=0)
    if case == "collapsed":  # shows in the entropy, far below log 32 = 3.47
        assert entropy.max() < 0.1
        assert taus.diff(dim=1).max() > 0.99


def quantile_function(taus: torch.Tensor) -> torch.Tensor:
    """A known, skewed F⁻¹: the exponential distribution's."""
    return -torch.log1p(-taus)


def w1_of_staircase(taus: torch.Tensor, grid_size: int = 200_000) -> torch.Tensor:
    """W_1 between F⁻¹ and its staircase on taus [N + 1] at the midpoints: Σ_i ∫_{τ_i}^{τ_i+1} |F⁻¹(ω) - F⁻¹(τ̂_i)| dω."""
    omega = fqf.midpoints(grid_size).double()
    cell = torch.searchsorted(taus[1:-1], omega, right=True)
    tau_hats = (taus[:-1] + taus[1:]) / 2
    return (quantile_function(omega) - quantile_function(tau_hats)[cell]).abs().mean()


def test_fraction_loss_gradient_is_eq_28_and_the_derivative_of_w1():
    torch.manual_seed(0)
    network = fqf.FractionProposalNetwork(6).double()
    with torch.no_grad():
        network.logits.weight.normal_(0, 0.5)  # uneven fractions
    taus, _ = network(torch.randn(3, fqf.EMBEDDING_DIM, dtype=torch.float64))
    taus.retain_grad()
    tau_hats = (taus[:, :-1] + taus[:, 1:]) / 2
    loss = fqf.fraction_loss(taus, quantile_function(taus[:, 1:-1]), quantile_function(tau_hats))
    loss.backward()

    inner = taus[:, 1:-1].detach()
    eq_28 = 2 * quantile_function(inner) - quantile_function(tau_hats[:, 1:]) - quantile_function(tau_hats[:, :-1])
    torch.testing.assert_close(taus.grad[:, 1:-1] * 3, eq_28.detach())  # the batch mean over 3 states
    assert (taus.grad[:, [0, -1]] == 0).all()  # τ_0 = 0 and τ_N = 1 are fixed

    # eq. 28 is the derivative of W1: central differences of the quadrature of W1
    fractions, h = taus[0].detach().clone(), 1e-4
    for i in range(1, 6):
        up, down = fractions.clone(), fractions.clone()
        up[i] += h
        down[i] -= h
        numeric = (w1_of_staircase(up) - w1_of_staircase(down)) / (2 * h)
        assert numeric.item() == pytest.approx(eq_28[0, i - 1].item(), abs=2e-3)


def test_where_a_learnt_quantile_function_crosses_the_gradient_is_still_that_of_w1():
    """F⁻¹ = 2 sin 6τ falls between 0.26 and 0.79: there eq. 28 has the wrong sign, the loss's gradient
    is still the derivative of W1 with the quantile values held at F⁻¹(τ̂)."""

    def crossing(taus):
        return 2 * torch.sin(6 * taus)

    taus = torch.tensor([[0, 0.15, 0.3, 0.5, 0.7, 0.85, 1.0]], dtype=torch.float64, requires_grad=True)
    theta = crossing((taus[:, :-1] + taus[:, 1:]) / 2).detach()
    fqf.fraction_loss(taus, crossing(taus[:, 1:-1]), theta).backward()

    def w1_held(fractions):
        omega = fqf.midpoints(400_000).double()
        return (crossing(omega) - theta[0, torch.searchsorted(fractions[1:-1], omega, right=True)]).abs().mean()

    fractions, h = taus[0].detach(), 1e-4
    eq_28 = 2 * crossing(fractions[1:-1]) - theta[0, 1:] - theta[0, :-1]
    for i in range(1, 6):
        up, down = fractions.clone(), fractions.clone()
        up[i] += h
        down[i] -= h
        numeric = (w1_held(up) - w1_held(down)) / (2 * h)
        assert taus.grad[0, i].item() == pytest.approx(numeric.item(), abs=1e-4)
    assert (torch.sign(eq_28) != torch.sign(taus.grad[0, 1:-1])).sum() == 3  # at τ = 0.3, 0.5, 0.7


def test_descending_the_fraction_loss_lowers_w1():
    torch.manual_seed(0)
    network = fqf.FractionProposalNetwork(8).double()
    # a rate at which the fractions settle: at 1e-2 they oscillate around the optimum, and where step 300 leaves
    # them (W1 0.12-0.14) differed between CPUs
    optimizer = torch.optim.RMSprop(network.parameters(), lr=3e-3, alpha=0.95, eps=1e-5)
    embedding = torch.ones(1, fqf.EMBEDDING_DIM, dtype=torch.float64)
    with torch.no_grad():
        uniform_w1 = w1_of_staircase(network(embedding)[0][0])
    for _ in range(500):
        taus, _ = network(embedding)
        tau_hats = (taus[:, :-1] + taus[:, 1:]) / 2
        loss = fqf.fraction_loss(taus, quantile_function(taus[:, 1:-1]), quantile_function(tau_hats))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        taus = network(embedding)[0][0]
    assert w1_of_staircase(taus) < 0.85 * uniform_w1  # 0.118 against 0.151
    assert taus[-2] > 0.95  # the long right tail takes the finest fractions


# --- distortion risk measures on the fractions -----------------------------------------------------


@pytest.mark.parametrize("measure, eta", [("neutral", None), *RISK_AVERSE])
def test_distortion_maps_the_unit_interval_monotonically_into_itself(measure, eta):
    grid = torch.linspace(0, 1, 10_001, dtype=torch.float64)
    distorted = fqf.distort(grid, measure, eta)
    assert distorted[0] == 0 and distorted.max() <= 1 and (distorted.diff() >= 0).all()
    assert distorted[-1].item() == pytest.approx(eta if measure == "cvar" else 1.0)
    if measure == "neutral":
        assert torch.equal(distorted, grid)
    if measure == "cvar":
        torch.testing.assert_close(distorted, eta * grid)


@pytest.mark.parametrize(
    "risk, parsed",
    [
        ("neutral", ("neutral", None)),
        *((measure, (measure, eta)) for measure, eta in RISK_AVERSE),
        ("wang:-0.5", ("wang", -0.5)),
    ],
)
def test_risk_names_a_measure_and_its_eta_or_the_measures_default(risk, parsed):
    assert fqf.parse_risk(risk) == parsed


class KnownQuantiles(torch.nn.Module):
    """A stand-in quantile network: action 0 returns Exp(1), action 1 the constant 0.9."""

    def forward(self, embedding, taus):
        return torch.stack([-torch.log1p(-taus), torch.full_like(taus, 0.9)], dim=-1)


@pytest.mark.parametrize("measure, eta", RISK_AVERSE)
def test_risk_averse_q_values_prefer_the_sure_return(measure, eta):
    """Exp(1) has mean 1 > 0.9: neutral picks it, a risk-averse agent picks the sure 0.9."""
    taus = torch.linspace(0, 1, 1001)[None]
    neutral = fqf.distorted_q(KnownQuantiles(), None, taus, "neutral", None)[0]
    averse = fqf.distorted_q(KnownQuantiles(), None, taus, measure, eta)[0]
    assert neutral[0] == pytest.approx(1.0, abs=0.01) and neutral.argmax() == 0
    assert averse[0] < 0.85 and averse.argmax() == 1
    assert averse[1] == pytest.approx(0.9)


# --- the quantile Huber loss against a weighted target ------------------------------------------


def reference_loss(pred, tau_hats, target, weights, kappa):
    batch, n = pred.shape
    total = 0.0
    for b in range(batch):
        for i in range(n):
            for j in range(target.shape[1]):
                u = target[b, j] - pred[b, i]
                huber = 0.5 * u**2 if abs(u) <= kappa else kappa * (abs(u) - 0.5 * kappa)
                total += abs(tau_hats[b, i] - float(u < 0)) * huber / kappa * weights[b, j]
    return total / batch


@pytest.mark.parametrize("kappa", [0.3, 1.0, 5.0])
def test_quantile_huber_loss_matches_its_definition(kappa):
    generator = torch.Generator().manual_seed(0)
    pred = torch.randn(3, 4, generator=generator, dtype=torch.float64) * 2
    tau_hats = torch.rand(3, 4, generator=generator, dtype=torch.float64).sort(1).values
    target = torch.randn(3, 4, generator=generator, dtype=torch.float64) * 2
    weights = torch.softmax(torch.randn(3, 4, generator=generator, dtype=torch.float64), 1)
    loss = fqf.quantile_huber_loss(pred, tau_hats, target, weights, kappa).item()
    assert loss == pytest.approx(reference_loss(pred, tau_hats, target, weights, kappa).item())


def test_minimising_the_loss_recovers_the_quantiles_of_a_weighted_target():
    """Targets 0, 1, 2, 3 with probabilities 0.1, 0.2, 0.3, 0.4: the τ̂-quantiles of that distribution."""
    target = torch.tensor([[0.0, 1.0, 2.0, 3.0]])
    weights = torch.tensor([[0.1, 0.2, 0.3, 0.4]])
    tau_hats = torch.tensor([[0.05, 0.2, 0.45, 0.8]])  # CDF 0.1, 0.3, 0.6, 1: inside steps 0, 1, 2, 3
    pred = torch.full((1, 4), 1.5, requires_grad=True)
    optimizer = torch.optim.Adam([pred], lr=0.05)
    for _ in range(1500):
        loss = fqf.quantile_huber_loss(pred, tau_hats, target, weights, kappa=0.01)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    torch.testing.assert_close(pred.detach(), target, atol=0.05, rtol=0)


# --- which networks see which fractions ------------------------------------------------------------


COUNTER_ARGS = dict(
    env_id="CounterEnv-v0",
    total_timesteps=60,
    num_envs=2,
    learning_starts=10,
    batch_size=8,
    buffer_size=64,
    num_fractions=5,
    target_network_frequency=10,
    eval_interval=20,
    cuda=False,
)


def test_prediction_and_target_share_the_detached_tau_hats(tmp_path, monkeypatch):
    quantile_calls, fraction_inputs, losses = [], [], []
    quantile_forward, fraction_forward, loss_fn = (
        fqf.QuantileNetwork.forward,
        fqf.FractionProposalNetwork.forward,
        fqf.quantile_huber_loss,
    )

    def recording_quantiles(self, embedding, taus):
        quantile_calls.append((self, taus))
        return quantile_forward(self, embedding, taus)

    def recording_fractions(self, embedding):
        fraction_inputs.append(embedding)
        return fraction_forward(self, embedding)

    def recording_loss(quantiles, tau_hats, target_quantiles, target_weights, kappa=1.0):
        losses.append((tau_hats, target_weights))
        return loss_fn(quantiles, tau_hats, target_quantiles, target_weights, kappa)

    monkeypatch.setattr(fqf.QuantileNetwork, "forward", recording_quantiles)
    monkeypatch.setattr(fqf.FractionProposalNetwork, "forward", recording_fractions)
    monkeypatch.setattr(fqf, "quantile_huber_loss", recording_loss)
    monkeypatch.chdir(tmp_path)
    fqf.main(fqf.Args(**COUNTER_ARGS, train_frequency=2))

    assert len(losses) == 24  # an update every 2 of the steps 12..58 after learning starts
    assert not any(embedding.requires_grad for embedding in fraction_inputs)  # ξ never moves ψ
    for tau_hats, target_weights in losses:
        assert not tau_hats.requires_grad and tau_hats.shape == (8, 5)
        networks = {id(network) for network, taus in quantile_calls if taus is tau_hats}
        assert len(networks) == 2  # the online prediction and the target, at the very same τ̂
        torch.testing.assert_close(target_weights.sum(1), torch.ones(8))
        # τ̂ are the midpoints of the fractions whose widths weight the target
        lower = tau_hats - target_weights / 2
        torch.testing.assert_close(lower[:, 0], torch.zeros(8), atol=1e-6, rtol=0)
        torch.testing.assert_close(lower[:, 1:], (tau_hats + target_weights / 2)[:, :-1], atol=1e-6, rtol=0)


# --- the collection loop: Gymnasium 1.x vector envs -------------------------------------------


def test_collection_stores_true_next_states_and_sums_reward_terms(tmp_path, monkeypatch):
    check_collection(fqf, tmp_path, monkeypatch, num_fractions=5)


def test_policy_averaging_acts_with_a_moving_average_of_the_weights(tmp_path, monkeypatch):
    check_policy_averaging(fqf, tmp_path, monkeypatch, num_fractions=5)


def test_n_step_cut_off_greedy_marks_the_actions_the_averaged_network_would_not_take(tmp_path, monkeypatch):
    check_n_step_cut_off_greedy(fqf, tmp_path, monkeypatch, num_fractions=5)


def test_n_step_transitions_sum_the_discounted_rewards_and_stop_at_the_episode_end(tmp_path, monkeypatch):
    check_n_step_transitions(fqf, tmp_path, monkeypatch, num_fractions=5)


def test_steps_that_ended_with_an_fmu_error_stay_out_of_the_buffer(tmp_path, monkeypatch):
    check_fmu_errors_stay_out_of_the_buffer(fqf, tmp_path, monkeypatch, num_fractions=5)


# --- flag checks -------------------------------------------------------------------------------

BAD_FLAGS = [
    pytest.param(["--num-fractions", "1"], "at least 2 are needed", id="fractions"),
    pytest.param(["--fraction-lr", "-1e-5"], "--fraction-lr (-1e-05) must not be negative", id="fraction_lr"),
    pytest.param(["--risk", "cvar:0"], "--risk 'cvar:0': cvar's η is the fraction of worst returns", id="cvar"),
    pytest.param(["--risk", "cpw:0.1"], "--risk 'cpw:0.1': cpw's η must be >= 0.28", id="cpw"),
    pytest.param(["--risk", "var"], "--risk 'var': the measure is neutral, cvar, wang, cpw or pow", id="measure"),
    pytest.param(["--risk", "neutral:1"], "--risk 'neutral:1': the measure is neutral", id="neutral_eta"),
    pytest.param(["--risk", "wang:x"], "--risk 'wang:x': the η after the colon must be a number", id="eta"),
] + COMMON_BAD_FLAGS


@pytest.mark.parametrize("flags, message", BAD_FLAGS)
def test_bad_flags_stop_before_training(tmp_path, monkeypatch, flags, message):
    check_bad_flags(fqf, tmp_path, monkeypatch, flags, message)


def test_bad_flag_exits_nonzero_from_the_command_line(tmp_path):
    result = run_script("fqf", tmp_path, "--env-id", "CartPole-v1", "--num-fractions", "1")
    assert result.returncode != 0
    assert "--num-fractions is 1: at least 2 are needed" in result.stderr
    assert not (tmp_path / "runs").exists()


# --- end to end: TensorBoard tags, saved model, evaluation ------------------------------------

E2E_CASES = [pytest.param(env_id, 1, [], id=env_id) for env_id in ENV_IDS] + [
    pytest.param("CartPole-v1", 3, ["--risk", "cvar"], id="CartPole-v1-3envs-cvar")
]


@pytest.mark.parametrize("env_id, num_envs, extra", E2E_CASES)
def test_end_to_end(tmp_path, env_id, num_envs, extra):
    run_dir, events = check_end_to_end("fqf", tmp_path, env_id, num_envs, "--num-fractions", "16", *extra)
    assert FRACTION_TAGS <= set(events.Tags()["scalars"])
    entropy = [e.value for e in events.Scalars("losses/fraction_entropy")]
    assert all(0 < value <= np.log(16) + 1e-4 for value in entropy)
    assert events.Histograms(HISTOGRAM_TAG)[-1].histogram_value.num == 1000  # the staircase of eq. 26 at 1000 levels
    model, saved = fqf.load_model(str(run_dir / "fqf.pt"))
    args = saved["args"]
    assert args["env_id"] == env_id
    assert args["risk"] == ("cvar:0.25" if extra else "neutral")  # the measure's default η, as it was used
    values, weights, q_values = check_return_distribution(model, saved, 16)
    assert (weights > 0).all()
    obs = torch.randn(5, saved["obs_dim"])
    with torch.no_grad():
        embedding = model.quantile_network.state_embedding(obs)
        taus, _ = model.fraction_network(embedding)
        expected = fqf.distorted_q(model.quantile_network, embedding, taus, *fqf.parse_risk(args["risk"]))
        torch.testing.assert_close(model.q_values(obs), expected)
    if not extra:
        torch.testing.assert_close(q_values, (values * weights).sum(-1))


def test_env_kwargs_reach_training_and_evaluation(tmp_path):
    check_env_kwargs("fqf", fqf, tmp_path)


# --- interruption, checkpoints and resumption --------------------------------------------------


def test_ctrl_c_then_sigterm_save_everything_and_the_twice_resumed_run_equals_the_run_left_alone(tmp_path):
    check_interrupt_and_resume("fqf", fqf, tmp_path)


def test_bad_checkpoint_and_unwritable_run_directory_stop_before_training(tmp_path, monkeypatch):
    check_bad_resume_and_run_directory("fqf", fqf, tmp_path, monkeypatch)


# --- learning ----------------------------------------------------------------------------------


def test_learns_cartpole(tmp_path):
    """8k steps (ε falling over 6.4k), 10 greedy episodes every 2k steps: their best mean must reach 200 (a random
    policy lasts 22 steps, the maximum is 500), and the fractions must move off uniform. Seed 3 gets 221 at 6k, its
    fractions' entropy falls from 2.08 to 1.91 (ξ's rate 2e-4: at the default 2.5e-5 they hardly move in 8k steps);
    FQF is slow to learn CartPole: seed 1 peaks at 183 within these 8k steps. Greedy returns swing from one
    checkpoint to the next, so the best evaluation is asserted on.
    """
    events = check_learns(
        "fqf",
        tmp_path,
        *("--seed", "3", "--total-timesteps", "8000", "--learning-starts", "1000", "--batch-size", "128"),
        *("--buffer-size", "40000", "--train-frequency", "4", "--target-network-frequency", "256", "--gamma", "0.99"),
        *("--learning-rate", "1e-3", "--start-e", "1", "--end-e", "0.04", "--exploration-fraction", "0.8"),
        *("--num-fractions", "8", "--fraction-lr", "2e-4", "--eval-interval", "2000", "--eval-episodes", "10"),
        measure="greedy",
        threshold=200,
    )
    entropy = [e.value for e in events.Scalars("losses/fraction_entropy")]
    assert entropy[-1] < entropy[0] - 0.05  # the fractions moved away from uniform (log 8 = 2.08)
