"""The rollout's loose ends: no window graph outlives it, a stop inside a window, huge gradients, resuming, policies."""

import csv
import gc
import warnings

import numpy as np
import pytest
import torch
import warp as wp
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from toy_env import PointMassEnv

from sb3_rpo import RPO, SHAC, NonFiniteTrainingError, OutlierTrainingError
from sb3_rpo.common.guards import clip_dR_du_outliers
from sb3_rpo.common.policies import RPOPolicy

SMALL = {"net_arch": [16, 16]}


def _live_tapes() -> int:
    gc.collect()
    return sum(isinstance(obj, wp.Tape) for obj in gc.get_objects())


def _graph_tensors(value) -> list[torch.Tensor]:
    """Every tensor in ``value`` (lists, tuples, dicts included) that is still part of an autograd graph."""
    if isinstance(value, torch.Tensor):
        return [value] if value.grad_fn is not None or value.requires_grad else []
    if isinstance(value, dict):
        return [t for item in value.values() for t in _graph_tensors(item)]
    if isinstance(value, (list, tuple)):
        return [t for item in value for t in _graph_tensors(item)]
    return []


class KeepLocals(BaseCallback):
    """Keeps the callback's locals, as a user's callback may, and optionally stops at a given on_step call."""

    def __init__(self, stop_at_call: int | None = None) -> None:
        super().__init__()
        self.stop_at_call = stop_at_call
        self.calls = 0
        self.observations: list[torch.Tensor] = []

    def _on_step(self) -> bool:
        self.calls += 1
        self.observations.append(self.locals["next_obs"].detach().clone())
        return self.stop_at_call is None or self.calls < self.stop_at_call


@pytest.mark.parametrize("algo", [RPO, SHAC])
def test_no_step_tape_outlives_the_rollout(algo):
    """Neither the env's carried state nor callback.locals keep the window's graph (every step's Warp tape) alive."""
    model = algo("MlpPolicy", "WarpPendulum-v0", n_steps=8, n_envs=4, policy_kwargs=SMALL, critic_iterations=1)
    callback = KeepLocals()
    before = _live_tapes()
    model.learn(4 * 8 * 2, callback=callback)
    assert _live_tapes() == before
    assert model.torch_env.get_state().grad_fn is None
    assert _graph_tensors(callback.locals) == [], "callback.locals still hold the window's graph"


def test_a_stop_inside_a_window_keeps_the_current_observation_and_the_finished_episodes():
    env = PointMassEnv(num_envs=3, max_episode_steps=2)
    model = RPO("MlpPolicy", env, n_steps=8, policy_kwargs=SMALL, critic_iterations=1)
    callback = KeepLocals(stop_at_call=5)  # the 5th step of the first window
    model.learn(3 * 8 * 4, callback=callback)
    assert model.num_timesteps == 3 * 5
    # the next window starts from the observation after the 5th step, not from the window's first one
    torch.testing.assert_close(model._last_obs_tensor, callback.observations[-1])
    torch.testing.assert_close(model._last_obs_tensor, env.state)
    # episodes of 2 steps ended at steps 2 and 4 in each of the 3 envs
    assert len(model.ep_info_buffer) == 6
    assert _graph_tensors(callback.locals) == [] and env.state.grad_fn is None
    # resuming goes on from there
    model.learn(3 * 8, reset_num_timesteps=False)
    assert model.num_timesteps == 3 * 5 + 3 * 8


class HugeGradientEnv(PointMassEnv):
    """The point mass, with the rewards of some envs multiplied by a huge factor: huge but finite dR/du there."""

    def __init__(self, huge_envs: list[int], factor: float = 1e8, **kwargs) -> None:
        super().__init__(**kwargs)
        self.scale = torch.ones(self.num_envs)
        self.scale[huge_envs] = factor

    def step(self, actions):
        obs, reward, terminated, truncated, info = super().step(actions)
        return obs, reward * self.scale, terminated, truncated, info


def _last_row(tmp_path) -> dict[str, str]:
    with open(tmp_path / "progress.csv") as handle:
        return list(csv.DictReader(handle))[-1]


@pytest.mark.parametrize("ratio, excluded", [(1e4, 1), (None, 0)])
def test_an_env_with_a_huge_but_finite_dR_du_is_left_out(tmp_path, ratio, excluded):
    env = HugeGradientEnv(huge_envs=[2], num_envs=4)
    model = RPO("MlpPolicy", env, n_steps=8, policy_kwargs=SMALL, critic_iterations=1, dR_du_outlier_ratio=ratio)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    if excluded:
        with pytest.warns(RuntimeWarning, match="1 of 4 envs"):
            model.learn(8 * 4 * 2)
    else:
        model.learn(8 * 4 * 2)
    row = _last_row(tmp_path)
    assert float(row["train/excluded_envs_dR_du_outlier"]) == excluded
    assert float(row["train/excluded_envs"]) == excluded
    assert float(row["train/dR_du_max_over_median"]) > 1e6
    if excluded:
        # the huge env's samples reached neither the gradient statistics nor the logged window return
        assert float(row["train/grad_norm_dR_du"]) < 1e3
    else:
        assert float(row["train/grad_norm_dR_du"]) > 1e4


def test_the_ratio_statistics_ignore_the_placeholders_of_excluded_envs(tmp_path):
    """With one epoch every valid sample's ratio is exactly 1; an excluded env's placeholder samples must not count."""
    env = PointMassEnv(num_envs=4, poison_step=0, poison_envs=[1])
    model = RPO("MlpPolicy", env, n_steps=8, n_epochs=1, policy_kwargs={**SMALL, "log_std_init": 1.0}, critic_iterations=1)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    with pytest.warns(RuntimeWarning, match="1 of 4 envs"):
        model.learn(8 * 4 * 2)
    row = _last_row(tmp_path)
    assert float(row["train/excluded_envs"]) == 1
    assert float(row["train/rho_max"]) == pytest.approx(1.0, abs=1e-5)
    assert float(row["train/effective_sample_fraction"]) == 1.0


def test_the_policy_saves_and_loads_on_its_own(tmp_path):
    model = RPO("MlpPolicy", "WarpPendulum-v0", n_steps=8, n_envs=4, policy_kwargs=SMALL, critic_iterations=1)
    model.learn(4 * 8 * 2)
    model.policy.save(tmp_path / "policy.pt")
    loaded = RPOPolicy.load(tmp_path / "policy.pt")
    observations = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    expected, _ = model.policy.predict(observations, deterministic=True)
    got, _ = loaded.predict(observations, deterministic=True)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)
    torch.testing.assert_close(loaded.obs_normalizer.mean, model.policy.obs_normalizer.mean)


class StopAt(BaseCallback):
    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def _on_step(self) -> bool:
        return self.num_timesteps < self.steps


@pytest.mark.parametrize("algo", [RPO, SHAC])
def test_a_run_resumed_from_its_checkpoint_continues_its_schedule_and_its_counters(tmp_path, algo):
    """A sitting that ends at a checkpoint, then load + learn(rest, reset_num_timesteps=False), as the benchmarks resume."""
    budget, per_iteration = 4 * 8 * 6, 4 * 8
    settings = {"n_steps": 8, "n_envs": 4, "policy_kwargs": SMALL, "critic_iterations": 1, "seed": 3}
    whole = algo("MlpPolicy", "WarpPendulum-v0", learning_rate=lambda progress: 1e-3 * progress, **settings)
    whole.learn(budget)

    first = algo("MlpPolicy", "WarpPendulum-v0", learning_rate=lambda progress: 1e-3 * progress, **settings)
    first.learn(budget, callback=StopAt(3 * per_iteration))
    assert first.num_timesteps == 3 * per_iteration
    first.save(tmp_path / "checkpoint")
    episodes = first._episode_num

    resumed = algo.load(tmp_path / "checkpoint", env="WarpPendulum-v0")
    assert resumed.num_timesteps == 3 * per_iteration and resumed._episode_num == episodes
    resumed.set_logger(configure(str(tmp_path), ["csv"]))
    resumed.learn(budget - resumed.num_timesteps, reset_num_timesteps=False)
    assert resumed.num_timesteps == whole.num_timesteps == budget
    row = _last_row(tmp_path)
    assert int(row["time/total_timesteps"]) == budget
    # the schedule ran over the whole budget, as the uninterrupted run's did: the last iteration started with 1/6 of it
    # left (over the second sitting's steps alone it would have been 1/3)
    assert float(row["train/learning_rate"]) == pytest.approx(1e-3 / 6)
    assert resumed._current_progress_remaining == pytest.approx(whole._current_progress_remaining)


class HugeFirstStepEnv(PointMassEnv):
    """The point mass with the reward of the second step of every 8-step window (the first that depends on an action,
    the first one) multiplied by a huge factor: in every env the first step's dR/du is huge but finite and the others'
    are not, so that every env is an outlier of the window's median."""

    def __init__(self, factor: float = 1e10, period: int = 8, **kwargs) -> None:
        super().__init__(**kwargs)
        self.factor, self.period, self.calls = factor, period, 0

    def step(self, actions):
        obs, reward, terminated, truncated, info = super().step(actions)
        scale = self.factor if self.calls % self.period == 1 else 1.0
        self.calls += 1
        return obs, reward * scale, terminated, truncated, info


@pytest.mark.parametrize("sync_free", [True, False])
def test_a_window_whose_every_env_is_an_outlier_is_reported_as_such_and_not_as_non_finite(sync_free):
    # every env may be left out (dR_du_outlier_max_fraction=1): the update is skipped
    model = RPO("MlpPolicy", HugeFirstStepEnv(num_envs=4), n_steps=8, policy_kwargs=SMALL, critic_iterations=1,
                max_consecutive_nonfinite=3, sync_free=sync_free, dR_du_outlier_max_fraction=1.0)  # fmt: skip
    with warnings.catch_warnings(record=True) as caught, pytest.raises(NonFiniteTrainingError) as raised:
        warnings.simplefilter("always")
        model.learn(8 * 4 * 6)
    assert model._rollout_stats["excluded_envs_dR_du_outlier"] == 4  # every env, and every value finite
    message = str(raised.value)
    assert isinstance(raised.value, OutlierTrainingError)
    assert "3 iterations in a row" in message and "dR_du_outlier_ratio" in message and "non-finite" not in message
    warned = [str(warning.message) for warning in caught if issubclass(warning.category, RuntimeWarning)]
    assert warned and all("non-finite" not in text for text in warned), warned
    assert any("every env" in text and "outlying |dR/du|" in text for text in warned), warned


def test_outlier_exclusions_are_summed_up_once_per_learn_and_non_finite_ones_warned_per_window(tmp_path):
    """An outlying but finite |dR/du| is the guard doing its job, as often on a healthy run: one warning per learn() with
    the counts and the ratio (every window is logged); a non-finite window is warned about when it happens, as such."""
    model = RPO("MlpPolicy", HugeGradientEnv(huge_envs=[2], num_envs=4), n_steps=8, policy_kwargs=SMALL,
                critic_iterations=1)  # fmt: skip
    for windows in (4, 2):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model.learn(8 * 4 * windows, reset_num_timesteps=False)
        warned = [str(warning.message) for warning in caught if issubclass(warning.category, RuntimeWarning)]
        assert len(warned) == 1, warned
        assert f"{windows} of {windows} windows" in warned[0] and "1 of 4 envs" in warned[0], warned
        assert "outlying |dR/du|" in warned[0] and "non-finite" not in warned[0], warned
        ratio = model._rollout_stats["dR_du_max_over_median"]
        assert ratio > 1e4 and "times the window's median" in warned[0]
    poisoned = RPO("MlpPolicy", PointMassEnv(num_envs=4, poison_step=0, poison_envs=[1]), n_steps=8, policy_kwargs=SMALL,
                   critic_iterations=1)  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        poisoned.learn(8 * 4 * 3)
    warned = [str(warning.message) for warning in caught if issubclass(warning.category, RuntimeWarning)]
    assert len(warned) == 3 and all("1 of 4 envs had non-finite values" in text for text in warned), warned
    assert all("outlying" not in text for text in warned), warned


def test_clipping_scales_each_outlying_step_to_the_limit_and_leaves_the_rest_as_it_was():
    dR_du = torch.ones(4, 3, 2)  # every step's norm sqrt(2): the median
    dR_du[2, 1] = torch.tensor([300.0, -400.0])  # norm 500
    dR_du[0, 2] = torch.tensor([float("nan"), 1e9])  # a non-finite env: it sets no median and is not scaled
    before = dR_du.clone()
    finite_envs = torch.tensor([True, True, False])
    clipped = clip_dR_du_outliers(dR_du, finite_envs, ratio=10.0)
    assert int(clipped) == 1
    limit = 10.0 * np.sqrt(2.0)
    torch.testing.assert_close(dR_du[2, 1], torch.tensor([300.0, -400.0]) * (limit / 500.0))  # same direction, at the limit
    others = torch.ones_like(finite_envs.expand(4, 3), dtype=torch.bool)
    others[2, 1] = False
    assert torch.equal(dR_du[others][~torch.isnan(dR_du[others])], before[others][~torch.isnan(before[others])])


def test_clip_mode_keeps_an_outlying_env_in_every_update():
    """An outlier of dR_du_outlier_ratio stays in the window (policy, critic and observation statistics) with its
    outlying steps scaled down to the limit; nothing is excluded and nothing is warned about."""
    models = {}
    for mode in ("exclude", "clip"):
        model = RPO("MlpPolicy", HugeGradientEnv(huge_envs=[2], num_envs=4), n_steps=8, policy_kwargs=SMALL,
                    critic_iterations=1, seed=0, dR_du_outlier_mode=mode)  # fmt: skip
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            model.learn(8 * 4 * 3)
        models[mode] = model
        warned = [str(warning.message) for warning in caught if issubclass(warning.category, RuntimeWarning)]
        assert bool(warned) is (mode == "exclude"), warned
    clip, exclude = models["clip"], models["exclude"]
    assert clip._rollout_stats["excluded_envs"] == 0 and clip._rollout_stats["dR_du_clipped_steps"] >= 1
    assert exclude._rollout_stats["excluded_envs"] == 1
    assert bool((clip.rollout_buffer.valid == 1).all())
    norms = clip.rollout_buffer.dR_du.double().norm(dim=-1)
    assert float(norms.max()) <= 1e4 * float(norms.median()) * (1 + 1e-5)
    # the observation statistics took every env's observations in, the excluding run's all but the outlier's
    assert float(clip.policy.obs_normalizer.count) > float(exclude.policy.obs_normalizer.count)


def test_an_unknown_outlier_mode_is_refused():
    with pytest.raises(ValueError, match="dR_du_outlier_mode"):
        RPO("MlpPolicy", PointMassEnv(num_envs=2), dR_du_outlier_mode="drop")


@pytest.mark.parametrize("sync_free", [True, False])
def test_more_outliers_than_the_bound_are_clipped_instead_of_left_out(sync_free):
    """Every env an outlier of the window's median (a reward spike shared by all): with the default bound a quarter of
    the envs, none is left out; their outlying steps are clipped, the updates go on, and one warning per learn() says
    so."""
    model = RPO("MlpPolicy", HugeFirstStepEnv(num_envs=4), n_steps=8, policy_kwargs=SMALL, critic_iterations=1,
                max_consecutive_nonfinite=3, sync_free=sync_free)  # fmt: skip
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.learn(8 * 4 * 6)  # more windows than max_consecutive_nonfinite: nothing is skipped
    stats = model._rollout_stats
    assert stats["excluded_envs"] == 0 and stats["dR_du_outlier_fallback"] == 1 and stats["dR_du_clipped_steps"] >= 4
    assert model._guard.consecutive_skips == 0  # no update was skipped
    warned = [str(warning.message) for warning in caught if issubclass(warning.category, RuntimeWarning)]
    assert len(warned) == 1 and "6 of 6 windows" in warned[0] and "dR_du_outlier_max_fraction" in warned[0], warned


def test_an_outlier_bound_outside_0_1_is_refused():
    for fraction in (0.0, 1.5):
        with pytest.raises(ValueError, match="dR_du_outlier_max_fraction"):
            RPO("MlpPolicy", PointMassEnv(num_envs=2), dR_du_outlier_max_fraction=fraction)
