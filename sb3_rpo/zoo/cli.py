"""The command line ``sb3-rpo-zoo`` (``python -m sb3_rpo.zoo``): rl-zoo3's commands with the bridge in place.

rl-zoo3's commands read their arguments from ``sys.argv``, which is set for each (as rl-zoo3's own ``rl_zoo3`` command
does). The bridge goes in through rl-zoo3's public names where it has some: its algorithm tables
(:mod:`~sb3_rpo.zoo.registration`), a subclass of its ``ExperimentManager`` that hands the batched env to rl-zoo3's
``vec_env_class`` (:mod:`~sb3_rpo.zoo.experiment_manager`), and for ``--save`` a matplotlib backend
(:mod:`~sb3_rpo.zoo.savefig_backend`). Where rl-zoo3 has no hook, a name its command looks up is swapped for that
command's run (:func:`_patched`) and put back after:

- ``train``: ``rl_zoo3.train.train()`` parses the command line and constructs ``ExperimentManager`` in one function,
  with no way to name a subclass; constructing ours here would mean copying its parser of some 40 arguments, so
  ``rl_zoo3.train.ExperimentManager`` is ours for the run.
- ``enjoy`` and ``record_video``: the env's arguments (the run's saved ``env_kwargs`` and the command line's, render
  mode, seed, log folder) reach only ``create_test_env``. rl-zoo3's env hook, ``ExperimentManager.default_vec_env_cls``
  (which ``record_video`` ignores), is handed per-env constructors instead, and learning the arguments from them means
  building a numpy copy of the simulation; so ``create_test_env`` builds differentiable ids as one batched simulation
  (``record_video``, a script, looks it up in ``rl_zoo3.utils`` when it starts).
- ``record_video --gif``: ``record_video`` writes with SB3's ``VecVideoRecorder``, taken by name, which writes MP4s only;
  converting the MP4 afterwards would pass the frames through a lossy video codec, so a subclass that writes a GIF
  stands in for it.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import runpy
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

import rl_zoo3.enjoy
import rl_zoo3.train
import rl_zoo3.utils
import stable_baselines3.common.vec_env as sb3_vec_env

from sb3_rpo.zoo.enjoy import _batched_test_env, _check_trained_model, _gif_arguments, _gif_recorder
from sb3_rpo.zoo.experiment_manager import ZooExperimentManager
from sb3_rpo.zoo.registration import ZooConfigError, check_algo_env, check_env_id, is_differentiable_id, register
from warp_envs.rendering import has_display

COMMANDS = ("train", "enjoy", "record_video")
#: rl-zoo3's plot scripts, passed through (with ``--save FILE``)
PLOT_COMMANDS = ("plot_train", "all_plots", "plot_from_file")


def _peek(command: str, argv: Sequence[str]) -> argparse.Namespace:
    """The arguments the bridge needs before rl-zoo3 parses the command line (with rl-zoo3's defaults)."""
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default="ppo")
    parser.add_argument("--env", default="CartPole-v1")
    parser.add_argument("--gym-packages", nargs="+", default=[])
    if command in ("enjoy", "record_video"):
        parser.add_argument("-f", "--folder", default="rl-trained-agents")
        parser.add_argument("--exp-id", type=int, default=0)
        parser.add_argument("--load-best", action="store_true")
        parser.add_argument("--load-checkpoint", type=int)
        parser.add_argument("--load-last-checkpoint", action="store_true")
        parser.add_argument("--no-render", action="store_true")
    args, _ = parser.parse_known_args(argv)
    return args


@contextlib.contextmanager
def _patched(owner: Any, name: str, value: Any) -> Iterator[None]:
    """``owner.name`` is ``value`` within the context, and what it was again after (an error included)."""
    previous = getattr(owner, name)
    setattr(owner, name, value)
    try:
        yield
    finally:
        setattr(owner, name, previous)


@contextlib.contextmanager
def _argv(program: str, argv: Sequence[str]) -> Iterator[None]:
    previous = sys.argv
    sys.argv = [program, *argv]
    try:
        yield
    finally:
        sys.argv = previous


def run(command: str, argv: Sequence[str]) -> None:
    """Run rl-zoo3's ``train`` or ``enjoy`` with the bridge in place.

    :param command: ``"train"``, ``"enjoy"`` or ``"record_video"``
    :param argv: rl-zoo3's arguments of that command
    :raises ZooConfigError: for an unknown env id, an algorithm/env mismatch, a missing YAML entry or model
    """
    register()
    argv = list(argv)
    peeked = _peek(command, argv)
    for module in peeked.gym_packages:
        importlib.import_module(module)
    check_env_id(peeked.env)
    check_algo_env(peeked.algo, peeked.env)
    program = f"{Path(sys.argv[0]).name} {command}"
    if command == "train":
        with _patched(rl_zoo3.train, "ExperimentManager", ZooExperimentManager), _argv(program, argv):
            rl_zoo3.train.train()
    elif command == "enjoy":
        _check_trained_model(peeked)
        if is_differentiable_id(peeked.env) and not peeked.no_render and not has_display():
            print(
                f"no display to show {peeked.env} in: running with --no-render "
                f"(`sb3-rpo-zoo record_video --algo {peeked.algo} --env {peeked.env} ...` writes a video instead)"
            )
            argv.append("--no-render")
        batched = _batched_test_env(rl_zoo3.enjoy.create_test_env)
        with _patched(rl_zoo3.enjoy, "create_test_env", batched), _argv(program, argv):
            rl_zoo3.enjoy.enjoy()
    elif command == "record_video":
        _check_trained_model(peeked)
        argv, gif_width = _gif_arguments(argv)
        # record_video is a script: it runs as __main__ and binds create_test_env from rl_zoo3.utils when it starts
        batched = _batched_test_env(rl_zoo3.utils.create_test_env)
        with contextlib.ExitStack() as stack:
            stack.enter_context(_patched(rl_zoo3.utils, "create_test_env", batched))
            if gif_width is not None:
                stack.enter_context(_patched(sb3_vec_env, "VecVideoRecorder", _gif_recorder(gif_width)))
            stack.enter_context(_argv(program, argv))
            runpy.run_module("rl_zoo3.record_video", run_name="__main__", alter_sys=False)
    else:
        raise ZooConfigError(f"unknown command {command!r}: use one of {', '.join(COMMANDS)}")


def plot(command: str, argv: Sequence[str]) -> list[str]:
    """Run one of rl-zoo3's plot scripts; with ``--save FILE`` the figures it would show are written to files instead.

    :param command: ``"plot_train"``, ``"all_plots"`` or ``"plot_from_file"``
    :param argv: the script's arguments, and optionally ``--save FILE`` (several figures: ``FILE`` with ``-1``, ``-2``
        ... before the suffix)
    :return: the files written
    """
    if command not in PLOT_COMMANDS:
        raise ZooConfigError(f"unknown plot command {command!r}: use one of {', '.join(PLOT_COMMANDS)}")
    argv = list(argv)
    save = None
    if "--save" in argv:
        index = argv.index("--save")
        if index + 1 >= len(argv):
            raise ZooConfigError("--save needs a file name, e.g. --save curve.png")
        save = Path(argv.pop(index + 1))
        argv.pop(index)
    program = f"{Path(sys.argv[0]).name} {command}"
    if save is None:
        with _argv(program, argv):
            _plot_script(command)()
        return []
    import matplotlib

    from sb3_rpo.zoo import savefig_backend

    matplotlib.use(savefig_backend.NAME)
    try:
        with savefig_backend.saving_to(save) as written, _argv(program, argv):
            _plot_script(command)()
    finally:
        # still off screen, but a later plt.show() saves nothing
        matplotlib.use("Agg")
    return list(written)


def _plot_script(command: str) -> Callable[[], None]:
    return getattr(importlib.import_module(f"rl_zoo3.plots.{command}"), command)


USAGE = """usage: sb3-rpo-zoo {train,enjoy,record_video} [rl-zoo3 arguments]   (or: python -m sb3_rpo.zoo ...)
       sb3-rpo-zoo {plot_train,all_plots,plot_from_file} [rl-zoo3 arguments] [--save FILE]

rl-zoo3's train and enjoy, with rpo, shac, sapo and gippo, this package's hyperparams/ and the Warp envs natively batched;
rl-zoo3's plot scripts, which can write their figures to a file.
  sb3-rpo-zoo train --algo rpo --env WarpPendulum-v0 -f logs
  sb3-rpo-zoo enjoy --algo rpo --env WarpPendulum-v0 -f logs
  sb3-rpo-zoo record_video --algo rpo --env WarpPendulum-v0 -f logs -n 200 -o videos [--gif [--gif-width 240]]
  sb3-rpo-zoo train --algo rpo --env WarpPendulum-v0 -optimize --storage study.log --study-name rpo-pendulum
  sb3-rpo-zoo plot_train -a rpo -e WarpPendulum-v0 -f logs --save curve.png
`sb3-rpo-zoo train --help` lists rl-zoo3's arguments; docs/zoo.md has more."""


def main(argv: Sequence[str] | None = None) -> int:
    """The console script ``sb3-rpo-zoo``: ``sb3-rpo-zoo train|enjoy|record_video <rl-zoo3 arguments>``.

    :param argv: the arguments after the program name (``sys.argv[1:]`` when None)
    :return: the exit status
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0 if argv else 2
    command, rest = argv[0], argv[1:]
    if command not in (*COMMANDS, *PLOT_COMMANDS):
        print(f"{USAGE}\n\nerror: unknown command {command!r}", file=sys.stderr)
        return 2
    try:
        if command in PLOT_COMMANDS:
            for path in plot(command, rest):
                print(f"Saved {path}")
        else:
            run(command, rest)
    except ZooConfigError as error:
        print(f"sb3-rpo-zoo {command}: error: {error}", file=sys.stderr)
        return 2
    return 0
