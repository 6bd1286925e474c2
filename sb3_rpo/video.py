"""Clips of a policy: frames from an env's ``render_mode="rgb_array"``, written as GIF files or logged to TensorBoard.

- :func:`record_frames` runs a model on a numpy env (``gymnasium.make(id, render_mode="rgb_array")``) and keeps its frames;
- :func:`write_gif` writes frames as an animated GIF (Pillow), optionally scaled down and subsampled;
- :class:`VideoRecorderCallback` logs a clip of the current policy to TensorBoard every ``every_steps`` env steps.

Needs the ``render`` extra (``pip install 'sb3-rpo[render]'``).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import TensorBoardOutputFormat


def record_frames(
    model: Any, env: gymnasium.Env, n_steps: int, deterministic: bool = True, seed: int | None = None
) -> tuple[np.ndarray, list[float]]:
    """Run ``model`` on ``env`` for ``n_steps`` steps and keep a frame of every state (the first one included).

    An episode that ends is reset and recording goes on, so a clip may hold several episodes.

    :param model: anything with SB3's ``predict(obs, deterministic=...)`` (RPO, SHAC, PPO)
    :param env: a numpy Gymnasium env made with ``render_mode="rgb_array"``
    :param n_steps: number of steps (the clip has ``n_steps + 1`` frames)
    :param deterministic: whether the policy's mean action is taken
    :param seed: seed of the first reset
    :return: the ``(n_steps + 1, H, W, 3)`` uint8 frames and the returns of the episodes that ended
    """
    if n_steps < 1:
        raise ValueError(f"n_steps must be positive, got {n_steps}")
    if getattr(env, "render_mode", None) != "rgb_array":
        raise ValueError(f"record_frames needs an env made with render_mode='rgb_array', got {env.render_mode!r}")
    obs, _ = env.reset(seed=seed)
    frames = [env.render()]
    returns: list[float] = []
    episode_return = 0.0
    for _ in range(n_steps):
        action, _ = model.predict(obs, deterministic=deterministic)
        obs, reward, terminated, truncated, _ = env.step(action)
        episode_return += float(reward)
        frames.append(env.render())
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()
    return np.stack(frames), returns


def gif_bytes(frames: np.ndarray, fps: float, width: int | None = None, every: int = 1) -> bytes:
    """:return: ``frames`` (``(T, H, W, 3)`` uint8) as an animated GIF that loops, every ``every``-th frame at
    ``fps / every`` frames per second, scaled to ``width`` pixels (keeping the aspect ratio) when given"""
    from PIL import Image

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be a (T, H, W, 3) uint8 array, got shape {frames.shape} and dtype {frames.dtype}")
    if every < 1 or fps <= 0:
        raise ValueError(f"every must be positive and fps above 0, got every={every}, fps={fps}")
    images = [Image.fromarray(frame) for frame in frames[::every]]
    if width is not None and width != images[0].width:
        height = max(1, round(images[0].height * width / images[0].width))
        images = [image.resize((width, height), Image.LANCZOS) for image in images]
    # An adaptive palette without dithering: dithered sky and floor gradients make a GIF several times larger.
    images = [image.quantize(colors=128, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE) for image in images]
    buffer = io.BytesIO()
    # GIF durations are in milliseconds, rounded to 10 ms by most viewers
    duration = max(20, round(1000.0 * every / fps))
    images[0].save(buffer, format="GIF", save_all=True, append_images=images[1:], duration=duration, loop=0, optimize=True)
    return buffer.getvalue()


def write_gif(path: str | Path, frames: np.ndarray, fps: float, width: int | None = None, every: int = 1) -> Path:
    """Write ``frames`` as an animated GIF (see :func:`gif_bytes`).

    :param path: the file to write (its folder is created)
    :param frames: ``(T, H, W, 3)`` uint8 frames
    :param fps: frame rate of ``frames``
    :param width: width of the GIF in pixels; ``None`` keeps the frames' width
    :param every: keep every ``every``-th frame
    :return: the path written
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(gif_bytes(frames, fps, width, every))
    return path


class VideoRecorderCallback(BaseCallback):
    """Every ``every_steps`` env steps, record a clip of the current policy on a separate env and log it to TensorBoard.

    The clip is logged as TensorBoard's animated image (the format of ``SummaryWriter.add_video``, written here without
    moviepy), under ``tag``; with ``folder`` each clip is also written there as ``<tag>_<steps>.gif``. It is recorded
    on its own env, so training is untouched. Use it with ``tensorboard_log=...`` on the model; without a TensorBoard
    output only the files are written.

    :param env: a numpy env made with ``render_mode="rgb_array"``, or an env id (made so, with ``width`` and ``height``
        for the robots)
    :param every_steps: env steps (all training envs together) between clips; a clip is also made at the first call
    :param n_steps: steps per clip
    :param deterministic: whether the policy's mean action is taken
    :param tag: TensorBoard tag of the clip
    :param fps: frame rate of the clip; ``None`` for the env's ``metadata["render_fps"]``
    :param gif_width: width of the logged clip in pixels (smaller clips keep event files small); ``None`` keeps the frames'
    :param frame_every: keep every ``frame_every``-th frame
    :param folder: optional folder where each clip is also written as a GIF file
    :param seed: seed of each clip's first reset (the same start state every time), ``None`` for fresh ones
    :param width: frame width for an env id of a robot (the classic envs are drawn at Gymnasium's size)
    :param height: frame height for an env id of a robot
    :param verbose: 1 prints a line per clip
    """

    def __init__(
        self,
        env: gymnasium.Env | str,
        every_steps: int,
        n_steps: int = 200,
        deterministic: bool = True,
        tag: str = "trajectory/video",
        fps: float | None = None,
        gif_width: int | None = 240,
        frame_every: int = 1,
        folder: str | Path | None = None,
        seed: int | None = 0,
        width: int | None = None,
        height: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if every_steps < 1 or n_steps < 1:
            raise ValueError(f"every_steps and n_steps must be positive, got {every_steps} and {n_steps}")
        if isinstance(env, str):
            size = {key: value for key, value in (("width", width), ("height", height)) if value is not None}
            env = gymnasium.make(env, render_mode="rgb_array", **size)
        if getattr(env, "render_mode", None) != "rgb_array":
            raise ValueError(f"VideoRecorderCallback needs an env made with render_mode='rgb_array', got {env.render_mode!r}")
        self.video_env = env
        self.every_steps = int(every_steps)
        self.n_steps = int(n_steps)
        self.deterministic = deterministic
        self.tag = tag
        self.fps = float(fps if fps is not None else env.metadata.get("render_fps", 30))
        self.gif_width = gif_width
        self.frame_every = int(frame_every)
        self.folder = None if folder is None else Path(folder)
        self.seed = seed
        self._next_clip = 0
        #: ``(env steps, returns of the episodes that ended in the clip)`` of every clip made
        self.clips: list[tuple[int, list[float]]] = []

    def _on_step(self) -> bool:
        if self.num_timesteps >= self._next_clip:
            self.record()
            self._next_clip = self.num_timesteps + self.every_steps
        return True

    def record(self) -> bytes:
        """Record, log and (with ``folder``) write one clip now. :return: the clip as GIF bytes"""
        frames, returns = record_frames(self.model, self.video_env, self.n_steps, self.deterministic, self.seed)
        data = gif_bytes(frames, self.fps, self.gif_width, self.frame_every)
        height, width = _gif_size(data)
        for output in self.logger.output_formats:
            if isinstance(output, TensorBoardOutputFormat):
                _log_gif(output, self.tag, data, height, width, self.num_timesteps)
        if self.folder is not None:
            self.folder.mkdir(parents=True, exist_ok=True)
            (self.folder / f"{self.tag.replace('/', '_')}_{self.num_timesteps}.gif").write_bytes(data)
        self.clips.append((self.num_timesteps, returns))
        if self.verbose:
            print(f"clip at {self.num_timesteps} env steps: {len(frames)} frames, {len(data) / 1024:.0f} kB")
        return data

    def _on_training_end(self) -> None:
        self.video_env.close()


def _gif_size(data: bytes) -> tuple[int, int]:
    # a GIF's logical screen: width and height, little-endian, after the 6-byte signature
    return int.from_bytes(data[8:10], "little"), int.from_bytes(data[6:8], "little")


def _log_gif(output: TensorBoardOutputFormat, tag: str, data: bytes, height: int, width: int, step: int) -> None:
    from tensorboard.compat.proto.summary_pb2 import Summary

    image = Summary.Image(height=height, width=width, colorspace=3, encoded_image_string=data)
    output.writer._get_file_writer().add_summary(Summary(value=[Summary.Value(tag=tag, image=image)]), step)
    output.writer.flush()
