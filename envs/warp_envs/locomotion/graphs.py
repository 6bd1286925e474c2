"""Graph-captured execution of a locomotion control step (``graph_capture``, on by default; CUDA graphs on a GPU,
Warp's CPU graphs on the CPU).

A control step launches ~20 kernels per substep (16 substeps for Hopper, 24 for Ant), and its backward as many again:
without graphs the step is bound by Python and launch latency (an H100 spends ~10 ms per forward step and ~57 ms per
forward+backward, at 64 envs as at 1024; on the 2-core CPU graphs make a Hopper step at 8 envs 17x faster). With
``recompute=True`` only one step is ever on a tape, so one set of buffers can serve every step, and the step's
launches can be captured once and replayed:

- **graph A**, the forward step without a tape, into the env's scratch buffers (the path a step without gradients
  takes anyway), used by every forward pass;
- **graph B**, the same step recorded on a tape into one persistent set of recorded buffers (fresh Featherstone
  matrices per substep, per-substep states, forces, contacts: :meth:`~LocomotionVectorEnv.recorded_step_buffers`),
  followed by ``tape.backward()``; used by every backward pass, from the step's saved inputs, as recompute does.
  Adjoints accumulate, so graph B first zeroes every gradient buffer its tape touches (listed by the first,
  uncaptured run), except the outputs' adjoints, which the caller has just written.

Both graphs read and write fixed tensors: each call copies the torch inputs (and, for the backward pass, the incoming
gradients) into them and clones the outputs (or the input gradients) out, so the bridge still hands out fresh tensors
per step and backward passes may come in any order. Collision detection is part of both graphs.

Capture is lazy: the first forward (and the first backward) call runs its step without capture, which loads Warp's
modules, lets Newton allocate the per-state scratch it creates on first use and gives the call its result; the step is
then captured and replayed from the second call on. Nothing is allocated while capturing (every buffer exists after
the first run), so the capture does not depend on Warp's memory pool. Graphs are captured on a private stream (torch's
default stream, the legacy one, cannot be captured) and launched on torch's current stream, like all the bridge's work.
If a capture fails, the env warns once and keeps running the same kernels into the same buffers without graphs
(:attr:`GraphedStep.capture_error` says why).

On the CPU, Warp captures its APIC graphs; the tests also use ``capture=False`` (the same buffers, launched normally)
to check this module against the plain recompute path.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import torch
import warp as wp

from warp_envs.autograd import warp_on_torch_stream, warp_view

if TYPE_CHECKING:
    from warp_envs.locomotion.base import LocomotionVectorEnv, StepBuffers

_FORWARD, _BACKWARD = "forward", "backward"


class GraphedStep:
    """One control step of a locomotion env in persistent buffers, replayed from two captured graphs.

    Implements :class:`warp_envs.autograd.PersistentStep`; the env hands it to the autograd bridge through
    ``persistent_step()``. Use it from one torch stream at a time: its buffers are shared by all calls.

    :param env: the env whose step this runs
    :param capture: whether to capture graphs (CUDA graphs, or Warp's APIC graphs on the CPU). ``False`` runs the
        same kernels into the same persistent buffers without capture
    """

    def __init__(self, env: LocomotionVectorEnv, capture: bool = True) -> None:
        self.env = env
        self.capture = bool(capture)
        #: why capturing failed (the step then runs without graphs), or ``None``
        self.capture_error: str | None = None
        self._key: tuple[Any, ...] | None = None
        self._graphs: dict[str, Any] = {}
        self._stream: wp.Stream | None = None
        self._recorded: StepBuffers | None = None
        self._zero: wp.Tape | None = None

    # ----------------------------------------------------------------------------------------------
    # PersistentStep
    # ----------------------------------------------------------------------------------------------
    def forward(
        self, state: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Run the step from ``(state, action)`` without a tape.

        :return: next_state, obs, reward, terminated, as new tensors
        """
        with warp_on_torch_stream(state.device):
            self._prepare(state, action)
            self._tensors[0].copy_(state)
            self._tensors[1].copy_(action)
            self._run(_FORWARD)
            next_state, obs, reward = (tensor.clone() for tensor in self._tensors[2:])
            return next_state, obs, reward, self._terminated.clone()

    def backward(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        grad_next_state: torch.Tensor | None,
        grad_obs: torch.Tensor | None,
        grad_reward: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Re-run the step from ``(state, action)`` on a tape and back-propagate the outputs' gradients.

        :return: the gradients with respect to ``state`` and ``action``, as new tensors
        """
        with warp_on_torch_stream(state.device):
            self._prepare(state, action)
            if self._recorded is None:
                # Allocated on the first backward pass: a forward-only user never holds a recorded step.
                self._recorded = self.env.recorded_step_buffers()
            self._tensors[0].copy_(state)
            self._tensors[1].copy_(action)
            for buffer, incoming in zip(self._grads[2:], (grad_next_state, grad_obs, grad_reward), strict=True):
                if incoming is None:
                    buffer.zero_()
                else:
                    buffer.copy_(incoming)
            self._run(_BACKWARD)
            return self._grads[0].clone(), self._grads[1].clone()

    # ----------------------------------------------------------------------------------------------
    # State
    # ----------------------------------------------------------------------------------------------
    @property
    def captured(self) -> tuple[str, ...]:
        """The passes that now replay a graph: ``()``, ``("forward",)``, ``("forward", "backward")``..."""
        return tuple(kind for kind in (_FORWARD, _BACKWARD) if self._graphs.get(kind) is not None)

    def release(self) -> None:
        """Drop the graphs and the persistent buffers (they are made again on the next call)."""
        # The graphs refer to the buffers' memory: they go first.
        self._graphs = {}
        self._zero = None
        self._recorded = None
        self._key = None

    def _prepare(self, state: torch.Tensor, action: torch.Tensor) -> None:
        """Allocate the persistent tensors and buffers for this batch shape and device (again when they change)."""
        key = (tuple(state.shape), tuple(action.shape), state.dtype, state.device)
        if key == self._key:
            return
        self.release()
        env = self.env
        num_envs = state.shape[0]
        options: dict[str, Any] = {"dtype": state.dtype, "device": state.device}
        #: state, action, next_state, obs, reward
        self._tensors = (
            torch.zeros(state.shape, **options),
            torch.zeros(action.shape, **options),
            torch.zeros(state.shape, **options),
            torch.zeros(num_envs, env.obs_dim, **options),
            torch.zeros(num_envs, **options),
        )
        self._terminated = torch.zeros(num_envs, dtype=torch.bool, device=state.device)
        self._grads = tuple(torch.zeros_like(tensor) for tensor in self._tensors)
        # Two Warp views of the same storage: without gradients the step takes the scratch path (graph A), with
        # gradients the recorded one (graph B).
        self._plain = [warp_view(tensor) for tensor in self._tensors]
        self._graded = [warp_view(tensor, grad) for tensor, grad in zip(self._tensors, self._grads, strict=True)]
        self._terminated_view = warp_view(self._terminated)
        # Its own `bad` flags, persistent; the rest is the env's scratch, which steps without a tape share anyway.
        self._scratch = env.scratch_step_buffers()
        self._key = key

    # ----------------------------------------------------------------------------------------------
    # Running, capturing
    # ----------------------------------------------------------------------------------------------
    def _run(self, kind: str) -> None:
        graph = self._graphs.get(kind)
        if graph is not None:
            if graph.device.is_cuda:
                # Warp's current stream is torch's here (warp_on_torch_stream), as for the copies around this call.
                wp.capture_launch(graph, stream=wp.get_stream(graph.device))
            else:
                wp.capture_launch(graph)
            return
        body = self._forward_body if kind == _FORWARD else self._backward_body
        tape = body()
        if kind == _BACKWARD and self._zero is None:
            self._zero = self._gradients_to_zero(tape)
        if self.capture and self.capture_error is None:
            self._graphs[kind] = self._capture(body)

    def _forward_body(self) -> None:
        self.env.launch_step_into(self._scratch, *self._plain, self._terminated_view)

    def _backward_body(self) -> wp.Tape:
        assert self._recorded is not None
        if self._zero is not None:
            self._zero.zero()
        for view in self._graded[:2]:
            view.grad.zero_()
        tape = wp.Tape()
        with tape:
            self.env.launch_step_into(self._recorded, *self._graded, self._terminated_view)
        tape.backward()
        return tape

    def _gradients_to_zero(self, tape: wp.Tape) -> wp.Tape:
        """A tape holding only the gradient buffers that ``tape.backward()`` touched, to zero before each replay.

        The outputs' adjoints are left out (the caller writes them before every backward pass), and so are the
        inputs' (zeroed separately).
        """
        keep = {id(view.grad) for view in self._graded}
        skip = {view.grad.ptr for view in self._graded}
        zero = wp.Tape()
        seen: set[tuple[Any, ...]] = set()
        for array, grad in tape.gradients.items():
            if isinstance(grad, wp.array):
                if id(grad) in keep or grad.ptr in skip:
                    continue
                if grad.ptr:
                    where = (grad.ptr, grad.shape, grad.strides)
                    if where in seen:
                        continue
                    seen.add(where)
            zero.gradients[array] = grad
        return zero

    def _capture(self, body: Callable[[], Any]) -> Any:
        """:return: the graph of ``body``'s launches, or ``None`` (with a warning) when capturing fails"""
        device = wp.get_device(str(self.env.device))
        try:
            if device.is_cuda:
                if self._stream is None:
                    self._stream = wp.Stream(device)
                stream = self._stream
                # Nothing runs while capturing, so the capture stream need not wait for torch's.
                with wp.ScopedStream(stream, sync_enter=False), wp.ScopedCapture(device=device, stream=stream) as capture:
                    body()
            else:
                with wp.ScopedCapture(device=device) as capture:
                    body()
            return capture.graph
        except Exception as error:  # noqa: BLE001 - any failure falls back to launching without graphs
            self.capture_error = f"{type(error).__name__}: {error}"
            warnings.warn(
                f"{type(self.env).__name__}: could not capture the control step in a graph on {device}; running it "
                f"without graphs (same buffers, same results). {self.capture_error}",
                RuntimeWarning,
                stacklevel=4,
            )
            return None

    def __repr__(self) -> str:
        return f"GraphedStep({type(self.env).__name__}, capture={self.capture}, captured={self.captured})"
