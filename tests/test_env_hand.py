"""WarpHandReorient-v0: gradients against finite differences (in the air and with the cube held), stability, API.

The finite differences are float32 central differences, all components in one batch (env 0 unperturbed, envs
2k+1 / 2k+2 with action component k of the window's first ``perturbed_steps`` steps moved by +eps / -eps). The
differentiated scalar is the window's return plus a fixed random weighting of the final state, so that the hand's
joints count in the air, where the reward sees only the cube.

Through the grip a finite difference is a reference for one step only: over more steps the return has kinks
(contacts opening and closing, stick-slip) that float32 differences cannot step over. Multi-step windows through the
grip are checked instead by the chain rule: a window's gradient must be its steps' gradients composed.
"""

from __future__ import annotations

import importlib.util

import gymnasium
import numpy as np
import pytest
import torch
import warp as wp

pytest.importorskip("newton")
if importlib.util.find_spec("gymnasium_robotics") is None:  # located, not imported (its __init__ needs PettingZoo)
    pytest.skip("the Shadow Hand model ships with gymnasium-robotics (the manipulation extra)", allow_module_level=True)

from gymnasium.utils.env_checker import check_env  # noqa: E402

import warp_envs  # noqa: E402,F401  (registers the envs)
from warp_envs import is_differentiable_env, make_vector_env  # noqa: E402
from warp_envs.locomotion.base import FeatherstoneStepper, LocomotionVectorEnv  # noqa: E402
from warp_envs.manipulation.hand_reorient import ACTUATORS, COUPLED, HAND_JOINTS, HandReorientVectorEnv  # noqa: E402

DOFS = len(HAND_JOINTS)
CUBE_Z = DOFS + 2


def hand_state(env: HandReorientVectorEnv, cube_height: float | None = None, settle: int = 0) -> torch.Tensor:
    """The start pose, the cube upright and its goal a half turn about x away (far from the success bonus's step); the
    cube ``cube_height`` above the palm, or left in it for ``settle`` passive steps (holding it: contacts active)."""
    env.reset(seed=0)
    state = env.get_state()[:1].clone()
    state[0, DOFS + 3 : DOFS + 7] = torch.tensor([0.0, 0.0, 0.0, 1.0])
    state[0, -4:] = torch.tensor([1.0, 0.0, 0.0, 0.0])
    if cube_height is not None:
        state[0, CUBE_Z] += cube_height
    single = HandReorientVectorEnv(num_envs=1, stochastic_init=False, max_episode_steps=None, autoreset=False)
    single.reset(seed=0)
    single.set_state(state)
    with torch.no_grad():
        for _ in range(settle):
            single.step(torch.zeros(1, single.act_dim))
    return single.get_state()[0].clone()


def final_state_weights(env: HandReorientVectorEnv, cube_only: bool = False) -> torch.Tensor:
    """A fixed random weighting of the final state: positions, and a tenth of that on velocities; with ``cube_only``
    the cube's columns alone (the cube moves only through the contacts, so that its part checks them alone)."""
    n = env.coord_count + env.dof_count
    weights = torch.zeros(env.state_dim)
    weights[:n] = torch.rand(n, generator=torch.Generator().manual_seed(1))
    weights[env.coord_count :] *= 0.1
    if cube_only:
        cube = torch.zeros(env.state_dim)
        cube[DOFS : DOFS + 7] = 1.0
        cube[env.coord_count + DOFS : env.coord_count + DOFS + 6] = 1.0
        weights *= cube
    return weights


def window_derivatives(
    state0: torch.Tensor, actions: torch.Tensor, perturbed_steps: int, eps: float, cube_only: bool = False, **env_options
):
    """Autograd and central-difference derivatives of ``return + w . final_state`` over the first steps' actions.

    :param cube_only: weight the cube's final state only (:func:`final_state_weights`)
    :return: autograd and finite-difference ``(perturbed_steps, act_dim)``, and the final states of the batch
    """
    horizon, act_dim = actions.shape
    components = perturbed_steps * act_dim
    num_envs = 2 * components + 1
    env = HandReorientVectorEnv(
        num_envs=num_envs, max_episode_steps=None, autoreset=False, stochastic_init=False, **env_options
    )
    env.reset(seed=0)
    env.set_state(state0.expand(num_envs, -1).contiguous())
    offsets = torch.zeros(horizon, num_envs, act_dim)
    for k in range(components):
        t, j = divmod(k, act_dim)
        offsets[t, 2 * k + 1, j] = eps
        offsets[t, 2 * k + 2, j] = -eps
    weights = final_state_weights(env, cube_only)
    controls = actions.clone().requires_grad_(True)
    total = torch.zeros(num_envs)
    for t in range(horizon):
        _, reward, terminated, truncated, _ = env.step((controls[t].expand(num_envs, -1) + offsets[t]).contiguous())
        assert not bool((terminated | truncated).any()), "the window must not end"
        total = total + reward
    final = env.get_state()
    total = total + final @ weights
    total[0].backward()
    values = total.detach().double()
    fd = (values[1::2] - values[2::2]) / (2 * eps)
    return controls.grad[:perturbed_steps].double(), fd.reshape(perturbed_steps, act_dim), final.detach()


def relative_error(autograd: torch.Tensor, fd: torch.Tensor) -> tuple[float, float]:
    """:return: max |autograd - fd| / max |fd| and the cosine between them"""
    error = float((autograd - fd).abs().max() / fd.abs().max().clamp_min(1e-12))
    cosine = float((autograd * fd).sum() / (autograd.norm() * fd.norm()).clamp_min(1e-30))
    return error, cosine


def random_actions(horizon: int, seed: int = 0) -> torch.Tensor:
    return (torch.rand(horizon, len(ACTUATORS), generator=torch.Generator().manual_seed(seed)) * 2 - 1) * 0.5


@pytest.mark.parametrize("options", [{}, {"graph_capture": False, "recompute": False}], ids=["graphs", "tapes"])
def test_window_gradients_match_finite_differences_in_the_air(options):
    """The hand moving, the cube 20 cm above it in free fall: the drives, limits and articulation."""
    state0 = hand_state(HandReorientVectorEnv(num_envs=1), cube_height=0.2)
    ad, fd, final = window_derivatives(state0, random_actions(4), perturbed_steps=2, eps=1e-2, **options)
    assert float(final[:, CUBE_Z].min()) > 0.2, "the cube must stay clear of the hand"
    error, cosine = relative_error(ad, fd)
    assert error < 5e-3 and cosine > 0.9999, f"relative error {error:.2e}, cosine {cosine:.7f}"


#: held starts: (passive steps after the cube is placed in the palm, seed of the window's actions)
HELD_STARTS = [(20, 2), (30, 1), (45, 0)]
#: one step through the grip: eps 3e-3 sits between float32's noise, whose error grows as 1 / eps (at (30, 1): 1.1e-2
#: at 1e-3, 2.4e-2 at 3e-4, 8.9e-2 at 1e-4), and the grip's kinks (4.2e-2 at 1e-2)
HELD_EPS = 3e-3
#: measured (CPU) at the three starts: relative error 3.5e-2, 3.7e-3, 1.1e-2, cosine > 0.99976. With the gradient 20 %
#: too large the error is ~0.2; with the contact forces left off the tape 0.28-0.35
HELD_RTOL, HELD_MIN_COSINE = 5e-2, 0.9995
#: the cube's part alone, which only the contacts move: 0.12, 1.2e-2, 3.3e-2, cosine > 0.9953. Autograd takes each
#: step's contact points and normals as detected, fixed for the step; between the cube's box and the hand's capsules
#: and palm they move with the bodies, which the finite difference sees (docs/manipulation.md). Without the contact
#: forces on the tape the cosine is -0.25 to 0.19.
CUBE_RTOL, CUBE_MIN_COSINE = 0.2, 0.99


def held_derivatives(settle: int, seed: int, cube_only: bool = False):
    state0 = hand_state(HandReorientVectorEnv(num_envs=1), settle=settle)
    ad, fd, final = window_derivatives(
        state0, random_actions(1, seed=seed), perturbed_steps=1, eps=HELD_EPS, cube_only=cube_only
    )
    rest_z = HandReorientVectorEnv.cube_rest[2]
    assert float((final[:, CUBE_Z] - rest_z).abs().max()) < 0.01, "the cube must stay in the palm"
    return ad, fd


@pytest.mark.parametrize("settle, seed", HELD_STARTS)
def test_one_step_gradients_match_finite_differences_with_the_cube_held(settle, seed):
    """The cube resting in the palm under the fingers: dR/du through the penalty contacts, for one control step."""
    ad, fd = held_derivatives(settle, seed)
    error, cosine = relative_error(ad, fd)
    assert error < HELD_RTOL and cosine > HELD_MIN_COSINE, f"relative error {error:.2e}, cosine {cosine:.7f}"
    ad, fd = held_derivatives(settle, seed, cube_only=True)
    assert float(fd.abs().max()) > 0.1, "the cube must depend on the actions through the contacts"
    error, cosine = relative_error(ad, fd)
    assert error < CUBE_RTOL and cosine > CUBE_MIN_COSINE, f"cube: relative error {error:.2e}, cosine {cosine:.7f}"


def test_finite_differences_catch_contact_forces_left_off_the_tape(monkeypatch):
    """Newton's contact forces recorded without their adjoint (the forward unchanged): the held check must fail."""
    launch = wp.launch

    def contacts_off_the_tape(*args, **kwargs):
        kernel = kwargs.get("kernel", args[0] if args else None)
        if getattr(kernel, "key", None) == "eval_body_contact":
            kwargs["record_tape"] = False
        return launch(*args, **kwargs)

    monkeypatch.setattr(wp, "launch", contacts_off_the_tape)
    error, _ = relative_error(*held_derivatives(*HELD_STARTS[1]))
    assert error > 2 * HELD_RTOL, f"without the contacts' adjoint the relative error was only {error:.2e}"
    _, cosine = relative_error(*held_derivatives(*HELD_STARTS[1], cube_only=True))
    assert cosine < CUBE_MIN_COSINE, f"without the contacts' adjoint the cube's cosine was {cosine:.4f}"


def composed_window_gradients(state0: torch.Tensor, actions: torch.Tensor, **env_options):
    """dR/du of a window, taped whole, and composed by the chain rule from its first step and the rest.

    The rest runs from the first step's state in an env of its own, so that nothing the first step recorded is touched
    after it: ``lambda = d(rest of the return + w . final state) / d s1``, then ``d(r0 + lambda . s1) / du0``.

    :return: the whole window's and the composed ``(horizon, act_dim)`` gradients
    """

    def make() -> HandReorientVectorEnv:
        return HandReorientVectorEnv(num_envs=1, max_episode_steps=None, autoreset=False, stochastic_init=False, **env_options)

    def window_return(env: HandReorientVectorEnv, state: torch.Tensor, controls: torch.Tensor) -> torch.Tensor:
        env.reset(seed=0)
        env.set_state(state)
        total = torch.zeros(1)
        for t in range(controls.shape[0]):
            _, reward, terminated, truncated, _ = env.step(controls[t][None])
            assert not bool((terminated | truncated).any()), "the window must not end"
            total = total + reward
        return total[0] + env.get_state()[0] @ final_state_weights(env)

    controls = actions.clone().requires_grad_(True)
    window_return(make(), state0[None], controls).backward()
    first_env = make()
    first_env.reset(seed=0)
    first_env.set_state(state0[None])
    first = actions[:1].clone().requires_grad_(True)
    _, reward, _, _, _ = first_env.step(first)
    state1 = first_env.get_state()
    start = state1.detach().clone().requires_grad_(True)
    later = actions[1:].clone().requires_grad_(True)
    costate, later_grad = torch.autograd.grad(window_return(make(), start, later), (start, later))
    (reward[0] + (state1 * costate).sum()).backward()
    return controls.grad, torch.cat((first.grad, later_grad))


@pytest.mark.parametrize("options", [{}, {"graph_capture": False, "recompute": False}], ids=["graphs", "tapes"])
def test_a_held_windows_gradient_is_its_steps_gradients_composed(options):
    """Four steps through the grip, where no finite difference is a reference (the first action's derivative against
    central differences: relative errors 0.11-1.3 and cosines down to -0.13 over nine held starts), but the chain rule
    is, exactly: with each step's gradient checked above, the window's is their composition."""
    state0 = hand_state(HandReorientVectorEnv(num_envs=1), settle=HELD_STARTS[1][0])
    whole, composed = composed_window_gradients(state0, random_actions(4, seed=HELD_STARTS[1][1]), **options)
    assert float(whole[0].abs().max()) > 0.1
    torch.testing.assert_close(whole, composed, rtol=1e-5, atol=1e-6)


def test_the_composition_catches_contacts_shared_across_recorded_steps(monkeypatch):
    """The tape keeps references: recorded steps sharing one contacts buffer give a whole-window gradient in which each
    step's backward sees the last step's contacts; the composed one does not (measured: 4.6 % apart)."""
    fresh_buffers = LocomotionVectorEnv.recorded_step_buffers

    def shared_contacts(self):
        buffers = fresh_buffers(self)
        buffers.contacts = self._scratch_contacts
        return buffers

    monkeypatch.setattr(LocomotionVectorEnv, "recorded_step_buffers", shared_contacts)
    state0 = hand_state(HandReorientVectorEnv(num_envs=1), settle=HELD_STARTS[1][0])
    whole, composed = composed_window_gradients(
        state0, random_actions(4, seed=HELD_STARTS[1][1]), graph_capture=False, recompute=False
    )
    assert float((whole - composed).abs().max()) > 1e-2 * float(composed.abs().max())


def test_finite_differences_catch_shared_featherstone_buffers(monkeypatch):
    """Reusing Featherstone's mass-matrix buffers across recorded substeps corrupts dR/du; the air check must see it."""
    original = FeatherstoneStepper.fresh_buffers
    shared: dict[int, object] = {}

    def one_set_for_all_substeps(self):
        return shared.setdefault(id(self), original(self))

    monkeypatch.setattr(FeatherstoneStepper, "fresh_buffers", one_set_for_all_substeps)
    state0 = hand_state(HandReorientVectorEnv(num_envs=1), cube_height=0.2)
    ad, fd, _ = window_derivatives(state0, random_actions(4), perturbed_steps=2, eps=1e-2)
    error, _ = relative_error(ad, fd)
    assert error > 2 * 5e-3, f"shared buffers gave a relative error of only {error:.2e}"


def test_the_cube_rests_in_the_palm_and_a_dropped_cube_ends_the_episode():
    env = HandReorientVectorEnv(num_envs=2, stochastic_init=False, max_episode_steps=None)
    env.reset(seed=0)
    state = env.get_state().clone()
    # env 1: the cube beside the palm, where nothing holds it
    state[1, DOFS] += 0.15
    env.set_state(state)
    ended = torch.zeros(2, dtype=torch.bool)
    with torch.no_grad():
        for _ in range(60):
            _, reward, terminated, _, _ = env.step(torch.zeros(2, env.act_dim))
            ended |= terminated
            assert torch.isfinite(reward).all()
    assert not bool(ended[0]), "a cube in the palm under zero action must stay there"
    assert bool(ended[1]), "a cube off the palm falls and ends its episode"
    assert abs(float(env.get_state()[0, CUBE_Z]) - env.cube_rest[2]) < 0.005


def test_reward_success_bonus_and_observation_layout():
    env = HandReorientVectorEnv(num_envs=2, stochastic_init=False, max_episode_steps=None)
    env.reset(seed=0)
    state = env.get_state().clone()
    identity = torch.tensor([0.0, 0.0, 0.0, 1.0])
    state[:, DOFS + 3 : DOFS + 7] = identity
    # env 0 has reached its goal; env 1's goal is a quarter turn about z away
    state[0, -4:] = identity
    state[1, -4:] = torch.tensor([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    obs = env.observe(state)
    torch.testing.assert_close(env.rotation_error(state), torch.tensor([0.0, np.pi / 2]), atol=1e-5, rtol=0)
    torch.testing.assert_close(obs[:, 2 * DOFS + 13 : 2 * DOFS + 17], state[:, -4:])
    assert float(obs[:, :DOFS].abs().max()) <= 1.0 + 1e-6, "joint positions are scaled to [-1, 1]"
    env.set_state(state)
    with torch.no_grad():
        _, reward, terminated, _, _ = env.step(torch.zeros(2, env.act_dim))
    assert terminated.tolist() == [True, False], "reaching the goal ends the episode"
    assert float(reward[0]) > 250.0 and 0.0 < float(reward[1]) < 1.0 / (np.pi / 2 - 0.05)


def test_spaces_protocol_seeding_and_check_env():
    env = make_vector_env("WarpHandReorient-v0", 4)
    assert is_differentiable_env(env)
    assert env.single_observation_space.shape == (89,) and env.single_action_space.shape == (20,)
    assert env.state_dim == 85 == len(env.state_names) and env.max_episode_steps == 600
    first, _ = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    torch.testing.assert_close(first, again, rtol=0, atol=0)
    goals = env.get_state()[:, -4:].clone()
    torch.testing.assert_close(goals.norm(dim=-1), torch.ones(4))
    assert goals.std(dim=0).max() > 0.1, "every episode draws its own goal"
    actions = torch.full((4, env.act_dim), 0.3)
    with torch.no_grad():
        _, _, terminated, _, _ = env.step(actions)
    state = env.get_state()
    kept = ~terminated
    torch.testing.assert_close(state[kept, -4:], goals[kept], rtol=0, atol=0)  # a step carries the goal over
    torch.testing.assert_close(state[kept, -24:-4], actions[kept])  # and stores the action before it
    single = gymnasium.make("WarpHandReorient-v0")
    assert single.spec.max_episode_steps == 600
    check_env(single.unwrapped, skip_render_check=True)
    with pytest.raises(ValueError, match="contact_ke"):
        HandReorientVectorEnv(num_envs=1, contact_ke=float("nan"))


def _random_steps(num_envs: int, steps: int) -> tuple[int, float]:
    """:return: the episodes ended, and the largest rotation of a cube away from its start in the run [rad]"""
    env = make_vector_env("WarpHandReorient-v0", num_envs)
    env.reset(seed=0)
    start = env.get_state()[:, DOFS + 3 : DOFS + 7].clone()
    turned = 0.0
    generator = torch.Generator().manual_seed(0)
    finished = 0
    with torch.no_grad():
        for t in range(steps):
            obs, reward, terminated, truncated, info = env.step(torch.rand(num_envs, env.act_dim, generator=generator) * 2 - 1)
            assert torch.isfinite(obs).all() and torch.isfinite(reward).all(), f"non-finite at step {t}"
            assert torch.isfinite(env.get_state()).all()
            finished += int((terminated | truncated).sum())
            if finished == 0:
                cube = env.get_state()[:, DOFS + 3 : DOFS + 7]
                turned = max(turned, float(2 * torch.acos((cube * start).sum(-1).abs().clamp(max=1.0)).max()))
    return finished, turned


def test_random_steps_stay_finite():
    _, turned = _random_steps(8, 100)
    assert turned > 0.1, f"random finger motions should turn some cube (largest rotation {turned:.3f} rad)"


@pytest.mark.slow
def test_1000_random_steps_at_64_envs_stay_finite():
    finished, _ = _random_steps(64, 1000)
    assert finished > 64, "random actions should drop cubes (or time out) within 1000 steps"


def test_a_missing_gymnasium_robotics_says_how_to_install_it(monkeypatch):
    from warp_envs.manipulation import hand_reorient

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        hand_reorient.importlib.util,
        "find_spec",
        lambda name, *args: None if name == "gymnasium_robotics" else real_find_spec(name, *args),
    )
    with pytest.raises(ImportError, match=r"sb3-rpo\[manipulation\]"):
        HandReorientVectorEnv(num_envs=1)


def test_actions_are_joint_targets_over_the_control_ranges():
    """A constant action holds each finger joint at ``low + (a + 1) / 2 (high - low)``; a distal joint follows the
    target of its middle joint (the tendon coupling)."""
    env = HandReorientVectorEnv(num_envs=1, stochastic_init=False, max_episode_steps=None, autoreset=False)
    env.reset(seed=0)
    state = env.get_state().clone()
    state[0, CUBE_Z] += 0.5  # the cube out of the way
    env.set_state(state)
    action = torch.linspace(-0.8, 0.8, env.act_dim)
    with torch.no_grad():
        for _ in range(240):
            env.step(action[None])
    joints = env.get_state()[0, :DOFS]
    low, high = env._joint_low, env._joint_high
    for dof, name in enumerate(HAND_JOINTS):
        driver = ACTUATORS.index(COUPLED.get(name, name))
        target = low[dof] + 0.5 * (float(action[driver]) + 1.0) * (high[dof] - low[dof])
        tolerance = 0.1 if name.startswith("WR") else 0.03  # the wrist carries the hand's weight
        assert abs(float(joints[dof]) - target) < tolerance, f"{name}: {float(joints[dof]):.3f} against target {target:.3f}"
