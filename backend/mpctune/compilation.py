"""A one-line notice when numba compiles the numerical kernels for the first time.

The first region set or step response in a fresh environment compiles the plant, QP and
loop kernels (about a minute on a small machine; numba caches them on disk afterwards).
Every layer may use it (it imports numba only).  Without a word
that looks like a hang, so :func:`compile_notice` announces it once per process: it listens
for numba's ``numba:compile`` events (fired only for a real compilation, not for a load from
the on-disk cache) while the block runs, and on the first one logs a line on the
``mpctune.compile`` logger at INFO, or, when logging is not configured for it, writes the line
to stderr.  Nothing is installed at import time.
"""

from __future__ import annotations

import logging
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from numba.core import event

LOGGER = logging.getLogger("mpctune.compile")
MESSAGE = (
    "mpctune: compiling numerical kernels on first use (about a minute; cached on disk "
    "for later runs) ..."
)

_announced = threading.Event()


class _FirstCompile(event.Listener):
    """Writes :data:`MESSAGE` when the first compilation of the process starts."""

    def on_start(self, ev: Any) -> None:
        if not _announced.is_set():
            _announced.set()
            if LOGGER.isEnabledFor(logging.INFO) and LOGGER.hasHandlers():
                LOGGER.info(MESSAGE)
            else:  # logging not configured (a notebook): one line on stderr instead
                print(MESSAGE, file=sys.stderr, flush=True)

    def on_end(self, ev: Any) -> None:
        return None


@contextmanager
def compile_notice() -> Iterator[None]:
    """Announce, once per process, a numba compilation that starts inside the block."""
    if _announced.is_set():
        yield
        return
    with event.install_listener("numba:compile", _FirstCompile()):
        yield


def compile_announced() -> bool:
    """Whether this process has announced a compilation."""
    return _announced.is_set()
