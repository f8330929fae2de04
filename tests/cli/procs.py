"""Helpers to run prism-ecu commands as separate processes on a private loopback bus."""

from __future__ import annotations

import os
import random
import signal
import socket
import subprocess
import sys
import time

PRISM = [sys.executable, "-m", "prism_ecu.cli.main"]
TRACTOR_SITE_TOML = """[geometry]
lever_arm_imu_to_prism_m = [0.0, 0.0, 0.0756]
lever_arm_imu_to_poi_m = [0.0, 0.0, -0.992]

[geo]
mode = "enu"
origin = [48.4015, 11.7235, 490.0]
"""
"""A site file for ``run --sim tractor``: its lever arms, ENU at the scenario's origin."""


def free_port() -> int:
    """A UDP port for one test's bus (parallel runs on one machine stay apart)."""
    return random.Random(os.getpid() ^ time.monotonic_ns()).randrange(40000, 60000)


def bus(port: int) -> list[str]:
    """Bus flags: python-can udp_multicast (loopback) on ``port``."""
    return ["-i", "udp_multicast", "--bus-kwargs", f"port={port}"]


def prism(*argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    """Run one prism-ecu command to its end."""
    return subprocess.run([*PRISM, *argv], capture_output=True, text=True, timeout=timeout)


def start_ecu(port: int, *extra: str) -> subprocess.Popen[str]:
    """``prism-ecu run --sim tractor`` on the bus of ``port`` (until stopped)."""
    return subprocess.Popen([*PRISM, "run", "--sim", "tractor", "--quiet", *bus(port), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop_ecu(proc: subprocess.Popen[str], timeout_s: float = 30.0) -> tuple[str, str]:
    """Ctrl-C (SIGINT: a clean shutdown), then SIGKILL if it has not ended within
    ``timeout_s``; (stdout, stderr). A test that fails or times out never leaves its ECU
    running (``run --sim`` in real time runs until stopped)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        return out, err + f"\n[killed: no exit within {timeout_s:.0f} s of SIGINT]"


def wait_for_ecu(port: int, within_s: float = 40.0) -> subprocess.CompletedProcess[str]:
    """Scan until the ECU answers (it needs a few seconds to import, simulate and claim)."""
    deadline = time.monotonic() + within_s
    while True:
        got = prism("scan", "--json", "--timeout", "1", *bus(port))
        if got.returncode == 0 or time.monotonic() > deadline:
            return got


def drain(sock: socket.socket, size: int = 200) -> list[bytes]:
    """Every datagram waiting on a non-blocking socket, in order."""
    datagrams = []
    while True:
        try:
            datagrams.append(sock.recv(size))
        except BlockingIOError:
            return datagrams
