"""A flood of requests fed to a network stack on a simulated clock (shared by the request-budget
and Cannot Respond tests; a uniquely named module, so test files import it directly)."""

from prism_ecu.isobus.frame import CanFrame
from prism_ecu.isobus.requests import request_frame


def request_flood(stack, t0: float, seconds: float, requesters: list[int], pgn: int = 126996,
                  per_ms: int = 3, destination: int = 128
                  ) -> list[tuple[float, list[CanFrame]]]:
    """``per_ms`` requests for ``pgn`` each ms from ``requesters`` in turn, the stack polled
    after each ms; per request its time and the frames the stack answered it with."""
    out: list[tuple[float, list[CanFrame]]] = []
    k = 0
    for ms in range(int(seconds * 1000)):
        t = t0 + ms / 1000
        for _ in range(per_ms):
            sa = requesters[k % len(requesters)]
            k += 1
            out.append((t, stack.on_frame(request_frame(pgn, sa, destination), t)))
        stack.poll(t)
    return out
