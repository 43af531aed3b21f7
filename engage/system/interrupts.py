"""SIGINT and SIGTERM as one exception, so long work can stop cleanly and say what it kept.

Python turns SIGINT (Ctrl-C) into :class:`KeyboardInterrupt` but lets SIGTERM (``kill``, a batch
scheduler's time limit, ``docker stop``) end the process at once, skipping every ``finally``.
Inside :func:`stop_on_signals` both raise :class:`Interrupt`, which carries the signal, so the
caller can stop its workers, remove partial files, record what is done and exit with the
conventional status ``128 + signal`` (130 for SIGINT, 143 for SIGTERM).

Example:
    >>> import os, signal
    >>> try:
    ...     with stop_on_signals():
    ...         os.kill(os.getpid(), signal.SIGTERM)
    ... except Interrupt as stop:
    ...     print(stop.name, stop.exit_status)
    SIGTERM 143
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager

__all__ = ["Interrupt", "ignore_interrupts", "stop_on_signals"]


class Interrupt(BaseException):
    """SIGINT or SIGTERM arrived (a :class:`BaseException`, as :class:`KeyboardInterrupt` is).

    Args:
        signal_number: The signal's number.
    """

    def __init__(self, signal_number: int) -> None:
        super().__init__(signal_number)
        self.signal_number = signal_number

    @property
    def name(self) -> str:
        """``"SIGINT"`` or ``"SIGTERM"``."""
        return signal.Signals(self.signal_number).name

    @property
    def exit_status(self) -> int:
        """``128 + signal_number``: 130 for SIGINT, 143 for SIGTERM."""
        return 128 + self.signal_number


@contextmanager
def stop_on_signals(
    signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM),
) -> Iterator[None]:
    """Within the block, ``signals`` raise :class:`Interrupt`; the previous handlers return after.

    Signal handlers can only be set in the main thread; elsewhere the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signal_number: int, frame: object) -> None:
        raise Interrupt(signal_number)

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def ignore_interrupts() -> None:
    """Ignore SIGINT in this process: the initializer of a study's worker processes.

    Ctrl-C sends SIGINT to the whole process group. The parent alone should answer it (stop the
    workers, keep what is done, say so in one line); a worker that received it between two tasks
    would print a ``KeyboardInterrupt`` traceback of its own. The parent stops the workers itself.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
