"""MAVSDK calls with a wall-clock limit and one-line errors, and commands asked again when
a lossy link lost their answers."""

from __future__ import annotations

import asyncio

from mission.flight.errors import FlightError, Interrupted

COMMAND_TRIES = 3  # of MAVSDK's own three tries (0.5 s each): 20 % loss each way fails 5 %


async def call(coro, timeout_s: float, what: str):
    """Await a MAVSDK call; a timeout or MAVSDK's error becomes one FlightError line."""
    try:
        return await asyncio.wait_for(coro, timeout_s)
    except asyncio.TimeoutError:
        raise FlightError(f"timed out after {timeout_s:.0f} s waiting for {what}") from None
    except Exception as e:  # MAVSDK's errors carry the vehicle's answer
        if isinstance(e, (FlightError, Interrupted)):
            raise
        # MAVSDK's str() carries the call's parameters (every mission item): keep its result.
        result, origin = getattr(e, "result", None), getattr(e, "origin", None)
        text = (f"{getattr(result, 'name', result)} ({origin})" if result is not None
                else str(e).replace("\n", " "))
        raise FlightError(f"{what}: {type(e).__name__}: {text[:300]}") from None


async def command(make, timeout_s: float, what: str, tries: int = COMMAND_TRIES):
    """An idempotent MAVSDK command (``make()`` gives its coroutine: arm, hold, RTL, land),
    sent again while MAVSDK reports TIMEOUT (no COMMAND_ACK came back); a refusal is final."""
    for attempt in range(1, tries + 1):
        try:
            return await call(make(), timeout_s, what)
        except FlightError as e:
            if "TIMEOUT" not in str(e) or attempt == tries:
                raise
        await asyncio.sleep(0.5)
