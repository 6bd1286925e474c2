"""The critic phase of an RPO/SHAC iteration (docs/algorithm.md, step 5), run as it is or replayed as one CUDA graph.

At a few thousand envs the critic's ``critic_iterations x n_critic_minibatches`` small steps (64 by default, each a
forward, a backward, a gradient clip and an Adam step) cost more in Python and launch overhead than on the GPU.
Captured once, they replay as one graph launch per iteration. What changes between iterations lives in tensors the
graph reads: the rollout buffer (filled in place), the minibatch permutations (drawn before each replay, in the order
the eager phase draws them), the learning rate, and whether the window was usable.

The graph replays :func:`critic_phase`, the function the eager path runs; a GPU test checks that both give the same
weights. Anything that keeps a capture from working (another optimizer, a CPU device) falls back to the eager phase.
"""

from __future__ import annotations

import warnings
from typing import Any

import torch

from sb3_rpo.common.guards import guarded_step, skips_on_device
from sb3_rpo.common.utils import masked_mean

CRITIC_OUTPUTS = ("loss_sum", "n_applied", "skipped_loss", "skipped_gradient")


def critic_phase(
    model: Any,
    orders: list[torch.Tensor] | None,
    usable: torch.Tensor,
    outputs: dict[str, torch.Tensor],
    found_inf: torch.Tensor,
) -> None:
    """The critic phase (docs/algorithm.md, step 5): every TD(lambda) minibatch step, then the Polyak update of the
    targets, with nothing read on the host. Run as it is, or captured in a CUDA graph.

    A step is applied only if its loss and gradient are finite, the window was ``usable`` and the minibatch has a valid
    sample (:func:`~sb3_rpo.common.guards.guarded_step`). Counts and sums go into ``outputs`` (:data:`CRITIC_OUTPUTS`,
    zeroed first).

    :param model: the algorithm (its ``policy``, ``rollout_buffer``, ``data_parallel``, ``critic_iterations``,
        ``n_critic_minibatches``, ``tau`` and ``max_grad_norm``)
    :param orders: the minibatch permutations of each pass
        (:meth:`~sb3_rpo.common.buffers.DifferentiableRolloutBuffer.critic_orders`)
    :param usable: bool 0-d tensor: whether any env's window was usable
    :param outputs: the phase's statistics, written in place
    :param found_inf: the optimizer's ``found_inf`` tensor, written in place before each step
    """
    policy = model.policy
    optimizer = policy.critic_optimizer
    buffer = model.rollout_buffer
    data_parallel = model.data_parallel
    observations = buffer.observations.reshape(-1, buffer.obs_dim)
    returns, valid = buffer.returns.reshape(-1), buffer.valid.reshape(-1)
    params = list(policy.critics.parameters())
    for output in outputs.values():
        output.zero_()
    total = observations.shape[0]
    batch_size = buffer.critic_minibatch_size(model.n_critic_minibatches)
    for iteration in range(model.critic_iterations):
        for start in range(0, total, batch_size):
            if orders is None:
                batch = (observations, returns, valid)
            else:
                index = orders[iteration][start : start + batch_size]
                batch = (observations[index], returns[index], valid[index])
            loss = masked_mean((policy.values(batch[0]) - batch[1]).square(), batch[2]).sum()
            n_valid = batch[2].sum()
            applied, loss_finite, gradient_finite = guarded_step(
                optimizer, loss, params, model.max_grad_norm, usable & data_parallel.any(n_valid > 0), n_valid,
                data_parallel, found_inf=found_inf, set_to_none=False,
            )  # fmt: skip
            outputs["loss_sum"].add_(torch.where(applied, loss.detach(), torch.zeros_like(outputs["loss_sum"])))
            outputs["n_applied"].add_(applied.to(torch.float32))
            outputs["skipped_loss"].add_((~loss_finite & usable).to(torch.float32))
            outputs["skipped_gradient"].add_((loss_finite & ~gradient_finite & usable).to(torch.float32))
    # target <- (1 - tau) target + tau critic, only when the window was usable
    weight = model.tau * usable.to(torch.float32)
    with torch.no_grad():
        for target, source in zip(policy.target_critics.parameters(), params, strict=True):
            target.lerp_(source, weight)


def critic_statistics(outputs: dict[str, torch.Tensor], skipped: dict[str, torch.Tensor | int]) -> dict[str, torch.Tensor]:
    """The phase's mean loss, with its skipped steps added to ``skipped`` (copies: ``outputs`` may be overwritten)."""
    skipped["critic loss"] = outputs["skipped_loss"].clone()
    skipped["critic gradient"] = outputs["skipped_gradient"].clone()
    applied = outputs["n_applied"]
    mean = outputs["loss_sum"] / applied.clamp(min=1)
    return {"critic_loss": torch.where(applied > 0, mean, torch.full_like(mean, float("nan")))}


class CapturedCriticUpdate:
    """Captures the critic phase of ``model`` at its first use and replays it at every later one.

    :param model: the algorithm whose critic phase is captured (a CUDA device, ``sync_free`` and a fused Adam/AdamW)
    """

    def __init__(self, model: Any) -> None:
        self.model = model
        self.graph: torch.cuda.CUDAGraph | None = None
        self.error: str | None = None
        self._key: tuple[Any, ...] | None = None

    def invalidate(self) -> None:
        """Forget the graph: the next update captures again. For whoever replaces what a graph reads in place but its
        configuration cannot tell (the algorithm's ``set_parameters`` loads new optimizer
        moments and turns the learning rate back into a float, which the old graph would never see)."""
        self.graph = None
        self._key = None

    def _configuration(self) -> tuple[Any, ...]:
        """What the captured graph bakes in: a change of any of these captures again."""
        model = self.model
        buffer = model.rollout_buffer
        optimizer = model.policy.critic_optimizer
        params = tuple(p.data_ptr() for p in model.policy.critics.parameters())
        # the optimizer object and its learning-rate tensors: another optimizer, or a float learning rate nothing fills
        # any more, means a graph that would step state this model no longer uses
        rates = tuple(id(group["lr"]) if isinstance(group["lr"], torch.Tensor) else None for group in optimizer.param_groups)
        return (id(model.policy), id(buffer), id(optimizer), rates, params, model.critic_iterations,
                model.n_critic_minibatches, model.tau, model.max_grad_norm)  # fmt: skip

    def run(self, usable: torch.Tensor, skipped: dict[str, torch.Tensor | int]) -> dict[str, torch.Tensor] | None:
        """Replay the critic phase (capturing it first if needed).

        :param usable: bool 0-d tensor: whether any env's window was usable
        :param skipped: skipped-step counts of this update, to add the critic's to
        :return: the phase's statistics, or ``None`` if it cannot be captured (the caller then runs it eagerly)
        """
        if self.error is not None or not self.model.policy.critic_optimizer.state:
            # The first update runs eagerly: it creates the optimizer's state, which the capture then keeps in place.
            return None
        if self.graph is None or self._key != self._configuration():
            try:
                self._capture()
            except Exception as error:  # noqa: BLE001 - any failure falls back to the eager critic phase
                self.error = f"{type(error).__name__}: {error}"
                self.graph = None
                warnings.warn(
                    f"{type(self.model).__name__}: could not capture the critic update in a CUDA graph; running it "
                    f"without (same results). {self.error}",
                    RuntimeWarning,
                    stacklevel=3,
                )
                return None
        self._draw_orders()
        self._usable.copy_(usable)
        assert self.graph is not None
        self.graph.replay()
        return critic_statistics(self._outputs, skipped)

    # ----------------------------------------------------------------------------------------------
    def _draw_orders(self) -> None:
        """The minibatch permutations of this update, drawn as the eager loop draws them (one per pass)."""
        if self._orders is not None:
            for order in self._orders:
                torch.randperm(order.shape[0], device=order.device, out=order)

    def _capture(self) -> None:
        model = self.model
        policy = model.policy
        device = model.device
        optimizer = policy.critic_optimizer
        if device.type != "cuda" or not skips_on_device(optimizer):
            raise RuntimeError("a CUDA device and a fused Adam/AdamW are needed")
        # static from now on: drawn in place before each replay
        # static from now on: drawn in place before each replay
        self._orders = model.rollout_buffer.critic_orders(model.n_critic_minibatches, model.critic_iterations, draw=False)
        self._usable = torch.ones((), dtype=torch.bool, device=device)
        self._outputs = {name: torch.zeros((), device=device) for name in CRITIC_OUTPUTS}
        self._found_inf = torch.zeros((), device=device)
        # A captured Adam step reads its learning rate from a tensor (filled by the algorithm's learning-rate update).
        for group in optimizer.param_groups:
            group["capturable"] = True
            if not isinstance(group["lr"], torch.Tensor):
                group["lr"] = torch.tensor(float(group["lr"]), device=device)
        # Warm up on the capture stream (lazy initialisations must not happen during capture), then put back every
        # weight and optimizer state the warm-up moved: capturing itself runs nothing.
        saved = self._snapshot()
        stream = torch.cuda.Stream(device)
        stream.wait_stream(torch.cuda.current_stream(device))
        with torch.cuda.stream(stream), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "capturable=True ... running without graph capture"
            self._body()
        torch.cuda.current_stream(device).wait_stream(stream)
        self._restore(saved)
        graph = torch.cuda.CUDAGraph()
        with torch.cuda.graph(graph, stream=stream):
            self._body()
        self.graph = graph
        self._key = self._configuration()

    def _body(self) -> None:
        """What is captured: the critic phase over the static tensors."""
        critic_phase(self.model, self._orders, self._usable, self._outputs, self._found_inf)

    def _snapshot(self) -> list[tuple[torch.Tensor, torch.Tensor]]:
        policy = self.model.policy
        tensors = [*policy.critics.parameters(), *policy.target_critics.parameters()]
        for state in policy.critic_optimizer.state.values():
            tensors += [value for value in state.values() if isinstance(value, torch.Tensor)]
        return [(tensor, tensor.detach().clone()) for tensor in tensors]

    @staticmethod
    def _restore(saved: list[tuple[torch.Tensor, torch.Tensor]]) -> None:
        with torch.no_grad():
            for tensor, copy in saved:
                tensor.copy_(copy)
