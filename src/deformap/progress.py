"""Progress of a long computation, told to whoever listens (the CLI's progress display).

The core calls :func:`advance` at the stages a user waits on (retrieval done, seeds found, each
graph solve); without a listener it does nothing, so the library stays silent and free of I/O.
:func:`listening` installs one listener for the calls made inside it, in this process (a
benchmark's worker processes have none).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator

Listener = Callable[[str, int], None]
"""Called with a stage name (``"retrieval"``, ``"seeds"``, ``"solves"``) and how many items it just completed."""

_lock = threading.Lock()
_listener: Listener | None = None


def advance(stage: str, count: int = 1) -> None:
    """Tell the listener, if any, that ``count`` more items of ``stage`` are done."""
    listener = _listener
    if listener is not None and count:
        with _lock:  # a method may solve on several threads; the display is one
            listener(stage, count)


@contextlib.contextmanager
def listening(listener: Listener) -> Iterator[None]:
    """Send the :func:`advance` calls made inside the block to ``listener`` (the previous one after it)."""
    global _listener
    previous, _listener = _listener, listener
    try:
        yield
    finally:
        _listener = previous
