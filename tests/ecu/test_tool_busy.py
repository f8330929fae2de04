"""The tool and a busy ECU: a 59392 Cannot Respond to its request (the ECU's reply budget is
spent) makes it say so and send the request again after the ECU's 2 s window, instead of
resending into the refusal and timing out silently (simulated clock)."""

import json

from ecu_harness import Harness, run_tool

from prism_ecu.cli.tool import EXIT_NACK
from prism_ecu.isobus.requests import CANNOT_RESPOND_WINDOW_S


def _refuse_replies(h: Harness, seconds: float | None) -> list[float]:
    """Make the ECU's configuration reply budget refuse every reply for ``seconds`` from its
    first refusal (None: for ever); returns the times it refused."""
    budget = h.rt.reply_budget
    allow, refused = budget.allow, []

    def refusing(destination: int, payload_len: int, owner: int | None, now_s: float) -> bool:
        if not refused or seconds is None or now_s - refused[0] < seconds:
            refused.append(now_s)
            budget.replies_dropped += 1
            return False
        return allow(destination, payload_len, owner, now_s)

    budget.allow = refusing  # type: ignore[method-assign]
    return refused


def test_a_busy_ecu_is_waited_out_and_asked_again(bench, capsys):
    h, node, _ = bench
    refused = _refuse_replies(h, 1.5)  # longer than the tool's fast resends (4 × 0.25 s)
    sent_before = h.rt.stack.counters.cannot_respond_sent
    t0 = node.clock.now_s()
    code, out = run_tool(node, "status", "--address", "128", "--json")
    assert code == 0 and json.loads(out)["address"] == 128, out
    assert h.rt.stack.counters.cannot_respond_sent == sent_before + 1
    assert "busy (Cannot Respond to READ_STATUS), retrying in 2 s" in capsys.readouterr().err
    assert node.clock.now_s() - refused[0] >= CANNOT_RESPOND_WINDOW_S  # waited the window out
    assert node.clock.now_s() - t0 < CANNOT_RESPOND_WINDOW_S + 1.5  # then one reply time


def test_an_ecu_that_stays_busy_is_reported_busy(bench, capsys):
    h, node, _ = bench
    refused = _refuse_replies(h, None)
    code, out = run_tool(node, "status", "--address", "128", "--json")
    doc = json.loads(out)
    assert code == EXIT_NACK and doc["reason"] == "busy", doc
    assert "Cannot Respond 4 times, 2 s apart" in doc["error"]
    assert capsys.readouterr().err.count("retrying in 2 s") == 3
    # it asked again after each window, not in a storm: ≤ 5 requests per window
    assert len(refused) <= 5 * 4
