"""Loaded by the test's Python (PYTHONPATH): the first `import open3d` starts a timer that signals this
process (TARGO_TEST_SIGNAL_IN_IMPORT, default SIGINT) TARGO_TEST_SIGNAL_AFTER seconds later, while the
library is still initialising (its import takes seconds)."""

import builtins
import os
import signal
import threading

_real_import = builtins.__import__
_signal = getattr(signal, os.environ.get("TARGO_TEST_SIGNAL_IN_IMPORT", "SIGINT"))
_armed = [True]


def _import(name, *args, **kwargs):
    if name == "open3d" and _armed[0]:
        _armed[0] = False
        delay = float(os.environ.get("TARGO_TEST_SIGNAL_AFTER", "0.5"))
        threading.Timer(delay, os.kill, (os.getpid(), _signal)).start()
    return _real_import(name, *args, **kwargs)


builtins.__import__ = _import
