"""Ctrl-C and SIGTERM during trials: the handler interrupts what runs now and remembers the signal, so the
next stage boundary stops the trial even if a library call swallowed the KeyboardInterrupt, and the CLI exits
with the conventional 128 + signal number (130 for Ctrl-C, 143 for SIGTERM)."""

from __future__ import annotations

import importlib
import signal
import threading
from contextlib import contextmanager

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


@contextmanager
def deferred_interrupts():
    """Hold Ctrl-C and SIGTERM while a native library initialises, then act on them: an import of Open3D
    interrupted halfway leaves its allocator to report leaks at shutdown and change the exit code to 1. The
    signal is remembered at once (STOP_REQUESTED) and raised as KeyboardInterrupt when the block ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    sigs = (signal.SIGINT, signal.SIGTERM)
    before = {s: signal.getsignal(s) for s in sigs}

    def hold(signum, frame):
        STOP_REQUESTED.set()
        if not _signal:
            _signal.append(int(signum))
        held.append(int(signum))

    for s in sigs:
        signal.signal(s, hold)
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
    if held:
        raise KeyboardInterrupt


def import_uninterrupted(*modules: str) -> None:
    """Import the heavy libraries a command will need (torch, open3d, rerun) up front, with
    interrupts deferred until each has finished initialising."""
    for name in modules:
        with deferred_interrupts():
            importlib.import_module(name)
