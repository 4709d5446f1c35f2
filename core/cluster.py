"""Ray as the scale-out backend of the embarrassingly parallel jobs (`targo datagen`, `targo benchmark`):
one task per item, bounded retries, results in the items' order, Ctrl-C cancels what has not finished.

`address` is "auto" (start a local Ray instance with `num_cpus` CPUs, on loopback, and stop it afterwards)
or a running cluster's address (`ray start --head` prints it), which is joined and left running. When Ray is
already initialised in this process (a test, a notebook) that instance is used as it is. The workers need
only the installed package: a task is a module-level function, imported by name on the worker.
"""

from __future__ import annotations

import logging
import socket
from collections.abc import Callable, Sequence
from typing import Any

from targo.core.errors import ClusterError, ConfigError

log = logging.getLogger(__name__)


def _ray():
    try:
        import ray
    except ImportError as e:
        raise ClusterError("--ray needs Ray: pip install 'targo[ray]' (make install does)") from e
    return ray


def check_address(address: str, timeout: float = 5.0) -> None:
    """ "auto", or a HOST:PORT that a TCP connection reaches (Ray itself retries an unreachable head for
    minutes): ConfigError for a malformed one, ClusterError for one that does not answer."""
    if address == "auto":
        return
    host, sep, port = address.rpartition("://")[2].rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ConfigError(f"--ray takes 'auto' or a cluster's HOST:PORT, got {address!r}")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise ClusterError(f"cannot start or join Ray at {address!r}: {e.strerror or e}") from None


def _connect(ray, address: str, num_cpus: int | None) -> bool:
    """Initialise Ray for `address`; True when this call started it (and so must shut it down)."""
    if ray.is_initialized():
        return False
    common = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.ERROR)
    try:
        if address == "auto":
            # Ray runs its workers at nice 15 by default: beside any other job they would crawl
            ray.init(
                address="local",
                num_cpus=num_cpus,
                _node_ip_address="127.0.0.1",
                object_store_memory=256 * 1024**2,
                _system_config={"worker_niceness": 0},
                **common,
            )
        else:
            check_address(address)
            ray.init(address=address, **common)
    except (ClusterError, ConfigError):
        raise
    except Exception as e:  # ConnectionError, ValueError, RuntimeError: Ray's own one-line reasons
        raise ClusterError(f"cannot start or join Ray at {address!r}: {str(e).splitlines()[0] if str(e) else e}") from e
    return True


def ray_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    address: str,
    num_cpus: int | None = None,
    retries: int = 2,
    progress: Callable[[int], None] | None = None,
    name: str | None = None,
    describe: Callable[[Any], str] = repr,
) -> list:
    """`[fn(item) for item in items]`, one Ray task per item (one CPU each). A task whose worker dies or
    that raises is retried `retries` times; then the others still finish and a ClusterError names the items
    that failed (by `describe`). `progress(finished)` after each task. Ctrl-C cancels the unfinished tasks."""

    ray = _ray()
    started = _connect(ray, address, num_cpus)
    try:
        task = ray.remote(num_cpus=1, max_retries=retries, retry_exceptions=True)(fn)
        if name:
            task = task.options(name=name)
        refs = [task.remote(item) for item in items]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list = [None] * len(refs)
        failures: list[str] = []
        pending = list(refs)
        finished = 0
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                for ref in ready:
                    i = index[ref]
                    try:
                        results[i] = ray.get(ref)
                    except Exception as e:  # RayTaskError, WorkerCrashedError, ... after the retries
                        reason = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
                        failures.append(f"{describe(items[i])}: {reason}")
                        log.error("task %s failed after %d retries: %s", describe(items[i]), retries, reason)
                    finished += 1
                    if progress:
                        progress(finished)
        except KeyboardInterrupt:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        if failures:
            raise ClusterError(
                f"{len(failures)} of {len(items)} tasks failed after {retries} retries: "
                + "; ".join(failures[:5])
                + (" ..." if len(failures) > 5 else "")
            )
        return results
    finally:
        if started:
            ray.shutdown()
