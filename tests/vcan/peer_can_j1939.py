"""A can-j1939 (PyPI ``can-j1939``) ECU on vcan0 in its own process: the independent peer of
``test_vcan_ecu.py`` (run by that test; not a test module itself).

It imports python-can and j1939 at once (slow in the QEMU guest), prints ``ready`` and waits
for one JSON line on stdin: ``{"channel", "name", "preferred", "settle_s", "listen_s"}``. Then
it connects through python-can's ``socketcan`` interface, starts one controller application
(CA) with that NAME and preferred address, waits until the CA has held one address for
``settle_s`` without change, sends a global Request for Address Claim (59904 asking for 60928),
listens for ``listen_s`` and prints one JSON line with what it saw:

  address, state        the CA's address and state at the end
  address_history       [[t, address]] each time the CA's address changed
  table                 {sa: NAME} from every 60928 seen (the peer's own address table; can-j1939
                        keeps none itself), Cannot Claims (SA 254) remove a NAME
  claims                [[t, sa, NAME]] every 60928 seen, own ones excluded
  request_t             when the request went out (time.time(), as candump -L stamps frames)

Every wait has a deadline; the whole process ends after ``HARD_LIMIT_S`` whatever happens.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time

HARD_LIMIT_S = 600  # the test kills it long before; this is the last resort
ADDRESS_CLAIM_PGN = 60928
NULL_ADDRESS = 254


def main() -> int:
    signal.alarm(HARD_LIMIT_S)
    import j1939

    print("ready", flush=True)
    line = sys.stdin.readline()
    if not line:
        return 2
    cfg = json.loads(line)
    lock = threading.Lock()
    claims: list[list] = []
    table: dict[int, int] = {}

    own_name = int(cfg["name"])

    class RecordingCA(j1939.ControllerApplication):
        """can-j1939 hands address claims only to its CAs: record each one, then go on."""

        def _process_addressclaim(self, mid, data, timestamp):
            name = int.from_bytes(bytes(data), "little") if len(data) == 8 else None
            if name is not None and name != own_name:
                sa = mid.source_address
                with lock:
                    claims.append([timestamp, sa, name])
                    for addr in [a for a, n in table.items() if n == name]:
                        del table[addr]
                    if sa != NULL_ADDRESS:
                        table[sa] = name
            super()._process_addressclaim(mid, data, timestamp)

    ecu = j1939.ElectronicControlUnit()
    ca = RecordingCA(j1939.Name(value=own_name), int(cfg["preferred"]))
    ecu.connect(interface="socketcan", channel=cfg["channel"])
    ecu.add_ca(controller_application=ca)
    history: list[list] = []
    try:
        ca.start()
        deadline = time.monotonic() + 10.0
        stable_since, last = time.monotonic(), None
        while time.monotonic() < deadline:
            addr = ca.device_address if ca.state == j1939.ControllerApplication.State.NORMAL \
                else None
            if addr != last:
                history.append([time.time(), addr])
                last, stable_since = addr, time.monotonic()
            if addr is not None and time.monotonic() - stable_since >= float(cfg["settle_s"]):
                break
            time.sleep(0.01)
        request_t = None
        if ca.state == j1939.ControllerApplication.State.NORMAL:
            request_t = time.time()
            ca.send_request(0, ADDRESS_CLAIM_PGN, 0xFF)
            time.sleep(float(cfg["listen_s"]))
        with lock:
            result = {
                "address": ca.device_address,
                "state": {0: "NONE", 1: "WAIT_VETO", 2: "NORMAL", 3: "CANNOT_CLAIM"}.get(
                    ca.state, str(ca.state)),
                "address_history": history, "table": {str(k): v for k, v in table.items()},
                "claims": list(claims), "request_t": request_t,
            }
    finally:
        ca.stop()
        ecu.stop()
        ecu.disconnect()
    print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
