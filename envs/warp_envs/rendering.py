"""Drawing the envs from their state: Gymnasium's classic-control renderers and MuJoCo's offscreen renderer.

Nothing here touches a simulation: every renderer takes one env's state as a numpy row (a copy of
:meth:`~warp_envs.WarpVectorEnv.get_state`) and returns an ``(height, width, 3)`` ``uint8`` frame.

- The classic envs are drawn by Gymnasium's own ``Pendulum-v1``, ``CartPole-v1`` and ``Acrobot-v1`` renderers
  (pygame), driven by setting their ``state``: our states use the same columns and conventions.
- The robots are drawn by MuJoCo's offscreen renderer from the model file the env loads (an MJCF file, or the
  quadruped's URDF), with ``joint_q`` mapped to MuJoCo's ``qpos`` and a camera that follows the robot from the side.
  Without a display MuJoCo renders through EGL (``MUJOCO_GL=egl``, Mesa's software rasteriser on a machine without
  a GPU: Debian's ``libegl1 libegl-mesa0 libgl1-mesa-dri``); ``MUJOCO_GL=osmesa`` (``libosmesa6``) works too.

Both libraries are the optional ``render`` extra (``pip install 'sb3-rpo[render]'``); they are imported only when
an env is made with a ``render_mode``.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Callable
from typing import Any

import numpy as np

#: render modes every env supports (``"human"`` needs a display)
RENDER_MODES = ("rgb_array", "human")

_INSTALL_HINT = "pip install 'sb3-rpo[render]'"


class RenderingUnavailableError(ImportError):
    """A render mode was asked for but a library it needs is missing; the message says what to install."""


def has_display() -> bool:
    """:return: whether a window can be opened (an X11 or Wayland display on Linux; assumed elsewhere)"""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


#: what each backend draws, for the error when it is missing
_BACKENDS = {"pygame": "the classic envs (Gymnasium draws them with pygame)", "mujoco": "the robots (MuJoCo's renderer)"}


def check_render_mode(render_mode: str | None, owner: str, backend: str) -> None:
    """Raise a clear error for a render mode this package cannot honour here, before any env is built.

    :param render_mode: ``None``, ``"rgb_array"`` or ``"human"``
    :param owner: the env's name, for the message
    :param backend: the library that draws the env, ``"pygame"`` or ``"mujoco"``
    :raises ValueError: for an unknown mode, or ``"human"`` without a display
    :raises RenderingUnavailableError: when ``backend`` is not installed
    """
    if render_mode is None:
        return
    if render_mode not in RENDER_MODES:
        raise ValueError(f"{owner}: render_mode must be None or one of {RENDER_MODES}, got {render_mode!r}")
    if importlib.util.find_spec(backend) is None:
        raise RenderingUnavailableError(
            f"{owner}: render_mode={render_mode!r} needs {backend}, which draws {_BACKENDS[backend]}: {_INSTALL_HINT}"
        )
    if render_mode == "human" and not has_display():
        raise ValueError(
            f"{owner}: render_mode='human' needs a display (DISPLAY or WAYLAND_DISPLAY is not set); "
            "use render_mode='rgb_array' to get frames, e.g. for a video"
        )


def import_pygame() -> Any:
    """:return: the ``pygame`` module, imported quietly and headless where there is no display"""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    if not has_display():
        # pygame's video subsystem needs a driver even to draw off screen
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    try:
        import pygame
    except ImportError as error:
        raise RenderingUnavailableError(
            f"rendering the classic envs needs pygame (Gymnasium draws them with it): {_INSTALL_HINT}"
        ) from error
    return pygame


def import_mujoco() -> Any:
    """:return: the ``mujoco`` module, with an offscreen OpenGL backend chosen where there is no display"""
    if not has_display():
        os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        import mujoco
    except ImportError as error:
        raise RenderingUnavailableError(f"rendering the robots needs MuJoCo's renderer: {_INSTALL_HINT}") from error
    return mujoco


# --------------------------------------------------------------------------------------------------
# Classic envs: Gymnasium's renderers
# --------------------------------------------------------------------------------------------------
class GymnasiumRenderer:
    """One of Gymnasium's classic-control envs, used only to draw: its ``state`` is set, then ``render()`` is called.

    :param env: a Gymnasium classic-control env made with the wanted ``render_mode`` (never stepped)
    :param to_gym_state: maps one row of our state (float64) to the Gymnasium env's ``state``
    :param set_action: optional, tells the env the last action (Pendulum draws the torque as an arrow)
    """

    def __init__(
        self,
        env: Any,
        to_gym_state: Callable[[np.ndarray], np.ndarray],
        set_action: Callable[[Any, np.ndarray | None], None] | None = None,
    ) -> None:
        self.env = env
        self.to_gym_state = to_gym_state
        self.set_action = set_action

    def draw(self, state: np.ndarray, action: np.ndarray | None = None) -> np.ndarray | None:
        """:return: the frame of ``state`` (``None`` in ``"human"`` mode, where it is shown in a window)"""
        self.env.state = self.to_gym_state(np.asarray(state, dtype=np.float64))
        if self.set_action is not None:
            self.set_action(self.env, action)
        frame = self.env.render()
        return None if frame is None else np.ascontiguousarray(frame, dtype=np.uint8)

    def close(self) -> None:
        self.env.close()


def gymnasium_renderer(name: str, render_mode: str, **attributes: Any) -> Any:
    """:return: Gymnasium's classic-control env class ``name``, made with ``render_mode``, ``attributes`` set on it"""
    import_pygame()
    from gymnasium.envs import classic_control

    env = getattr(classic_control, name)(render_mode=render_mode)
    for key, value in attributes.items():
        setattr(env, key, value)
    return env


# --------------------------------------------------------------------------------------------------
# Robots: MuJoCo's offscreen renderer
# --------------------------------------------------------------------------------------------------
class MujocoRenderer:
    """MuJoCo's offscreen renderer over one robot's model, posed from ``qpos`` and followed by a side camera.

    Only kinematics is run (``mj_kinematics``): MuJoCo never simulates here, it only draws the pose it is given.
    Shadows and reflections are off: with Mesa's software rasteriser they cost ~6x the rest of a frame.

    :param spec: the robot's ``mujoco.MjSpec`` (a floor is added when it has none)
    :param width: frame width in pixels
    :param height: frame height in pixels
    :param track_body: name of the body the camera follows (its x and y; the camera height stays fixed)
    :param distance: camera distance from the tracked point (m)
    :param elevation: camera elevation (degrees, negative: looking down)
    :param azimuth: camera azimuth (degrees; 90 looks along +y, so +x runs to the right of the frame)
    :param lookat_height: height (m) of the point the camera looks at
    """

    def __init__(
        self,
        spec: Any,
        width: int,
        height: int,
        track_body: str,
        distance: float,
        elevation: float = -15.0,
        azimuth: float = 90.0,
        lookat_height: float = 0.5,
    ) -> None:
        mujoco = import_mujoco()
        if width < 1 or height < 1:
            raise ValueError(f"frame size must be positive, got {width}x{height}")
        self.mujoco = mujoco
        if not any(geom.type == mujoco.mjtGeom.mjGEOM_PLANE for geom in spec.geoms):
            _add_floor(spec, mujoco)
        if not spec.lights:
            # MuJoCo's headlight alone leaves a robot dark and flat
            spec.worldbody.add_light(
                pos=[0, 0, 6], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, diffuse=[0.7, 0.7, 0.7]
            )
        spec.visual.global_.offwidth = max(int(width), int(spec.visual.global_.offwidth))
        spec.visual.global_.offheight = max(int(height), int(spec.visual.global_.offheight))
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        self.width, self.height = int(width), int(height)
        self.track_body = self.model.body(track_body).id
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.distance = float(distance)
        self.camera.elevation = float(elevation)
        self.camera.azimuth = float(azimuth)
        self.lookat_height = float(lookat_height)
        self._renderer: Any = None

    def pose(self, qpos: np.ndarray) -> None:
        """Set the model's pose: ``qpos`` and the kinematics that follow from it."""
        qpos = np.asarray(qpos, dtype=np.float64)
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"qpos must have shape ({self.model.nq},), got {qpos.shape}")
        self.data.qpos[:] = qpos
        self.mujoco.mj_kinematics(self.model, self.data)

    def draw(self, qpos: np.ndarray, segmentation: bool = False) -> np.ndarray:
        """:return: the ``(height, width, 3)`` uint8 frame of ``qpos``; with ``segmentation``, MuJoCo's
        ``(height, width, 2)`` int32 map of object ids and types instead"""
        mujoco = self.mujoco
        self.pose(qpos)
        fresh = self._renderer is None
        if fresh:
            self._renderer = mujoco.Renderer(self.model, self.height, self.width)
        tracked = self.data.xpos[self.track_body]
        self.camera.lookat[:] = (tracked[0], tracked[1], self.lookat_height)
        renderer = self._renderer
        if segmentation:
            renderer.enable_segmentation_rendering()
        try:
            # A new context's first frame differs from later ones by a few levels (seen with Mesa on the Ant's
            # skybox): it is drawn twice, so that the same pose gives the same frame every time.
            for _ in range(2 if fresh else 1):
                renderer.update_scene(self.data, camera=self.camera)
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
                frame = renderer.render()
        finally:
            if segmentation:
                renderer.disable_segmentation_rendering()
        return np.array(frame, copy=True)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _add_floor(spec: Any, mujoco: Any) -> None:
    """A checkered floor, as Gymnasium's MuJoCo models have (a model loaded from URDF has none)."""
    texture = spec.add_texture(
        name="sb3_rpo_floor",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.35, 0.45, 0.55],
        rgb2=[0.2, 0.3, 0.4],
        width=100,
        height=100,
    )
    # one square per metre: the motion of a tracked robot shows against the floor
    material = spec.add_material(name="sb3_rpo_floor", texrepeat=[0.5, 0.5], texuniform=True)
    textures = list(material.textures)  # a copy: the spec takes the whole list back
    textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    material.textures = textures
    spec.worldbody.add_geom(name="sb3_rpo_floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[40, 40, 0.1], material=material.name)


def free_joint_to_mujoco(joint_q: np.ndarray) -> np.ndarray:
    """:return: ``joint_q`` of a robot with a free root (position, quaternion ``xyzw``: Newton's order), as MuJoCo's
    ``qpos`` (position, quaternion ``wxyz``), the other coordinates unchanged"""
    q = np.asarray(joint_q, dtype=np.float64)
    return np.concatenate([q[:3], q[6:7], q[3:6], q[7:]])


# --------------------------------------------------------------------------------------------------
# "human": a window that shows frames
# --------------------------------------------------------------------------------------------------
class FrameWindow:
    """A pygame window showing frames at most ``fps`` times a second (``render_mode="human"`` of the robots).

    :param title: the window's title
    :param fps: the frame rate the window is paced to
    """

    def __init__(self, title: str, fps: float) -> None:
        self.pygame = import_pygame()
        self.title = title
        self.fps = fps
        self._screen: Any = None
        self._clock: Any = None

    def show(self, frame: np.ndarray) -> None:
        pygame = self.pygame
        height, width = frame.shape[:2]
        if self._screen is None:
            pygame.display.init()
            pygame.display.set_caption(self.title)
            self._screen = pygame.display.set_mode((width, height))
            self._clock = pygame.time.Clock()
        pygame.surfarray.blit_array(self._screen, np.transpose(frame, (1, 0, 2)))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            self.pygame.display.quit()
            self._screen = None
