"""A headless PyBullet client of its own, with PyBullet's start-up chatter kept off the CLI's output."""

from __future__ import annotations

import contextlib
import os
import sys

TIME_STEP = 1.0 / 240.0


@contextlib.contextmanager
def quiet_stdout():
    """PyBullet's C code prints its build time and argv when loaded; keep the CLI's output for the CLI."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        for fd, copy in zip((1, 2), saved):
            os.dup2(copy, fd)
            os.close(copy)


def bullet_client():
    """A headless PyBullet client of its own (several can live in one process)."""
    with quiet_stdout():
        import pybullet
        import pybullet_data
        from pybullet_utils.bullet_client import BulletClient

        client = BulletClient(connection_mode=pybullet.DIRECT)
    client.setAdditionalSearchPath(pybullet_data.getDataPath())
    return client
