"""How long the tool looks for its ECU: with --address or --name it stops at that ECU's claim;
without, it listens out --timeout to see whether there is more than one GNSS device."""

import json

from ecu_harness import run_tool


def test_a_named_target_is_taken_as_soon_as_its_claim_is_heard(bench):
    h, node, _ = bench
    name = f"{h.rt.stack.claimer.name.to_int():016X}"
    for target in (("--address", "128"), ("--name", name)):
        t0 = node.clock.now_s()
        code, out = run_tool(node, "status", *target, "--timeout", "5", "--json")
        assert code == 0 and json.loads(out)["address"] == 128, out
        assert node.clock.now_s() - t0 < 1.0  # claim request + answer + READ_STATUS


def test_the_gnss_device_search_listens_out_the_timeout(bench):
    _, node, _ = bench
    t0 = node.clock.now_s()
    code, out = run_tool(node, "status", "--timeout", "3", "--json")
    assert code == 0 and json.loads(out)["address"] == 128, out
    assert node.clock.now_s() - t0 >= 3.0  # a second GNSS device may still answer


def test_a_named_target_that_is_not_there_still_times_out(bench):
    _, node, _ = bench
    t0 = node.clock.now_s()
    code, out = run_tool(node, "status", "--address", "0x42", "--timeout", "2")
    assert code == 3 and "not found" in out
    assert node.clock.now_s() - t0 >= 2.0
