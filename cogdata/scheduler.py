"""Checking a ``--scheduler`` address before any work: ``preprocess`` and ``bench-rl`` ask the
Dask scheduler for its identity, in a thread of their own and within
:data:`SCHEDULER_TIMEOUT_S`, so that an address where no scheduler answers is one line naming
the option instead of distributed's traceback after its 30-s connect timeout, with outputs
already begun."""

from __future__ import annotations

import asyncio
import logging
from concurrent.futures import ThreadPoolExecutor

logger = logging.getLogger("cogdata")

#: Seconds a ``--scheduler`` has to answer.
SCHEDULER_TIMEOUT_S = 5.0


def check_scheduler(address: str, *, timeout_s: float | None = None) -> None:
    """Refuse, within ``timeout_s`` (:data:`SCHEDULER_TIMEOUT_S`), a ``--scheduler`` address
    where no Dask scheduler answers (asked for its identity over a Dask comm)."""
    timeout_s = SCHEDULER_TIMEOUT_S if timeout_s is None else float(timeout_s)
    fix = "start one (`dask scheduler`) and pass its tcp://host:port, or leave --scheduler out"
    try:
        from distributed.comm import connect
    except ImportError:
        raise ValueError(
            f"--scheduler {address}: dask.distributed is not installed: install it "
            "(pip install distributed), or leave --scheduler out"
        ) from None

    async def identity():
        comm = await connect(address, timeout=timeout_s)
        try:
            await comm.write({"op": "identity", "reply": True})
            return await comm.read()
        finally:
            comm.abort()

    def ask():  # in a thread of its own: works whether or not the caller runs an event loop
        return asyncio.run(asyncio.wait_for(identity(), timeout_s))

    with ThreadPoolExecutor(1) as pool:
        try:
            reply = pool.submit(ask).result()
        except (OSError, TimeoutError):
            raise ValueError(
                f"--scheduler {address}: no Dask scheduler answered within {timeout_s:g} s: {fix}"
            ) from None
        except Exception as exc:  # noqa: BLE001 - a malformed address: distributed's own words
            reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
            raise ValueError(
                f"--scheduler {address}: not a scheduler address ({reason}): {fix}"
            ) from None
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise ValueError(f"--scheduler {address}: answers, but not as a Dask scheduler: {fix}")
    if not reply.get("n_workers"):
        logger.warning("%s has no workers yet: the runs wait until one joins", address)


#: The glibc setting Dask gives its worker processes by default
#: (``distributed.nanny.pre-spawn-environ``).
MALLOC_TRIM_VARIABLE = "MALLOC_TRIM_THRESHOLD_"
#: The Dask configuration key that sets it; ``None`` there starts workers without it.
MALLOC_TRIM_CONFIG = f"distributed.nanny.pre-spawn-environ.{MALLOC_TRIM_VARIABLE}"


def _malloc_trim_setting() -> str | None:
    """On a worker: its ``MALLOC_TRIM_THRESHOLD_``, or None."""
    import os

    return os.environ.get(MALLOC_TRIM_VARIABLE)


def warn_malloc_trim(client) -> None:
    """Warn (one line) when the cluster's workers run with ``MALLOC_TRIM_THRESHOLD_`` set.

    Dask starts its workers with ``MALLOC_TRIM_THRESHOLD_=65536`` by default, which also fixes
    glibc's mmap threshold at 128 KiB: every large array is then mapped afresh and faults its
    pages in one by one. Measured with ``bench/bench_study.py --malloc-trim dask`` against
    ``off`` (2 participants x 4 x 120 s, 2 workers): cleaning 18.6x the minor page faults and
    1.66x the CPU time (docs/cluster.md). Results are the same either way; only the time is not.
    """
    try:
        settings = client.run(_malloc_trim_setting)
    except Exception:  # noqa: BLE001 - advice only: never fail a run over it
        return
    set_on = sorted({v for v in settings.values() if v is not None})
    if set_on:
        logger.warning(
            "the Dask workers run with %s=%s (Dask's default): EEG cleaning and simulation cost "
            "~1.7x the CPU under it; start the workers with "
            "%s set to null (docs/cluster.md)",
            MALLOC_TRIM_VARIABLE, ",".join(set_on), MALLOC_TRIM_CONFIG,
        )  # fmt: skip
