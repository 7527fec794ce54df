"""Frame writes that a Ctrl-C cannot cut in half.

A SIGINT raises KeyboardInterrupt wherever Python is, also in the middle of writing a frame;
the writer's ``close()`` would then record a frame that holds only some of its arrays. Inside
:func:`uninterrupted` a SIGINT is held until the block ends and raised there, so a frame is
either written whole or not at all. (SIGKILL cannot be held: the readers leave out a frame a
kill cut short.)
"""

import signal
import threading
from contextlib import contextmanager


@contextmanager
def uninterrupted():
    """Hold SIGINT for the duration of the block (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
        if caught:
            if callable(previous):
                previous(signal.SIGINT, None)
            else:
                raise KeyboardInterrupt
