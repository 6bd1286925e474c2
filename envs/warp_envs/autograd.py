"""The bridge from Warp's tape to PyTorch autograd: one env step as one differentiable torch op."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import torch
import warp as wp

if TYPE_CHECKING:
    from warp_envs.vector_env import WarpVectorEnv


@contextlib.contextmanager
def warp_on_torch_stream(device: torch.device) -> Iterator[None]:
    """Launch Warp work on the current torch stream of ``device``, so that no extra synchronisation is needed.

    :param device: a torch device; on the CPU this is a no-op
    """
    if device.type == "cuda":
        with wp.ScopedStream(wp.stream_from_torch(torch.cuda.current_stream(device))):
            yield
    else:
        yield


def warp_view(tensor: torch.Tensor, grad: torch.Tensor | None = None) -> wp.array:
    """Alias a torch tensor as a Warp array (no copy), optionally with a torch tensor as its gradient buffer.

    :param tensor: a contiguous tensor
    :param grad: a tensor of the same shape that Warp's adjoint kernels accumulate into, or None
    """
    return wp.from_torch(tensor, grad=grad, requires_grad=grad is not None)


class StepRecord:
    """What the backward pass of one step needs: its tape and the torch tensors that alias Warp's gradient arrays.

    :param tape: the tape that recorded the step's kernels, or None when nothing needed gradients
    :param input_grads: gradient buffers of (state, action), filled by ``tape.backward()``
    :param output_grads: gradient buffers of (next_state, obs, reward), set from the incoming gradients
    """

    __slots__ = ("tape", "input_grads", "output_grads")

    def __init__(
        self, tape: wp.Tape | None, input_grads: Sequence[torch.Tensor], output_grads: Sequence[torch.Tensor]
    ) -> None:
        self.tape = tape
        self.input_grads = tuple(input_grads)
        self.output_grads = tuple(output_grads)


def record_step(
    launch: Callable[[wp.array, wp.array, wp.array, wp.array, wp.array, wp.array], None],
    state: torch.Tensor,
    action: torch.Tensor,
    obs_dim: int,
    with_tape: bool,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, StepRecord]:
    """Run one step's kernels on fresh arrays, recording them on a fresh tape when gradients are needed.

    Every array is new for this step: Warp's tape stores references, so a buffer reused by a later step
    would silently corrupt this step's gradients.

    :param launch: ``launch(state, action, next_state, obs, reward, terminated)`` launches the step's kernels
    :param state: ``(num_envs, state_dim)`` state before the step (detached)
    :param action: ``(num_envs, act_dim)`` action (detached)
    :param obs_dim: observation size
    :param with_tape: whether to record a tape and allocate gradient buffers
    :return: next_state, obs, reward, terminated and the record for the backward pass
    """
    num_envs, state_dim = state.shape
    zeros = torch.zeros
    options = {"dtype": state.dtype, "device": state.device}
    next_state = zeros(num_envs, state_dim, **options)
    obs = zeros(num_envs, obs_dim, **options)
    reward = zeros(num_envs, **options)
    terminated = zeros(num_envs, dtype=torch.bool, device=state.device)
    state = state.contiguous()
    action = action.contiguous()
    if with_tape:
        input_grads = (torch.zeros_like(state), torch.zeros_like(action))
        output_grads = (torch.zeros_like(next_state), torch.zeros_like(obs), torch.zeros_like(reward))
        arrays = [
            warp_view(t, g) for t, g in zip((state, action, next_state, obs, reward), input_grads + output_grads, strict=True)
        ]
        tape = wp.Tape()
        with warp_on_torch_stream(state.device), tape:
            launch(*arrays, warp_view(terminated))
        # The tape's arrays hold the tensors they alias. Returning detached aliases (same storage, other objects)
        # keeps the outputs' autograd node off that chain: node -> ctx -> tape -> array -> output -> node would be
        # a reference cycle the garbage collector cannot see through the C++ node, and every step would leak.
        outputs = (next_state.detach(), obs.detach(), reward.detach(), terminated.detach())
        return *outputs, StepRecord(tape, input_grads, output_grads)
    arrays = [warp_view(t) for t in (state, action, next_state, obs, reward, terminated)]
    with warp_on_torch_stream(state.device):
        launch(*arrays)
    return next_state, obs, reward, terminated, StepRecord(None, (), ())


class KernelStep:
    """A step that is one Warp kernel over the envs, run from two recorded launches instead of ``wp.launch`` and a tape.

    ``wp.launch`` checks and packs every argument and ``wp.from_torch`` builds a Warp array per tensor: tens of
    microseconds a step, far more than a classic env's kernel takes for thousands of envs. Here the kernel's forward
    and adjoint launches are recorded once (``wp.launch(..., record_cmd=True)``); a call only points the array
    arguments of a launch at the call's tensors (the data pointers of the descriptors the launch holds) and replays it.

    Nothing is kept from one call to the next but those descriptors, which every call re-points before it launches:
    the outputs are fresh tensors, and the backward pass launches the adjoint kernel from the step's own input and
    output tensors into fresh gradient tensors. Backward passes may therefore come in any order and any number of
    times (``retain_graph``), as with a tape per step. The incoming gradients are passed to the adjoint as external
    adjoint buffers, which Warp reads but, unlike a tape's own gradient arrays, does not zero. The pointers change
    with every call, so these launches are not for graph capture.

    :param kernel: ``kernel(state, action, *params, next_state, obs, reward)``, with a last output ``terminated``
        (bool per env) when ``writes_terminated``; it must write every entry of its outputs but ``terminated``
    :param params: the kernel's arguments between ``action`` and ``next_state`` (constants: they are recorded)
    :param num_envs: rows of every array; the launch dimension
    :param state_dim: columns of ``state`` and ``next_state``
    :param act_dim: columns of ``action``
    :param obs_dim: columns of ``obs``
    :param dtype: torch dtype of the floating point arrays
    :param device: torch device of every array
    :param writes_terminated: whether the kernel takes ``terminated`` as a last output (otherwise it is all False)
    """

    def __init__(
        self,
        kernel: wp.Kernel,
        params: Sequence[Any],
        num_envs: int,
        state_dim: int,
        act_dim: int,
        obs_dim: int,
        dtype: torch.dtype,
        device: torch.device,
        writes_terminated: bool = False,
    ) -> None:
        self.num_envs = num_envs
        self.state_dim = state_dim
        self.obs_dim = obs_dim
        self.dtype = dtype
        self.device = device
        self.writes_terminated = writes_terminated
        wp_device = str(device)
        scalar = wp.dtype_from_torch(dtype)

        def arrays(*shapes: tuple[int, ...]) -> list[wp.array]:
            # Stand-ins for the recording: they fix the kernel overload, the shapes and the strides; every call
            # replaces their data pointers.
            return [wp.zeros(shape, dtype=scalar, device=wp_device) for shape in shapes]

        shapes = ((num_envs, state_dim), (num_envs, act_dim), (num_envs, state_dim), (num_envs, obs_dim), (num_envs,))
        primal, adjoint = arrays(*shapes), arrays(*shapes)
        terminated = [wp.zeros(num_envs, dtype=wp.bool, device=wp_device)] if writes_terminated else []
        inputs = [primal[0], primal[1], *params]
        outputs = [*primal[2:], *terminated]
        forward = wp.launch(kernel, dim=num_envs, inputs=inputs, outputs=outputs, device=wp_device, record_cmd=True)
        backward = wp.launch(
            kernel,
            dim=num_envs,
            inputs=inputs,
            outputs=outputs,
            adj_inputs=[adjoint[0], adjoint[1], *([None] * len(params))],
            adj_outputs=[*adjoint[2:], *([None] * len(terminated))],
            adjoint=True,
            device=wp_device,
            record_cmd=True,
        )
        # Kernel argument indices of state, action, next_state, obs, reward, then terminated where the kernel takes it.
        first_output = 2 + len(params)
        indices = [0, 1, *range(first_output, first_output + 3 + len(terminated))]
        self._forward = forward
        self._forward_slots = self._descriptors(forward, indices, False, [*primal, *terminated])
        # The adjoint's terminated stays the recorded stand-in: a replay skips stores, and a bool has no adjoint.
        self._backward = backward
        self._backward_slots = self._descriptors(backward, indices[:5], False, primal)
        self._backward_slots += self._descriptors(backward, indices[:5], True, adjoint)
        self._cuda = device.type == "cuda"
        self._stream: wp.Stream | None = None
        self._stream_handle: int | None = None

    @staticmethod
    def _descriptors(launch: wp.Launch, indices: Sequence[int], adjoint: bool, arrays: Sequence[wp.array]) -> list[Any]:
        """Give ``launch`` descriptors of its own at ``indices`` and return them, to be re-pointed before each replay."""
        descriptors = []
        for index, array in zip(indices, arrays, strict=True):
            descriptor = array.__ctype__()
            launch.set_param_at_index_from_ctype(index, descriptor, adjoint=adjoint)
            descriptors.append(descriptor)
        return descriptors

    def _replay(self, launch: wp.Launch, descriptors: Sequence[Any], tensors: Sequence[torch.Tensor | None]) -> None:
        # Every descriptor is re-pointed, so that no replay can reach a tensor of an earlier call (freed by now).
        # A null pointer is Warp's "no adjoint": a gradient that autograd did not materialise counts as zero.
        for descriptor, tensor in zip(descriptors, tensors, strict=True):
            descriptor.data = 0 if tensor is None else tensor.data_ptr()
        if self._cuda:
            launch.launch(stream=self._torch_stream())
        else:
            launch.launch()

    def _torch_stream(self) -> wp.Stream:
        """Warp's wrapper of torch's current stream, made again only when that stream changes."""
        torch_stream = torch.cuda.current_stream(self.device)
        if torch_stream.cuda_stream != self._stream_handle:
            self._stream = wp.stream_from_torch(torch_stream)
            self._stream_handle = torch_stream.cuda_stream
        assert self._stream is not None
        return self._stream

    def forward(
        self, state: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """:return: next_state, obs, reward, terminated of the step from ``(state, action)``, as new tensors

        :param state: ``(num_envs, state_dim)`` contiguous state of the step's dtype and device
        :param action: ``(num_envs, act_dim)`` contiguous action of the step's dtype and device
        """
        options = {"dtype": self.dtype, "device": self.device}
        num_envs = self.num_envs
        next_state = torch.zeros(num_envs, self.state_dim, **options)
        obs = torch.zeros(num_envs, self.obs_dim, **options)
        reward = torch.zeros(num_envs, **options)
        terminated = torch.zeros(num_envs, dtype=torch.bool, device=self.device)
        tensors = (state, action, next_state, obs, reward) + (terminated,) * self.writes_terminated
        self._replay(self._forward, self._forward_slots, tensors)
        return next_state, obs, reward, terminated

    def backward(
        self,
        inputs: tuple[torch.Tensor, torch.Tensor],
        outputs: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
        grads: tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None],
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Back-propagate the gradients of a step's outputs to its inputs with the kernel's adjoint.

        :param inputs: the step's contiguous ``(state, action)``
        :param outputs: its ``(next_state, obs, reward)``, as :meth:`forward` returned them
        :param grads: the gradients of the outputs (``None``: zero)
        :return: the gradients with respect to ``state`` and ``action``, as new tensors
        """
        grad_state, grad_action = torch.zeros_like(inputs[0]), torch.zeros_like(inputs[1])
        # Autograd may hand in broadcast views (the gradient of a sum); the descriptors are recorded contiguous.
        incoming = [None if grad is None else grad.contiguous() for grad in grads]
        self._replay(self._backward, self._backward_slots, (*inputs, *outputs, grad_state, grad_action, *incoming))
        return grad_state, grad_action


def apply_step(
    env: WarpVectorEnv, state: torch.Tensor, action: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """One step of ``env`` from ``(state, action)``: :class:`WarpStepFunction` where a gradient can flow, else directly.

    Without a gradient (``torch.no_grad()``, or inputs that do not require one) the step runs as the function's
    forward would, minus the cost of an autograd node.

    :return: next_state, obs, reward, terminated
    """
    if torch.is_grad_enabled() and (state.requires_grad or action.requires_grad):
        return WarpStepFunction.apply(env, state, action)
    kernel = env.kernel_step()
    if kernel is not None:
        return kernel.forward(state.contiguous(), action.contiguous())
    persistent = env.persistent_step() if env.recompute else None
    if persistent is not None:
        return persistent.forward(state.detach(), action.detach())
    next_state, obs, reward, terminated, _ = record_step(
        env.launch_step, state.detach(), action.detach(), env.obs_dim, with_tape=False
    )
    return next_state, obs, reward, terminated


class PersistentStep(Protocol):
    """A step that runs in buffers of its own (for instance by replaying CUDA graphs), for envs with ``recompute``.

    An env hands one out from :meth:`~warp_envs.vector_env.WarpVectorEnv.persistent_step`. It takes and returns torch
    tensors only: whatever it keeps between calls is its own, so the tensors it returns are fresh (the bridge's
    contract) and the backward passes of a window may come in any order.
    """

    def forward(
        self, state: torch.Tensor, action: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """:return: next_state, obs, reward, terminated of the step from ``(state, action)``, as new tensors"""
        ...

    def backward(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        grad_next_state: torch.Tensor | None,
        grad_obs: torch.Tensor | None,
        grad_reward: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Re-run the step from ``(state, action)`` and back-propagate the outputs' gradients (``None``: zero).

        :return: the gradients with respect to ``state`` and ``action``, as new tensors
        """
        ...


def _savable(tensor: torch.Tensor) -> torch.Tensor:
    """:return: ``tensor``, or a copy where it was made under ``torch.inference_mode()`` (which cannot be saved)"""
    # A state carried over from steps run in inference mode (an evaluation, say) is such a tensor.
    return tensor.clone() if tensor.is_inference() else tensor


class WarpStepFunction(torch.autograd.Function):
    """``(state, action) -> (next_state, obs, reward, terminated)`` through a Warp env's step kernels.

    An env whose step is one kernel (:meth:`~warp_envs.vector_env.WarpVectorEnv.kernel_step`) runs it from recorded
    launches (:class:`KernelStep`): the forward pass keeps the step's inputs and outputs, the backward pass launches
    the kernel's adjoint on them. Any other env's forward pass records its kernels on a tape; the backward pass seeds
    the outputs' adjoints with the incoming gradients and replays the tape backwards. An env with ``recompute`` whose
    :meth:`~warp_envs.vector_env.WarpVectorEnv.persistent_step` returns a :class:`PersistentStep` is run by that
    object instead, in both passes. With ``recompute`` only the inputs are kept, and the backward pass runs the
    forward again first. :func:`apply_step` skips this function where no gradient can flow.
    """

    @staticmethod
    def forward(ctx, env: WarpVectorEnv, state: torch.Tensor, action: torch.Tensor):  # type: ignore[override]
        needs_grad = ctx.needs_input_grad[1] or ctx.needs_input_grad[2]
        # Gradients autograd would otherwise fill with zeros (an unused obs, say) arrive as None and cost nothing.
        ctx.set_materialize_grads(False)
        ctx.record = None
        ctx.outputs = None
        ctx.persistent = None
        ctx.env = None
        kernel = env.kernel_step()
        ctx.kernel = kernel
        if kernel is not None:
            state, action = state.detach().contiguous(), action.detach().contiguous()
            next_state, obs, reward, terminated = kernel.forward(state, action)
            if needs_grad:
                # Saved (not just kept): autograd then raises if a caller changes them in place before the backward.
                ctx.save_for_backward(_savable(state), _savable(action))
                if not env.recompute:
                    # Detached aliases, as in record_step: the outputs themselves would tie a reference cycle
                    # (output -> node -> ctx -> output) that only the garbage collector could free.
                    ctx.outputs = (next_state.detach(), obs.detach(), reward.detach())
            ctx.mark_non_differentiable(terminated)
            return next_state, obs, reward, terminated
        persistent = env.persistent_step() if env.recompute else None
        if persistent is not None:
            next_state, obs, reward, terminated = persistent.forward(state.detach(), action.detach())
        else:
            # With recompute, only the step's inputs are kept; backward re-runs the forward on a tape first.
            with_tape = needs_grad and not env.recompute
            next_state, obs, reward, terminated, record = record_step(
                env.launch_step, state.detach(), action.detach(), env.obs_dim, with_tape
            )
            ctx.record = record
        ctx.persistent = persistent
        ctx.env = env if needs_grad and env.recompute else None
        if ctx.env is not None:
            ctx.save_for_backward(_savable(state.detach()), _savable(action.detach()))
        ctx.mark_non_differentiable(terminated)
        return next_state, obs, reward, terminated

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_next_state, grad_obs, grad_reward, _grad_terminated):  # type: ignore[override]
        grads = (grad_next_state, grad_obs, grad_reward)
        kernel: KernelStep | None = ctx.kernel
        if kernel is not None:
            state, action = ctx.saved_tensors
            outputs = ctx.outputs
            if outputs is None:
                outputs = kernel.forward(state, action)[:3]
            grad_state, grad_action = kernel.backward((state, action), outputs, grads)
            return None, grad_state, grad_action
        record: StepRecord | None = ctx.record
        if ctx.env is not None:
            state, action = ctx.saved_tensors
            if ctx.persistent is not None:
                grad_state, grad_action = ctx.persistent.backward(state, action, *grads)
                return None, grad_state, grad_action
            record = record_step(ctx.env.launch_step, state, action, ctx.env.obs_dim, with_tape=True)[-1]
        if record is None or record.tape is None:
            raise RuntimeError("this env step was run without a tape: its gradient was not recorded")
        # Zeroed first, so that a second backward through a retained graph does not accumulate onto the first.
        # The tape is not freed by this backward pass: it lives as long as the autograd node that holds ctx, i.e. as
        # long as any tensor of the window's graph is still referenced (the env's carried state, an output or a loss
        # someone kept), with or without retain_graph.
        with warp_on_torch_stream(record.input_grads[0].device):
            record.tape.zero()
            for buffer, incoming in zip(record.output_grads, grads, strict=True):
                if incoming is None:
                    buffer.zero_()
                else:
                    buffer.copy_(incoming)
            record.tape.backward()
        grad_state, grad_action = (grad.clone() for grad in record.input_grads)
        return None, grad_state, grad_action
