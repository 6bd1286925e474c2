"""SAPO and RPO's entropy options: the entropy estimate, the temperature's steps, SAPO without entropy is SHAC, saving."""

import math

import pytest
import torch
from toy_env import PointMassEnv

from sb3_rpo import RPO, SAPO, SHAC
from sb3_rpo.common.policies import squashed_gaussian_entropy_estimate
from sb3_rpo.sapo import SAPO_POLICY_KWARGS

SMALL = {"net_arch": [32, 32]}


def test_entropy_estimate_is_minus_the_log_density_of_the_squashed_action():
    generator = torch.Generator().manual_seed(0)
    mean = torch.randn(64, 3, generator=generator)
    std = torch.rand(64, 3, generator=generator) + 0.1
    u = mean + std * torch.randn(64, 3, generator=generator) * 2.0
    low, high = torch.tensor([-1.0, -2.0, 0.0]), torch.tensor([1.0, 2.0, 3.0])
    squashed = torch.distributions.TransformedDistribution(
        torch.distributions.Normal(mean.double(), std.double()),
        [torch.distributions.TanhTransform(), torch.distributions.AffineTransform((low + high) / 2, (high - low) / 2)],
    )
    action = (low + (torch.tanh(u.double()) + 1) * (high - low) / 2).clamp(low + 1e-9, high - 1e-9)
    # moderate |u| only: torch's reference inverts tanh, which loses precision where tanh saturates
    moderate = (u.abs() < 3).all(dim=-1)
    expected = -squashed.log_prob(action).sum(dim=-1)
    estimate = squashed_gaussian_entropy_estimate(u, mean, std, torch.log((high - low) / 2))
    assert moderate.sum() > 20
    assert torch.allclose(estimate[moderate].double(), expected[moderate], rtol=1e-4, atol=1e-4)
    # finite where tanh saturates, and the mean of many samples is the entropy of the squashed Gaussian (>= -inf)
    far = squashed_gaussian_entropy_estimate(torch.full((1, 3), 40.0), torch.zeros(1, 3), torch.ones(1, 3), torch.zeros(3))
    assert torch.isfinite(far).all()


def _sapo(env=None, **kwargs) -> SAPO:
    options = {"n_steps": 8, "n_envs": 4, "policy_kwargs": SMALL, "seed": 0, "critic_iterations": 2}
    options.update(kwargs)
    return SAPO("MlpPolicy", env or PointMassEnv(num_envs=4), **options)


@pytest.mark.parametrize("direction", ["up", "down"])
def test_temperature_steps_towards_the_target_entropy(direction):
    # The target far above (below) any entropy the policy has: every step raises (lowers) the temperature, by Adam's
    # first step, learning_rate x the sign of the gradient of log(alpha) * (H_est - target).
    target = 50.0 if direction == "up" else -50.0
    model = _sapo(target_entropy=target, ent_coef="auto_0.3", ent_coef_learning_rate=0.01)
    before = float(model.entropy_coefficient())
    assert before == pytest.approx(0.3)
    model.learn(32)  # one window of 4 envs x 8 steps, one update
    after = float(model.entropy_coefficient())
    expected_log_step = 0.01 if direction == "up" else -0.01
    assert math.log(after) - math.log(before) == pytest.approx(expected_log_step, rel=1e-3)
    model.learn(5 * 32, reset_num_timesteps=False)
    later = float(model.entropy_coefficient())
    assert (later > after) if direction == "up" else (later < after)
    logged = model.logger.name_to_value
    assert logged["train/ent_coef"] == pytest.approx(later / math.exp(expected_log_step), rel=1e-4)
    assert math.isfinite(logged["train/entropy_estimate"]) and math.isfinite(logged["train/ent_coef_loss"])


def test_sapo_without_entropy_is_shac():
    # SAPO with a zero temperature and SHAC with the same critics, optimizer and target update train the same weights.
    common = {"n_steps": 8, "n_envs": 4, "seed": 3, "critic_iterations": 2, "tau": 1.0, "critic_learning_rate": 1e-3}
    # each built right before it learns: the seed is set at construction, and torch's random stream is global
    sapo = SAPO("MlpPolicy", PointMassEnv(num_envs=4), ent_coef=0.0, policy_kwargs=SMALL, **common).learn(3 * 32)
    shac = SHAC("MlpPolicy", PointMassEnv(num_envs=4), policy_kwargs={**SAPO_POLICY_KWARGS, **SMALL}, **common).learn(3 * 32)
    assert sapo.policy.n_critics == shac.policy.n_critics == 2
    assert isinstance(sapo.policy.actor_optimizer, torch.optim.AdamW)
    for (name, got), (_, want) in zip(sapo.policy.state_dict().items(), shac.policy.state_dict().items(), strict=True):
        assert torch.allclose(got, want, atol=1e-6), name
    # and the entropy term does change the update
    tuned = SAPO("MlpPolicy", PointMassEnv(num_envs=4), policy_kwargs=SMALL, **common).learn(3 * 32)
    pairs = zip(tuned.policy.actor.parameters(), shac.policy.actor.parameters(), strict=True)
    assert not all(torch.allclose(got, want) for got, want in pairs)


def test_soft_rewards_feed_the_critic_targets():
    buffer = _sapo(ent_coef=0.5, critic_iterations=0).learn(32).rollout_buffer
    env_only = _sapo(ent_coef=0.0, critic_iterations=0).learn(32)
    # same seed, same rollout: the stored rewards differ by alpha x the entropy estimates
    difference = buffer.rewards - env_only.rollout_buffer.rewards
    assert torch.allclose(difference, 0.5 * buffer.entropy_estimates, atol=1e-5)
    assert buffer.entropy_estimates.abs().sum() > 0


def test_rpo_tunes_the_temperature_of_its_entropy_bonus():
    model = RPO("MlpPolicy", PointMassEnv(num_envs=4), n_steps=8, policy_kwargs=SMALL, seed=0, ent_coef="auto",
                target_entropy=50.0)  # fmt: skip
    assert float(model.entropy_coefficient()) == pytest.approx(1.0)  # SB3 SAC's "auto": initial value 1
    model.learn(2 * 32)
    assert float(model.entropy_coefficient()) > 1.0
    assert not model.entropy_in_return and model.rollout_buffer.discounts.max() == pytest.approx(1.0)


def test_saved_sapo_keeps_its_temperature_and_continues(tmp_path):
    model = _sapo(target_entropy=50.0)
    model.learn(2 * 32)
    model.save(tmp_path / "sapo.zip")
    loaded = SAPO.load(tmp_path / "sapo.zip", env=PointMassEnv(num_envs=4))
    assert float(loaded.entropy_coefficient()) == pytest.approx(float(model.entropy_coefficient()))
    assert loaded.log_ent_coef.requires_grad
    assert loaded.ent_coef_optimizer.param_groups[0]["params"][0] is loaded.log_ent_coef
    assert loaded.ent_coef_optimizer.state_dict()["state"], "the temperature's Adam moments are saved"
    before = float(loaded.entropy_coefficient())
    loaded.learn(32, reset_num_timesteps=False)
    assert float(loaded.entropy_coefficient()) > before


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"ent_coef": "autox"}, "ent_coef must be"),
        ({"ent_coef": "auto_-1"}, "ent_coef must be"),
        ({"ent_coef": "auto_nan"}, "ent_coef must be"),
        ({"ent_coef": -0.1}, "ent_coef must be"),
        ({"ent_coef": float("nan")}, "ent_coef must be"),
        ({"target_entropy": "high"}, "target_entropy must be"),
        ({"target_entropy": float("inf")}, "target_entropy must be"),
        ({"ent_coef_learning_rate": 0.0}, "ent_coef_learning_rate must be"),
    ],
)
def test_bad_entropy_settings_are_refused(options, message):
    with pytest.raises(ValueError, match=message):
        RPO("MlpPolicy", PointMassEnv(num_envs=2), n_steps=4, policy_kwargs=SMALL, **options)


def test_a_tuned_rpo_bonus_is_the_squashed_entropy_it_is_tuned_on():
    # Where tanh saturates, raising sigma lowers the squashed entropy: the tuned bonus must pull sigma down there, as
    # the estimate the temperature reads does, where the pre-tanh Gaussian's entropy would push it up without bound.
    model = RPO("MlpPolicy", PointMassEnv(num_envs=4), n_steps=8, policy_kwargs=SMALL, seed=0, ent_coef="auto_1.0",
                kl_coef=0.0)  # fmt: skip
    obs = torch.zeros(64, model.observation_space.shape[0])
    with torch.no_grad():
        mean, std = model.policy.distribution(obs)
    saturated = torch.full_like(mean, 6.0)  # tanh(6) = 0.99999
    from sb3_rpo.common.buffers import PolicySamples
    from sb3_rpo.common.policies import diagonal_gaussian_log_prob

    samples = PolicySamples(obs, saturated, torch.zeros_like(mean), diagonal_gaussian_log_prob(saturated, mean, std), mean,
                            std, torch.ones(64))  # fmt: skip
    loss, _ = model.actor_loss(samples, model._clip_bounds())
    (gradient,) = torch.autograd.grad(loss, [model.policy.actor.log_std])
    assert (gradient > 0).all(), "descending the loss lowers log sigma where the actions saturate"
    estimate = squashed_gaussian_entropy_estimate(saturated, mean, std, model.policy.log_action_scale)
    assert float(loss) == pytest.approx(-float(estimate.mean()), rel=1e-5)  # dR/du = 0: the loss is the bonus alone
