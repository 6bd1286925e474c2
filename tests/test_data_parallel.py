"""Data-parallel RPO, SHAC and SAPO over 2 CPU processes (gloo): the update of 2 ranks x N envs is the update of 1 rank x 2N
envs, the ranks keep identical weights, and a rank that dies stops the others with a clear error."""

from __future__ import annotations

import datetime
import multiprocessing
import os
import time
import traceback
from pathlib import Path
from typing import Any

import pytest
import torch
import torch.distributed as dist
from stable_baselines3.common.callbacks import BaseCallback
from toy_env import PointMassEnv

from sb3_rpo import RPO, SAPO, SHAC
from sb3_rpo.common.data_parallel import DataParallelError, merge_readouts, rank_seed

pytestmark = pytest.mark.skipif(not dist.is_available() or not dist.is_gloo_available(), reason="needs torch.distributed")

N_ENVS = 4  # per rank
N_STEPS = 8
ALGOS = {"rpo": RPO, "shac": SHAC, "sapo": SAPO}


class SliceOfBatch(PointMassEnv):
    """Envs ``offset .. offset + num_envs - 1`` of a batch of ``total`` point masses: every rank draws the whole batch's
    start states from one fixed generator (whatever seed SB3 hands it) and keeps its slice, so that 2 ranks x N envs
    step exactly the states of 1 rank x 2N envs. Env ``poisoned`` of the whole batch has NaN rewards throughout."""

    def __init__(self, num_envs: int, offset: int, total: int, poisoned: int | None = None, die_at_step: int | None = None):
        local = None if poisoned is None or not offset <= poisoned < offset + num_envs else [poisoned - offset]
        super().__init__(num_envs=num_envs, max_episode_steps=12, poison_step=None if local is None else 0, poison_envs=local)
        self.offset, self.total, self.die_at_step = offset, total, die_at_step

    def _initial(self, n: int) -> torch.Tensor:
        return (torch.rand(self.total, 2, generator=self._generator) * 2 - 1)[self.offset : self.offset + self.num_envs]

    def reset(self, *, seed=None, options=None):
        return super().reset(seed=0, options=options)

    def step(self, actions: torch.Tensor):
        if self.die_at_step is not None and self.steps_taken >= self.die_at_step:
            os._exit(3)  # a rank that crashes hard, as an out-of-memory kill would
        return super().step(actions)


def shared_noise(algo: type[RPO]) -> type[RPO]:
    """``algo`` whose window noise is the slice of one ``(total, action_dim)`` draw per step from a fixed generator."""

    class SharedNoise(algo):  # type: ignore[misc, valid-type]
        def exploration_noise(self, mean: torch.Tensor) -> torch.Tensor:
            env = self.torch_env
            if not hasattr(self, "_noise_generator"):
                self._noise_generator = torch.Generator().manual_seed(1234)
            noise = torch.randn(env.total, mean.shape[1], generator=self._noise_generator)
            return noise[env.offset : env.offset + env.num_envs]

    return SharedNoise


def settings(algo: str, **overrides: Any) -> dict[str, Any]:
    common = {"n_steps": N_STEPS, "critic_iterations": 2, "n_critic_minibatches": 1, "seed": 3, "learning_rate": 1e-2,
              "policy_kwargs": {"net_arch": [32, 32]}}  # fmt: skip
    if algo == "rpo":
        common.update(n_epochs=3, dR_du_normalization="rms", ent_coef="auto", target_kl=0.5)
    return {**common, **overrides}


def last_actor_weight(state: dict[str, torch.Tensor]) -> torch.Tensor:
    return [value for key, value in state.items() if key.startswith("actor.net.") and key.endswith(".weight")][-1]


def state_of(model: RPO) -> dict[str, torch.Tensor]:
    state = {key: value.detach().clone() for key, value in model.policy.state_dict().items()}
    if model.log_ent_coef is not None:
        state["log_ent_coef"] = model.log_ent_coef.detach().clone()
    return state


def train(algo: str, rank: int, world_size: int, iterations: int, sync_free: bool, process_group: Any) -> dict[str, Any]:
    total = N_ENVS * 2
    n_envs = total // world_size
    env = SliceOfBatch(n_envs, offset=rank * n_envs, total=total, poisoned=total - 1)
    model = shared_noise(ALGOS[algo])("MlpPolicy", env, sync_free=sync_free, process_group=process_group, **settings(algo))
    model.learn(iterations * N_STEPS * total)
    return {"state": state_of(model), "episodes": len(model.ep_info_buffer), "num_timesteps": model.num_timesteps}


class StopAfter(BaseCallback):
    def __init__(self, calls: int) -> None:
        super().__init__()
        self.calls = calls

    def _on_step(self) -> bool:
        return self.n_calls < self.calls


# --------------------------------------------------------------------------------------------------
# What each rank runs (in its own process)
# --------------------------------------------------------------------------------------------------
def scenario_equivalence(rank: int, world_size: int, algo: str, sync_free: bool) -> dict[str, Any]:
    return train(algo, rank, world_size, iterations=3, sync_free=sync_free, process_group="auto")


def scenario_identical(rank: int, world_size: int, algo: str) -> dict[str, Any]:
    # each rank its own noise and envs, minibatches drawn per rank: only the shared update keeps the weights equal
    env = PointMassEnv(num_envs=N_ENVS, max_episode_steps=12)
    minibatches = {"batch_size": N_ENVS * N_STEPS // 2} if algo == "rpo" else {}
    model = ALGOS[algo]("MlpPolicy", env, n_steps=N_STEPS, seed=5, critic_iterations=2, n_critic_minibatches=4, **minibatches)
    initial = state_of(model)
    model.learn(5 * N_STEPS * N_ENVS * world_size)
    return {"initial": initial, "state": state_of(model), "num_timesteps": model.num_timesteps}


def scenario_guard(rank: int, world_size: int, sync_free: bool) -> dict[str, Any]:
    model = RPO("MlpPolicy", PointMassEnv(num_envs=N_ENVS), n_steps=N_STEPS, seed=0, sync_free=sync_free)
    model._window_usable = torch.tensor(True)
    params = list(model.policy.actor.parameters())
    before = [param.detach().clone() for param in params]
    loss = sum(param.sum() for param in params)
    if rank == 1:
        loss = loss * float("nan")  # only this rank's loss is non-finite
    skipped: dict[str, Any] = {}
    applied = model._optimizer_step(model.policy.actor_optimizer, loss, params, "actor", skipped, weight=torch.tensor(5.0))
    unchanged = all(torch.equal(a, b.detach()) for a, b in zip(before, params, strict=True))
    return {"applied": bool(applied), "unchanged": unchanged, "skipped": {k: int(v) for k, v in skipped.items()}}


def scenario_callback_stop(rank: int, world_size: int) -> dict[str, Any]:
    env = PointMassEnv(num_envs=N_ENVS, max_episode_steps=12)
    model = RPO("MlpPolicy", env, n_steps=N_STEPS, seed=0)
    initial = state_of(model)
    # rank 0's callback stops in the second window; rank 1 runs none
    model.learn(10 * N_STEPS * N_ENVS * world_size, callback=StopAfter(N_STEPS + 3))
    return {"initial": initial, "state": state_of(model), "num_timesteps": model.num_timesteps, "updates": model._n_updates}


def scenario_rank_dies(rank: int, world_size: int) -> dict[str, Any]:
    env = SliceOfBatch(N_ENVS, offset=rank * N_ENVS, total=N_ENVS * world_size, die_at_step=N_STEPS + 2 if rank else None)
    model = RPO("MlpPolicy", env, n_steps=N_STEPS, seed=0)
    start = time.perf_counter()
    try:
        model.learn(50 * N_STEPS * N_ENVS * world_size)
    except DataParallelError as error:
        return {"error": str(error), "seconds": time.perf_counter() - start}
    return {"error": None, "seconds": time.perf_counter() - start}


def scenario_load(rank: int, world_size: int, folder: str) -> dict[str, Any]:
    model = RPO("MlpPolicy", PointMassEnv(num_envs=N_ENVS), n_steps=N_STEPS, seed=0)
    model.learn(N_STEPS * N_ENVS * world_size)
    model.save(Path(folder) / f"model{rank}.zip")  # rank 0 writes, the other's save does nothing
    dist.barrier()
    saved = sorted(path.name for path in Path(folder).glob("model*.zip"))
    result: dict[str, Any] = {"world_size": model.world_size, "saved": saved}
    if rank == 0:
        # a rank evaluating alone: under torchrun a load would otherwise join the group and wait for the other rank
        alone = RPO.load(Path(folder) / "model0.zip", env=PointMassEnv(num_envs=N_ENVS), process_group=None)
        result["loaded_world_size"] = alone.world_size
        result["same_weights"] = all(torch.equal(value, state_of(model)[key]) for key, value in state_of(alone).items())
    return result


def scenario_identical_cuda(rank: int, world_size: int, algo: str) -> dict[str, Any]:
    # the sync-free path on a GPU (one per rank with NCCL, or both ranks on cuda:0 with gloo)
    device = f"cuda:{rank % torch.cuda.device_count()}"
    model = ALGOS[algo]("MlpPolicy", "WarpPendulum-v0", n_envs=64, n_steps=N_STEPS, seed=5, device=device)
    model.learn(4 * N_STEPS * 64 * world_size)
    return {"state": {key: value.cpu() for key, value in state_of(model).items()}, "num_timesteps": model.num_timesteps}


SCENARIOS = {
    "identical_cuda": scenario_identical_cuda,
    "load": scenario_load,
    "equivalence": scenario_equivalence,
    "identical": scenario_identical,
    "guard": scenario_guard,
    "callback_stop": scenario_callback_stop,
    "rank_dies": scenario_rank_dies,
}


def _rank_main(rank: int, world_size: int, folder: str, scenario: str, args: tuple, backend: str) -> None:
    torch.set_num_threads(1)
    try:
        if backend == "nccl":
            torch.cuda.set_device(rank)
        dist.init_process_group(
            backend,
            init_method=f"file://{folder}/rendezvous",
            rank=rank,
            world_size=world_size,
            timeout=datetime.timedelta(seconds=60),
        )
        result = SCENARIOS[scenario](rank, world_size, *args)
    except BaseException:  # noqa: BLE001 - the parent reports it
        result = {"exception": traceback.format_exc()}
    torch.save(result, Path(folder) / f"rank{rank}.pt")
    os._exit(0)  # without destroy_process_group: a dead peer must not make the survivor hang on the way out


def run_ranks(
    tmp_path: Path, scenario: str, *args: Any, world_size: int = 2, timeout: float = 120, backend: str = "gloo"
) -> list[Any]:
    """Run ``scenario`` in ``world_size`` fresh processes; returns each rank's result (None for a rank that died)."""
    context = multiprocessing.get_context("spawn")
    processes = [
        context.Process(target=_rank_main, args=(rank, world_size, str(tmp_path), scenario, args, backend))
        for rank in range(world_size)
    ]
    for process in processes:
        process.start()
    deadline = time.monotonic() + timeout
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
    hung = [rank for rank, process in enumerate(processes) if process.is_alive()]
    for process in processes:
        if process.is_alive():
            process.kill()
    assert not hung, f"ranks {hung} still running after {timeout} s"
    results = []
    for rank in range(world_size):
        path = tmp_path / f"rank{rank}.pt"
        result = torch.load(path, weights_only=False) if path.exists() else None
        assert result is None or "exception" not in result, f"rank {rank} failed:\n{result['exception']}"
        results.append(result)
    return results


def assert_states_close(actual: dict[str, torch.Tensor], expected: dict[str, torch.Tensor]) -> None:
    assert actual.keys() == expected.keys()
    for key in expected:
        torch.testing.assert_close(actual[key], expected[key], rtol=2e-5, atol=2e-6, msg=lambda m, key=key: f"{key}: {m}")


# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("algo", "sync_free"), [("rpo", True), ("rpo", False), ("shac", True), ("sapo", True)])
def test_two_ranks_update_as_one_rank_with_both_batches(tmp_path: Path, algo: str, sync_free: bool) -> None:
    """Same start states, noise and weights: 3 iterations of 2 ranks x 4 envs give the weights, target critics,
    observation statistics and temperature of 1 rank x 8 envs, with one env (on rank 1) excluded by its NaN rewards."""
    reference = train(algo, rank=0, world_size=1, iterations=3, sync_free=sync_free, process_group=None)
    ranks = run_ranks(tmp_path, "equivalence", algo, sync_free)
    for result in ranks:
        assert_states_close(result["state"], reference["state"])
        assert result["num_timesteps"] == reference["num_timesteps"] == 3 * N_STEPS * 2 * N_ENVS
    # the logger (rank 0) sees every rank's episodes
    assert ranks[0]["episodes"] == reference["episodes"] > 0
    # and training moved the weights at all
    initial = ALGOS[algo]("MlpPolicy", SliceOfBatch(8, 0, 8), process_group=None, **settings(algo))
    assert not torch.allclose(last_actor_weight(state_of(initial)), last_actor_weight(reference["state"]))


@pytest.mark.parametrize("algo", ["rpo", "sapo"])
def test_ranks_keep_identical_weights(tmp_path: Path, algo: str) -> None:
    """Different envs, noise and minibatch orders per rank: after 5 updates the weights are still bit for bit the same."""
    ranks = run_ranks(tmp_path, "identical", algo)
    for key, value in ranks[0]["state"].items():
        assert torch.equal(value, ranks[1]["state"][key]), key
    # both started from rank 0's weights (rank 1's own seed would have drawn others) and then moved
    for key, value in ranks[0]["initial"].items():
        assert torch.equal(value, ranks[1]["initial"][key]), key
    assert not torch.equal(last_actor_weight(ranks[0]["state"]), last_actor_weight(ranks[0]["initial"]))
    assert ranks[0]["num_timesteps"] == ranks[1]["num_timesteps"] == 5 * N_STEPS * N_ENVS * 2


@pytest.mark.parametrize("sync_free", [True, False])
def test_one_ranks_nonfinite_loss_skips_the_step_on_every_rank(tmp_path: Path, sync_free: bool) -> None:
    ranks = run_ranks(tmp_path, "guard", sync_free)
    for result in ranks:
        assert result["applied"] is False
        assert result["unchanged"]
        assert sum(result["skipped"].values()) == 1
    assert ranks[0]["skipped"] == ranks[1]["skipped"]


def test_a_callbacks_stop_on_rank_0_stops_every_rank_at_the_window_end(tmp_path: Path) -> None:
    ranks = run_ranks(tmp_path, "callback_stop")
    for result in ranks:
        # the first window's update, then a stop at the end of the second window, with no update from it
        assert result["num_timesteps"] == 2 * N_STEPS * N_ENVS * 2
        assert result["updates"] == ranks[0]["updates"] > 0
    for key, value in ranks[0]["state"].items():
        assert torch.equal(value, ranks[1]["state"][key]), key


def test_only_rank_0_saves_and_a_rank_can_load_alone(tmp_path: Path) -> None:
    first, second = run_ranks(tmp_path, "load", str(tmp_path))
    assert first["world_size"] == second["world_size"] == 2
    assert first["saved"] == second["saved"] == ["model0.zip"]
    assert first["loaded_world_size"] == 1 and first["same_weights"]


def test_a_rank_that_dies_makes_the_other_fail_with_a_clear_error(tmp_path: Path) -> None:
    survivor, dead = run_ranks(tmp_path, "rank_dies", timeout=90)
    assert dead is None  # it died inside its second window
    assert survivor["error"] is not None, "the surviving rank trained on alone"
    assert "another rank died" in survivor["error"]
    assert survivor["seconds"] < 55  # before the process group's 60 s timeout: the closed connection was noticed


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("algo", ["rpo", "sapo"])
def test_ranks_on_cuda_keep_identical_weights(tmp_path: Path, algo: str) -> None:
    """NCCL over two GPUs where there are two, else gloo with both ranks on one GPU."""
    backend = "nccl" if torch.cuda.device_count() >= 2 and dist.is_nccl_available() else "gloo"
    ranks = run_ranks(tmp_path, "identical_cuda", algo, backend=backend, timeout=300)
    for key, value in ranks[0]["state"].items():
        assert torch.equal(value, ranks[1]["state"][key]), key
    assert ranks[0]["num_timesteps"] == 4 * N_STEPS * 64 * 2


def test_merge_readouts_sums_counts_takes_maxima_and_averages_the_rest() -> None:
    import numpy as np

    merged = merge_readouts(
        [
            {
                "train/excluded_envs": np.array(1.0),
                "train/rho_max": np.array(1.5),
                "train/kl": np.array(0.1),
                "check/actions_finite": np.array(1.0),
                "skipped/actor loss": np.array(2.0),
                "episodes/ended": np.zeros(3),
            },
            {
                "train/excluded_envs": np.array(2.0),
                "train/rho_max": np.array(1.2),
                "train/kl": np.array(0.3),
                "check/actions_finite": np.array(0.0),
                "skipped/actor loss": np.array(2.0),
            },
        ]  # fmt: skip
    )
    assert merged == pytest.approx(
        {
            "train/excluded_envs": 3.0,
            "train/rho_max": 1.5,
            "train/kl": 0.2,
            "check/actions_finite": 0.0,
            "skipped/actor loss": 2.0,
        }  # fmt: skip
    )


def test_rank_seeds_of_neighbouring_runs_share_no_stream() -> None:
    """Rank 0 keeps the run's seed (one rank is the run without data parallelism); the other ranks' seeds come from a
    stream spawned from it, so that the runs of seeds s and s + 1 share no rank's stream, as seed + rank would make
    them do for all but one."""
    assert [rank_seed(seed, 0) for seed in range(5)] == list(range(5))
    seeds = {(seed, rank): rank_seed(seed, rank) for seed in range(10) for rank in range(8)}
    assert len(set(seeds.values())) == len(seeds)
    assert all(0 <= value < 2**31 for value in seeds.values())
    assert rank_seed(3, 2) == rank_seed(3, 2)  # a function of the seed and the rank alone
