"""``--nmea0183 URL`` as a user runs it: a bad URL is one line (exit 2) before anything runs;
``run --fast`` and ``demo --fast`` send sentences pynmea2 reads to a UDP listener."""

from __future__ import annotations

import socket

import pynmea2
import pytest
from procs import bus, drain, free_port, prism

from prism_ecu.cli.errors import EXIT_USAGE


@pytest.mark.parametrize(("url", "says"), [
    ("udp://127.0.0.1", "needs HOST:PORT"), ("gopher://x:1", "use udp://HOST:PORT"),
    ("/dev/prism-no-such-tty", "cannot open NMEA 0183 serial destination")])
def test_a_bad_destination_is_one_line_and_exit_2(url, says):
    got = prism("run", "--sim", "tractor", "--fast", "--duration", "1", "--nmea0183", url,
                *bus(free_port()))
    assert got.returncode == EXIT_USAGE, got.stderr
    lines = [ln for ln in got.stderr.strip().splitlines() if "error" in ln]
    assert len(lines) == 1 and says in lines[0] and "Traceback" not in got.stderr


@pytest.mark.parametrize("command", [["run", "--sim", "tractor"], ["demo"]])
def test_fast_run_sends_readable_sentences_over_udp(command):
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # --fast: many per second
    rx.bind(("127.0.0.1", 0))
    rx.settimeout(0.0)
    try:
        got = prism(*command, "--fast", "--duration", "30", "--nmea0183",
                    f"udp://127.0.0.1:{rx.getsockname()[1]}", *bus(free_port()), timeout=180)
        assert got.returncode == 0, got.stderr
        assert "NMEA 0183 (GP) GGA 10 Hz" in got.stderr
        assert "NMEA 0183 to udp://127.0.0.1:" in got.stdout and "GGA 3" in got.stdout
        datagrams = drain(rx)
    finally:
        rx.close()
    msgs = [pynmea2.parse(d.decode().strip(), check=True) for d in datagrams]
    ggas = [m for m in msgs if m.sentence_type == "GGA"]
    assert len(ggas) >= 250  # 10 Hz for 30 s (a few may be lost by UDP)
    assert any(m.gps_qual == 4 for m in ggas) and {m.sentence_type for m in msgs} == {
        "GGA", "RMC", "VTG", "GST", "HDT", "ZDA"}
