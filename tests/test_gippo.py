"""GI-PPO's pieces against independent references on the tiny point-mass env: the advantage gradients against finite
differences of the GAE advantage, the update at alpha = 0 against PPO's computed by hand, one alpha-fit step against
Adam's first step by hand, and alpha's rule on gradients made biased."""

from __future__ import annotations

import pytest
import torch
from toy_env import PointMassEnv

from sb3_rpo import GIPPO
from sb3_rpo.gippo.gippo import _flatten

SMALL = {"net_arch": [16, 16]}
EPS32 = torch.finfo(torch.float32).eps
HORIZON = 6


def _model(**kwargs) -> GIPPO:
    options = {
        "n_steps": HORIZON, "batch_size": None, "policy_kwargs": SMALL, "seed": 0, "normalize_observations": False,
        "gamma": 0.9, "gae_lambda": 0.8,
    }  # fmt: skip
    options.update(kwargs)
    model = GIPPO("MlpPolicy", PointMassEnv(num_envs=3, max_episode_steps=100), **options)
    model._setup_learn(10_000, callback=None)
    return model


class RecordedNoise:
    """The window's exploration noise, recorded as it is drawn (the model's own draws, kept for a replay)."""

    def __init__(self, model: GIPPO) -> None:
        self.draws: list[torch.Tensor] = []
        draw = model.exploration_noise

        def recording(mean: torch.Tensor) -> torch.Tensor:
            noise = draw(mean)
            self.draws.append(noise.detach().clone())
            return noise

        model.exploration_noise = recording  # type: ignore[method-assign]


def _rollout(model: GIPPO) -> tuple[torch.Tensor, RecordedNoise]:
    """One window into the model's buffer; returns the env's state at its start and the noise it drew."""
    start = model.torch_env.state.clone()
    noise = RecordedNoise(model)
    assert model.collect_rollouts(model.env, model._init_callback(None), model.rollout_buffer, model.n_steps)
    return start, noise


def _gae_advantage(model: GIPPO, start: torch.Tensor, noise: list[torch.Tensor], t: int, env: int, du: torch.Tensor):
    """``A_t`` of one env by its definition, ``sum_k (gamma lambda)^k delta_t+k`` with ``delta = r + gamma V'(s') - V'(s)``,
    replayed in float64 from ``start`` with the recorded noise and ``du`` added to the pre-tanh action of step ``t``
    (later actions follow the policy from the states they meet)."""
    policy, gamma, lam = model.policy, model.gamma, model.gae_lambda
    dt = model.torch_env.dt
    state = start.double()
    advantage = torch.zeros((), dtype=torch.float64)
    for step in range(HORIZON):
        obs = state.float()
        mean, std = policy.distribution(policy.normalize(obs))
        u = (mean + std * noise[step]).double()
        if step == t:
            u = u.clone()
            u[env] += du
        action = policy.squash(u)
        x, v = state[:, 0], state[:, 1]
        reward = -(x.square() + 0.1 * v.square())
        v = v + dt * action[:, 0]
        state = torch.stack([x + dt * v, v], dim=1)
        if step >= t:
            value = policy.target_values(policy.normalize(obs)).double()
            next_value = policy.target_values(policy.normalize(state.float())).double()
            delta = reward + gamma * next_value - value
            advantage = advantage + (gamma * lam) ** (step - t) * delta[env]
    return advantage


@torch.no_grad()
def test_advantage_gradients_match_finite_differences_of_the_gae_advantage():
    model = _model(alpha=0.1)
    start, noise = _rollout(model)
    gradients = model.advantage_gradients()
    advantages = model._advantages
    h = 1e-3
    for t, env in ((0, 0), (2, 1), (HORIZON - 1, 2)):
        zero = torch.zeros(1, dtype=torch.float64)
        # the stored advantage is the definition's, and its derivative a central difference of it
        assert float(advantages[t, env]) == pytest.approx(
            float(_gae_advantage(model, start, noise.draws, t, env, zero)), rel=1e-4
        )
        step = torch.full((1,), h, dtype=torch.float64)
        plus = _gae_advantage(model, start, noise.draws, t, env, step)
        minus = _gae_advantage(model, start, noise.draws, t, env, -step)
        finite_difference = float((plus - minus) / (2 * h))
        assert float(gradients[t, env, 0]) == pytest.approx(finite_difference, rel=2e-3, abs=1e-4)


def test_alpha_zero_is_ppo_on_the_same_samples():
    """At alpha = 0 one full-batch epoch with plain SGD moves the policy by PPO's gradient on the window's samples:
    ``-mean(A_norm * grad log pi(u|s))`` at the rollout policy (ratio 1, nothing clipped), with GAE advantages of the
    target critic normalised over the batch. And alpha stays 0."""
    lr = 0.05
    model = _model(
        alpha=0.0, n_epochs=1, critic_iterations=0, max_grad_norm=1e9, learning_rate=lr, sync_free=False,
        policy_kwargs={**SMALL, "optimizer_class": torch.optim.SGD},
    )  # fmt: skip
    _rollout(model)
    buffer = model.rollout_buffer
    actor = list(model.policy.actor.parameters())
    before = [p.detach().clone() for p in actor]
    # PPO by hand: GAE backwards over the window (no episode ends in it), normalised, and torch's Gaussian log-density
    rewards, next_values = buffer.rewards, buffer.next_values
    values = model.policy.target_values(buffer.observations).detach()
    advantages, following = torch.zeros_like(rewards), torch.zeros_like(rewards[0])
    assert not buffer.dones.any()
    for t in reversed(range(HORIZON)):
        following = rewards[t] + model.gamma * next_values[t] - values[t] + model.gamma * model.gae_lambda * following
        advantages[t] = following
    flat = advantages.reshape(-1)
    normalised = (flat - flat.mean()) / (flat.std(unbiased=False) + 1e-8)
    mean, std = model.policy.distribution(buffer.observations.reshape(-1, buffer.obs_dim))
    log_prob = torch.distributions.Normal(mean, std).log_prob(buffer.actions.reshape(-1, buffer.action_dim)).sum(dim=-1)
    ppo_loss = -(normalised * torch.exp(log_prob - log_prob.detach())).mean()
    expected = torch.autograd.grad(ppo_loss, actor)
    model.train()
    for old, new, gradient in zip(before, actor, expected, strict=True):
        torch.testing.assert_close(new.detach(), old - lr * gradient, rtol=1e-4, atol=50 * EPS32)
    assert model.alpha == 0.0
    assert any(not torch.equal(old, new) for old, new in zip(before, actor, strict=True))


def test_one_alpha_fit_step_is_adams_first_step_on_the_moved_samples():
    """One iteration of the fit from a fresh Adam is ``theta - lr * g / (|g| + eps)`` (Adam's bias-corrected first step),
    ``g`` the gradient of ``mean ||mu + sigma * eps - (u + alpha grad_u A)||^2`` at the rollout policy."""
    lr, alpha = 1e-4, 0.3
    model = _model(alpha=alpha, alpha_iterations=1, alpha_learning_rate=lr, sync_free=False)
    _rollout(model)
    flat = _flatten(model.rollout_buffer)
    gradients = model.advantage_gradients().reshape(-1, 1)
    actor = list(model.policy.actor.parameters())
    before = [p.detach().clone() for p in actor]
    mean, std = model.policy.distribution(flat["observations"])
    noise = (flat["actions"] - flat["old_mean"]) / flat["old_std"]
    loss = (mean + std * noise - (flat["actions"] + alpha * gradients)).square().sum(dim=-1).mean()
    expected = torch.autograd.grad(loss, actor)
    stats: dict = {}
    assert model._fit_alpha_policy(flat, gradients, alpha, {}, stats)
    assert float(stats["alpha_fit_loss"]) < float(stats["alpha_fit_initial_loss"])
    assert float(stats["alpha_fit_initial_loss"]) == pytest.approx(
        float(alpha**2 * gradients.square().sum(-1).mean()), rel=1e-5
    )
    for old, new, g in zip(before, actor, expected, strict=True):
        torch.testing.assert_close(new.detach(), old - lr * g / (g.abs() + 1e-8), rtol=1e-5, atol=10 * lr * EPS32)


@pytest.mark.parametrize("biased", [False, True], ids=["true_gradients", "reversed_gradients"])
def test_alpha_grows_on_trustworthy_gradients_and_shrinks_on_biased_ones(biased, monkeypatch):
    """Moving the samples along their advantage gradients makes pi_alpha better than pi_old on the samples'
    advantages (a positive bias estimate) and alpha grows by its factor; reversed gradients make it worse (a negative
    estimate, here against a history of estimates close to 0: running mean 0, standard deviation 0.01) and alpha
    shrinks by it, although the determinants alone would have let it grow."""
    alpha, factor = 0.05, 1.02
    model = _model(alpha=alpha, alpha_update_factor=factor, alpha_learning_rate=3e-3, max_out_of_range_ratio=1.0)
    model.bias_statistics.mean, model.bias_statistics.var, model.bias_statistics.count = 0.0, 1e-4, 20.0
    _rollout(model)
    if biased:
        true_gradients = model.advantage_gradients

        def reversed_gradients():
            return -true_gradients()

        monkeypatch.setattr(model, "advantage_gradients", reversed_gradients)
    stats = model._train_actor({})
    assert float(stats["alpha_fit_succeeded"]) == 1.0
    low, high = float(stats["determinant_min"]), float(stats["determinant_max"])
    assert 1 - model.alpha_update_interval <= low <= high <= 1 + model.alpha_update_interval
    assert float(stats["out_of_range_ratio"]) <= model.max_out_of_range_ratio
    if biased:
        assert float(stats["bias_estimate"]) < 0.0 and float(stats["bias_z_score"]) < -1.0
        assert model.alpha == pytest.approx(alpha / factor)
    else:
        assert float(stats["bias_estimate"]) > 0.0
        assert model.alpha == pytest.approx(alpha * factor)


def test_bad_settings_are_refused_with_their_names():
    with pytest.raises(ValueError, match=r"alpha_update_factor=1\.0 is out of range.*max_out_of_range_ratio=0\.0"):
        GIPPO("MlpPolicy", PointMassEnv(), alpha_update_factor=1.0, max_out_of_range_ratio=0.0)
    with pytest.raises(ValueError, match=r"alpha=2\.0 is out of range"):
        GIPPO("MlpPolicy", PointMassEnv(), alpha=2.0)


def test_save_and_load_keep_alpha_its_fit_and_its_statistics(tmp_path):
    model = GIPPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, critic_iterations=1, policy_kwargs=SMALL, seed=0)
    model.learn(64)
    model.save(tmp_path / "gippo")
    loaded = GIPPO.load(tmp_path / "gippo", env="WarpPendulum-v0")
    assert loaded.alpha == model.alpha
    assert loaded.alpha_fit_learning_rate == model.alpha_fit_learning_rate
    assert float(loaded.bias_statistics.count) == float(model.bias_statistics.count) > 2  # two windows counted
    saved_state = model.alpha_optimizer.state_dict()["state"]
    loaded_state = loaded.alpha_optimizer.state_dict()["state"]
    assert saved_state.keys() == loaded_state.keys() and saved_state
    for key in saved_state:
        torch.testing.assert_close(loaded_state[key]["exp_avg"], saved_state[key]["exp_avg"])
    loaded.learn(32, reset_num_timesteps=False)
    assert loaded.num_timesteps == 96
