"""The ECU and the terminal tool as two processes, the way a user runs them in two shells, on
the cross-process default bus (python-can ``udp_multicast`` kept on the loopback).

Each test uses its own UDP port so parallel runs on one machine do not hear each other."""

from __future__ import annotations

import argparse
import signal

import can
import pytest
from procs import bus, free_port, prism, start_ecu, stop_ecu, wait_for_ecu

from prism_ecu.cli import busargs
from prism_ecu.cli.errors import EXIT_BUS, EXIT_TIMEOUT
from prism_ecu.drivers.multicast import open_udp_multicast


@pytest.fixture
def ecu():
    """``prism-ecu run --sim tractor`` in its own process on a private port."""
    port = free_port()
    proc = start_ecu(port)
    yield proc, port
    stop_ecu(proc)


def test_scan_in_another_process_finds_the_ecu(ecu):
    proc, port = ecu
    got = wait_for_ecu(port)
    assert got.returncode == 0, got.stderr
    assert '"function": 145' in got.stdout and '"address": 128' in got.stdout
    assert "udp_multicast" in got.stderr  # the one line saying which bus was used
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "frames sent" in out and "Traceback" not in err
    assert "bus udp_multicast" in err or "on udp_multicast" in err


def test_scan_with_nothing_on_the_bus_names_the_bus_and_fails():
    got = prism("scan", "--timeout", "0.3", *bus(free_port()))
    assert got.returncode == EXIT_TIMEOUT
    assert "no device answered on udp_multicast" in got.stderr + got.stdout
    assert "try:" in got.stderr + got.stdout and "Traceback" not in got.stderr


def test_a_bus_that_cannot_be_opened_is_one_line_exit_4():
    got = prism("scan", "-i", "socketcan", "-c", "prismnope9")
    assert got.returncode == EXIT_BUS, got.stderr
    lines = got.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot open CAN bus socketcan:prismnope9" in lines[0]
    debug = prism("--debug", "scan", "-i", "socketcan", "-c", "prismnope9")
    assert "Traceback" in debug.stderr


def test_default_bus_is_vcan0_if_present_else_loopback_multicast(monkeypatch):
    monkeypatch.setattr(busargs, "vcan0_exists", lambda: False)
    args = argparse.Namespace(interface=None, channel=None)
    assert "loopback" in busargs.resolve_bus_args(args)
    assert (args.interface, args.channel) == ("udp_multicast", "239.74.163.2")
    monkeypatch.setattr(busargs, "vcan0_exists", lambda: True)
    args = argparse.Namespace(interface=None, channel=None)
    busargs.resolve_bus_args(args)
    assert (args.interface, args.channel) == ("socketcan", "vcan0")


def test_loopback_multicast_bus_does_not_hear_itself_but_hears_others():
    port = free_port()
    a = open_udp_multicast(port=port)
    b = open_udp_multicast(port=port)
    try:
        a.send(can.Message(arbitration_id=0x18EEFF80, data=b"\x01\x02", is_extended_id=True))
        got = b.recv(1.0)
        assert got is not None and bytes(got.data) == b"\x01\x02"
        assert a.recv(0.2) is None  # its own frame is not reported back
    finally:
        a.shutdown()
        b.shutdown()
