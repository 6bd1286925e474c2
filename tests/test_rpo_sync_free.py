"""The sync-free iteration (checks and diagnostics on the device, one readout per iteration) against the eager one."""

import contextlib
import copy
import csv
import pickle
import warnings
from collections.abc import Iterator
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import configure
from toy_env import PointMassEnv

from sb3_rpo import RPO, SHAC, NonFiniteTrainingError
from sb3_rpo.common.captured_critic import CRITIC_OUTPUTS, CapturedCriticUpdate
from sb3_rpo.common.guards import skips_on_device
from sb3_rpo.common.normalization import ObservationNormalizer
from sb3_rpo.common.readout import DeviceReadout, HostArray

SMALL = {"net_arch": [16, 16]}
EPS32 = torch.finfo(torch.float32).eps


def _parameters(model) -> torch.Tensor:
    return torch.cat([p.detach().flatten().clone() for p in model.policy.parameters()])


def _rows(path) -> list[dict[str, str]]:
    with open(path / "progress.csv") as handle:
        return list(csv.DictReader(handle))


class CountEpisodes(BaseCallback):
    """Reads ``locals["dones"]`` as SB3's own callbacks do (``np.sum``), at every step."""

    def __init__(self) -> None:
        super().__init__()
        self.episodes = 0

    def _on_step(self) -> bool:
        self.episodes += int(np.sum(self.locals["dones"]))
        return True


@pytest.mark.parametrize(
    "algo, env, kwargs",
    [
        (RPO, "WarpPendulum-v0", {"batch_size": 16, "n_envs": 8}),
        # target_kl's stop gates the later steps off on both paths: the same steps, then the same minibatch draws
        (RPO, "WarpPendulum-v0", {"batch_size": 16, "n_envs": 8, "target_kl": 1e-4}),
        (SHAC, "WarpPendulum-v0", {"n_envs": 8}),
        (RPO, "toy", {}),  # one env's window is non-finite: excluded on the device
    ],
)
def test_sync_free_training_equals_the_eager_path_to_float32_rounding(tmp_path, algo, env, kwargs):
    weights, logged, episodes = {}, {}, {}
    for sync_free in (True, False):
        environment = PointMassEnv(num_envs=4, poison_step=0, poison_envs=[1]) if env == "toy" else env
        model = algo("MlpPolicy", environment, n_steps=8, seed=2, critic_iterations=2, policy_kwargs=SMALL,
                     sync_free=sync_free, **kwargs)  # fmt: skip
        assert model.policy.actor_optimizer.defaults.get("fused") is (True if sync_free else None)
        model.set_logger(configure(str(tmp_path / str(sync_free)), ["csv"]))
        callback = CountEpisodes()
        with pytest.warns(RuntimeWarning) if env == "toy" else _no_warning():
            model.learn(8 * model.n_envs * 5, callback=callback)
        weights[sync_free] = _parameters(model)
        logged[sync_free] = _rows(tmp_path / str(sync_free))
        episodes[sync_free] = (callback.episodes, len(model.ep_info_buffer), model._episode_num)
    torch.testing.assert_close(weights[True], weights[False], rtol=1e-5, atol=1e-6)
    assert episodes[True] == episodes[False]
    assert len(logged[True]) == len(logged[False]) == 5
    for fast, eager in zip(logged[True], logged[False], strict=True):
        assert fast.keys() == eager.keys()
        keys = ("train/kl", "train/critic_loss", "train/grad_norm_dR_du", "train/excluded_envs", "train/rho_max",
                "train/policy_steps")  # fmt: skip
        for key in keys:
            if eager[key]:
                assert float(fast[key]) == pytest.approx(float(eager[key]), rel=1e-4, abs=1e-6), key


@contextlib.contextmanager
def _no_warning() -> Iterator[None]:
    """Fails if the block warns with a RuntimeWarning, the category of every warning of ours (excluded envs, skipped
    updates, a failed capture)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    runtime = [str(warning.message) for warning in caught if issubclass(warning.category, RuntimeWarning)]
    assert not runtime, runtime


@pytest.mark.parametrize("sync_free", [True, False])
def test_a_skipped_update_leaves_weights_and_optimizer_state_alone(sync_free):
    env = PointMassEnv(num_envs=4, poison_step=8)  # every reward is NaN from the second window on
    model = RPO("MlpPolicy", env, n_steps=8, policy_kwargs=SMALL, critic_iterations=1, sync_free=sync_free)
    model.learn(8 * 4)
    params = _parameters(model)
    steps = [state["step"].clone() for state in model.policy.actor_optimizer.state.values()]
    with pytest.warns(RuntimeWarning, match="non-finite"):
        model.learn(8 * 4 * 2, reset_num_timesteps=False)
    assert torch.equal(params, _parameters(model))
    states = model.policy.actor_optimizer.state.values()
    assert all(torch.equal(before, state["step"]) for before, state in zip(steps, states, strict=True))
    assert model._guard.consecutive_skips == 2  # both iterations counted, the last one by learn()'s final readout


@pytest.mark.parametrize("sync_free", [True, False])
def test_non_finite_actions_stop_training_with_the_same_error_on_both_paths(sync_free):
    model = RPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, policy_kwargs=SMALL, sync_free=sync_free)
    model.learn(4 * 8)
    with torch.no_grad():
        next(model.policy.actor.parameters()).fill_(float("nan"))
    params = _parameters(model)
    with pytest.raises(NonFiniteTrainingError, match="non-finite actions from finite observations"):
        model.learn(4 * 8, reset_num_timesteps=False)
    assert torch.equal(params.isnan(), _parameters(model).isnan())  # nothing was trained on them
    # the env checks its actions again once the window is over, for whoever steps it next
    assert model.torch_env.check_finite
    with pytest.raises(ValueError, match="NaN"):
        model.torch_env.step(torch.full((4, 1), float("nan")))


def test_the_readout_gives_back_every_value_with_its_shape_and_forgets_them():
    readout = DeviceReadout()
    readout.add("flag", torch.tensor(True))
    readout.add("count", torch.tensor(7))
    readout.add("grid", torch.arange(6, dtype=torch.float32).reshape(2, 3) / 3)
    assert len(readout) == 3 and "grid" in readout
    values = readout.read()
    assert values["flag"].shape == () and bool(values["flag"]) and int(values["count"]) == 7
    np.testing.assert_array_equal(values["grid"], (torch.arange(6, dtype=torch.float32).reshape(2, 3) / 3).numpy())
    assert readout.read() == {}


def test_a_host_array_reads_its_tensor_only_when_looked_at():
    done = torch.tensor([True, False, True])
    view = HostArray(done)
    assert view._array is None and len(view) == 3
    assert int(np.sum(view)) == 2 and view.sum() == 2 and bool(view[0]) and list(view) == [True, False, True]
    np.testing.assert_array_equal(np.asarray(view, dtype=np.float32), [1.0, 0.0, 1.0])
    # a callback may copy or pickle its locals
    for copied in (copy.deepcopy(view), pickle.loads(pickle.dumps(view))):
        np.testing.assert_array_equal(np.asarray(copied), [True, False, True])


def test_the_masked_normaliser_update_equals_the_update_of_the_kept_rows():
    generator = torch.Generator().manual_seed(0)
    window = torch.randn(5, 6, 3, generator=generator) * 4 + 2
    window[:, 2] = float("nan")  # an excluded env's rows must not reach the statistics
    mask = torch.tensor([True, True, False, True, False, True])
    masked, indexed = ObservationNormalizer(3), ObservationNormalizer(3)
    earlier = torch.randn(10, 3, generator=generator)
    for normalizer in (masked, indexed):
        normalizer.update(earlier)
    masked.update(window, mask=mask)
    indexed.update(window[:, mask])
    for name in ("mean", "var", "count"):
        torch.testing.assert_close(getattr(masked, name), getattr(indexed, name), rtol=1e-12, atol=1e-12)
    before = masked.mean.clone(), masked.var.clone(), masked.count.clone()
    masked.update(window, mask=torch.zeros(6, dtype=torch.bool))
    assert all(torch.equal(a, b) for a, b in zip(before, (masked.mean, masked.var, masked.count), strict=True))


def test_a_captured_critic_update_needs_cuda_and_the_sync_free_path():
    with pytest.raises(ValueError, match="capture_critic_update=True needs a CUDA device"):
        RPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, policy_kwargs=SMALL, capture_critic_update=True)
    model = RPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, policy_kwargs=SMALL)
    assert model._captured_critic is None  # not on the CPU, where there are no CUDA graphs


@pytest.mark.parametrize("sync_free", [True, False])
def test_target_kl_stops_the_epochs_at_the_first_step_over_the_limit(tmp_path, sync_free):
    """KL(old || new) is 0 before the first step and positive after it: a tiny target lets exactly one step through."""
    weights = {}
    for target_kl in (1e-12, None):
        model = RPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, n_epochs=5, batch_size=8, seed=0,
                    policy_kwargs=SMALL, critic_iterations=1, target_kl=target_kl, sync_free=sync_free)  # fmt: skip
        model.set_logger(configure(str(tmp_path / str(target_kl)), ["csv"]))
        model.learn(2 * 4 * 8)
        last = _rows(tmp_path / str(target_kl))[-1]
        weights[target_kl] = _parameters(model)
        if target_kl is None:
            assert float(last["train/policy_steps"]) == 5 * 4  # 5 epochs of 4 minibatches
            assert "train/kl_stopped" not in last
        else:
            assert float(last["train/policy_steps"]) == 1 and float(last["train/kl_stopped"]) == 1
    assert not torch.equal(weights[1e-12], weights[None])


def test_rms_normalisation_trains_on_dR_du_divided_by_its_rms_over_the_valid_samples():
    """The epochs with ``"rms"`` take the steps of the epochs without it on ``dR/du`` divided by its RMS over the
    window's valid samples (one env of four excluded). With a KL penalty the steps depend on the surrogate's scale
    (Adam alone would not see it), so that leaving the scale out, or taking the RMS over every sample, fails."""
    env = PointMassEnv(num_envs=4, poison_step=0, poison_envs=[1])  # env 1's window is non-finite: excluded
    model = RPO("MlpPolicy", env, n_steps=8, n_epochs=4, seed=0, policy_kwargs=SMALL, critic_iterations=0, kl_coef=1.0,
                ent_coef=0.0, dR_du_normalization="rms")  # fmt: skip
    model._setup_learn(8 * 4, callback=None)
    callback = CallbackList([])
    callback.init_callback(model)
    with pytest.warns(RuntimeWarning, match="left out"):
        assert model.collect_rollouts(model.env, callback, model.rollout_buffer, model.n_steps)
    buffer, policy = model.rollout_buffer, model.policy
    valid = buffer.valid
    assert 0 < int(valid.sum()) < valid.numel()
    squares = buffer.dR_du.square().sum(dim=-1)
    rms = float(((squares * valid).sum() / (valid.sum() * buffer.action_dim)).sqrt())
    assert rms != pytest.approx(float(buffer.dR_du.square().mean().sqrt()), rel=1e-2)  # the excluded samples matter
    raw_dR_du = buffer.dR_du.clone()
    start = copy.deepcopy(policy.state_dict()), copy.deepcopy(policy.actor_optimizer.state_dict())

    def trained(normalization: str | None, dR_du: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        policy.load_state_dict(start[0])
        policy.actor_optimizer.load_state_dict(start[1])
        buffer.dR_du.copy_(dR_du)
        model.dR_du_normalization = normalization
        stats = model._train_actor({})
        return torch.cat([p.detach().flatten().clone() for p in policy.actor.parameters()]), stats

    normalised, stats = trained("rms", raw_dR_du)
    assert float(stats["dR_du_rms"]) == pytest.approx(rms, rel=4 * EPS32)
    by_hand, _ = trained(None, raw_dR_du / rms)
    unscaled, _ = trained(None, raw_dR_du)
    torch.testing.assert_close(normalised, by_hand, rtol=64 * EPS32, atol=64 * EPS32 * float(by_hand.abs().max()))
    assert not torch.allclose(normalised, unscaled, rtol=1e-3, atol=1e-3 * float(unscaled.abs().max()))
    with pytest.raises(ValueError, match="dR_du_normalization"):
        RPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, policy_kwargs=SMALL, dR_du_normalization="l2")


def test_a_model_saved_with_captured_optimizer_settings_loads_and_trains_on_the_cpu(tmp_path):
    """What a critic graph leaves in the optimizer (a captured step, a tensor learning rate) must not follow a saved
    model onto a device without graphs."""
    model = RPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, policy_kwargs=SMALL, critic_iterations=1)
    model.learn(4 * 8)
    for group in model.policy.critic_optimizer.param_groups:  # as CapturedCriticUpdate leaves them on a GPU
        group["capturable"], group["lr"] = True, torch.tensor(float(group["lr"]))
    model.save(tmp_path / "model.zip")
    loaded = RPO.load(tmp_path / "model.zip", env="WarpPendulum-v0")
    group = loaded.policy.critic_optimizer.param_groups[0]
    assert group["capturable"] is False and isinstance(group["lr"], float)
    params = _parameters(loaded)
    loaded.learn(4 * 8, reset_num_timesteps=False)
    assert not torch.equal(params, _parameters(loaded))


@pytest.mark.parametrize("saved_sync_free", [False, True])
def test_a_model_loads_and_trains_in_the_other_sync_free_mode(tmp_path, saved_sync_free):
    """The optimizers run in the loading model's mode (fused on the sync-free path), not in the one saved with them."""
    model = RPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, seed=0, policy_kwargs=SMALL, critic_iterations=1,
                ent_coef="auto", sync_free=saved_sync_free)  # fmt: skip
    model.learn(4 * 8)
    model.save(tmp_path / "model.zip")
    loaded = RPO.load(tmp_path / "model.zip", env="WarpPendulum-v0", sync_free=not saved_sync_free)
    for optimizer in (loaded.policy.actor_optimizer, loaded.policy.critic_optimizer, loaded.ent_coef_optimizer):
        assert all(group["fused"] is (True if not saved_sync_free else None) for group in optimizer.param_groups)
        assert skips_on_device(optimizer) is (not saved_sync_free)
    params = _parameters(loaded)
    loaded.learn(2 * 4 * 8, reset_num_timesteps=False)
    assert not torch.equal(params, _parameters(loaded))
    # every step of the 3 windows was taken (none skipped for a mode mismatch)
    assert all(state["step"] == 3 * loaded.n_epochs for state in loaded.policy.actor_optimizer.state.values())


class _EagerCapture(CapturedCriticUpdate):
    """A critic "capture" that works on the CPU: it sets up the static tensors as the CUDA capture does and replays the
    phase eagerly, counting how often it was (re)captured."""

    def __init__(self, model) -> None:
        super().__init__(model)
        self.captures = 0

    def _capture(self) -> None:
        self.captures += 1
        self._orders = self.model.rollout_buffer.critic_orders(
            self.model.n_critic_minibatches, self.model.critic_iterations, False
        )
        self._usable = torch.ones((), dtype=torch.bool)
        self._outputs = {name: torch.zeros(()) for name in CRITIC_OUTPUTS}
        self._found_inf = torch.zeros(())
        self.graph = SimpleNamespace(replay=self._body)
        self._key = self._configuration()


def test_set_parameters_makes_the_critic_graph_capture_again(tmp_path):
    """A graph bakes in the optimizer's moment and learning-rate tensors, which set_parameters replaces."""
    model = RPO("MlpPolicy", "WarpPendulum-v0", n_envs=4, n_steps=8, seed=0, policy_kwargs=SMALL, critic_iterations=1)
    capture = model._captured_critic = _EagerCapture(model)
    model.learn(3 * 4 * 8)  # the first update runs eagerly, the second captures, the third replays
    assert capture.captures == 1
    model.save(tmp_path / "model.zip")
    model.learn(4 * 8, reset_num_timesteps=False)
    assert capture.captures == 1
    model.set_parameters(str(tmp_path / "model.zip"))
    model.learn(4 * 8, reset_num_timesteps=False)
    assert capture.captures == 2
