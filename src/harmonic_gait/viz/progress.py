"""Progress bars that show on a terminal and stay quiet in a pipe or a log.

A tqdm bar redraws itself with carriage returns; in a pipe or a log file that is
hundreds of lines of noise. :func:`progress_bar` shows the bar only when its stream
(stderr) is a terminal, using tqdm's own rule (``disable=None``).
"""

from __future__ import annotations

from typing import Any

from tqdm import tqdm


def progress_bar(*, enabled: bool = True, **options: Any) -> tqdm[Any]:
    """A tqdm bar on stderr, drawn only if stderr is a terminal.

    Args:
        enabled: ``False`` never draws the bar (a ``--quiet`` or ``--no-progress`` flag).
        **options: passed on to :class:`tqdm.tqdm` (``total``, ``desc``, ``unit``, ...).

    Returns:
        The bar; when it is not drawn, its methods do nothing, so callers update it the
        same way in both cases.
    """
    return tqdm(disable=None if enabled else True, **options)


__all__ = ["progress_bar"]
