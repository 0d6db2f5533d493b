"""Progress bars that suit both a terminal and a log file.

On a terminal tqdm redraws in place; piped to a file each redraw is a new line (a 40-frame ``marvo run``
wrote about 80). Off a terminal the bar is redrawn at most every ``LOG_INTERVAL_S`` seconds.
"""
from __future__ import annotations

import sys

from tqdm import tqdm

#: seconds between progress lines when stderr is not a terminal
LOG_INTERVAL_S = 10.0


def progress_bar(iterable=None, **kwargs) -> tqdm:
    """``tqdm(iterable, **kwargs)`` drawn to stderr, with ``mininterval`` at LOG_INTERVAL_S off a terminal."""
    stream = kwargs.get("file") or sys.stderr
    if not (hasattr(stream, "isatty") and stream.isatty()):
        kwargs.setdefault("mininterval", LOG_INTERVAL_S)
        kwargs.setdefault("maxinterval", LOG_INTERVAL_S * 3)
    return tqdm(iterable, **kwargs)
