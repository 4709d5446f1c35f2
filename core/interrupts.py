"""Ctrl-C and SIGTERM during trials: the handler interrupts what runs now and remembers the signal, so the
next stage boundary stops the trial even if a library call swallowed the KeyboardInterrupt, and the CLI exits
with the conventional 128 + signal number (130 for Ctrl-C, 143 for SIGTERM)."""

from __future__ import annotations

import signal
import threading

STOP_REQUESTED = threading.Event()
_signal: list[int] = []  # the signal that asked to stop, if any


def request_stop(signum: int | None = None, frame=None) -> None:
    """Signal handler: remember the request (and which signal) and interrupt what runs now."""
    STOP_REQUESTED.set()
    if signum is not None and not _signal:
        _signal.append(int(signum))
    raise KeyboardInterrupt


def check_stop() -> None:
    if STOP_REQUESTED.is_set():
        raise KeyboardInterrupt


def clear_stop() -> None:
    STOP_REQUESTED.clear()
    _signal.clear()


def stop_signal() -> int:
    """The signal that stopped the run: SIGTERM when a SIGTERM asked, else SIGINT (Ctrl-C)."""
    return _signal[0] if _signal else int(signal.SIGINT)
