"""A matplotlib backend whose ``show()`` writes the open figures to files, for ``plot_train ... --save FILE``.

rl-zoo3's plot scripts end in ``plt.show()`` and have no option to save their figures. matplotlib picks ``show()`` from
its backend, and takes third-party backends by module name (``matplotlib.use("module://sb3_rpo.zoo.savefig_backend")``),
so this module is that backend: it draws with Agg, and inside :func:`saving_to` its ``show()`` saves the figures and
closes them. Outside it, ``show()`` does nothing, as Agg's.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg

#: the name to pass to ``matplotlib.use``
NAME = f"module://{__name__}"

#: matplotlib reads a backend's canvas from this name
FigureCanvas = FigureCanvasAgg

_target: Path | None = None
_written: list[str] = []


@contextlib.contextmanager
def saving_to(path: str | Path) -> Iterator[list[str]]:
    """Within it, ``plt.show()`` writes the open figures to ``path`` (several: ``path`` with ``-1``, ``-2`` ... before
    the suffix).

    :param path: the file of the figure
    :return: (as the context's value) the files written so far, filled in as ``show()`` writes them
    """
    global _target, _written
    previous = _target, _written
    _target, _written = Path(path), []
    try:
        yield _written
    finally:
        _target, _written = previous


def show(*args: Any, **kwargs: Any) -> None:
    """matplotlib's ``plt.show()`` with this backend: save the open figures (within :func:`saving_to`) and close them."""
    if _target is None:
        return
    from matplotlib import pyplot as plt  # pyplot loads this module: imported when it is done

    figures = [plt.figure(number) for number in plt.get_fignums()]
    for index, figure in enumerate(figures, start=1):
        path = _target if len(figures) == 1 else _target.with_name(f"{_target.stem}-{index}{_target.suffix}")
        path.parent.mkdir(parents=True, exist_ok=True)
        figure.savefig(path, dpi=120, bbox_inches="tight")
        _written.append(str(path))
    plt.close("all")
