"""Small asyncio helpers shared by the bridge and the companion's components."""

from __future__ import annotations

import asyncio
import logging

log = logging.getLogger(__name__)


async def cancel_and_wait(task: asyncio.Task | None) -> None:
    """Cancel a component's task and wait until it has ended (its ``finally`` blocks ran).

    A task that had already failed is not re-raised at stop time (the component's own error path
    reported it); it is logged here so that a failure is never silent."""
    if task is None:
        return
    task.cancel()
    try:
        await task
    except asyncio.CancelledError:
        pass
    except Exception:  # noqa: BLE001 - stopping must go on; the failure is logged
        log.warning("task %s ended with an error", task.get_name(), exc_info=True)
