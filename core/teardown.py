"""Clean-up that must not hide the error being handled: a disconnect after a fault, a stop after an
interrupt. A failing step is logged (a warning naming it and why), never raised, and never silently
swallowed."""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable

log = logging.getLogger(__name__)


def best_effort(action: Callable[[], object], what: str) -> bool:
    """Run `action`; a failure is logged as `what` failed. True when it ran through."""
    try:
        action()
        return True
    except Exception as e:
        log.warning("%s failed: %s: %s", what, type(e).__name__, e)
        return False


def disconnect_all(devices: Iterable) -> None:
    """Disconnect every device, each whatever the others did."""
    for d in devices:
        best_effort(d.disconnect, f"disconnecting {getattr(d, 'name', type(d).__name__)}")
