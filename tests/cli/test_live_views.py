"""Live views as a user sees them: redrawn in place on a terminal (a pseudo-terminal here),
plain blocks through a pipe, and Ctrl-C ending with a summary and exit 0 — all as processes."""

from __future__ import annotations

import fcntl
import os
import pty
import select
import signal
import struct
import subprocess
import termios
import time

import pytest
from procs import PRISM, bus, free_port, start_ecu, stop_ecu, wait_for_ecu

CURSOR_UP = "\x1b[1A"  # rich's Live moves up over its previous block to redraw it


@pytest.fixture(scope="module")
def ecu_port():
    port = free_port()
    proc = start_ecu(port)
    assert wait_for_ecu(port).returncode == 0
    yield port
    stop_ecu(proc)


def run_in_pty(argv: list[str], timeout_s: float = 60.0,
               interrupt_when: tuple[str, int] | None = None) -> tuple[int, str]:
    """Run ``argv`` with stdout/stderr on a pseudo-terminal of 120×40; all it wrote. With
    ``interrupt_when=(text, n)`` send Ctrl-C (SIGINT) once ``text`` has appeared ``n`` times:
    the test waits for what it checks, never for a fixed time (a loaded host is slower)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    chunks: list[bytes] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        ready, _, _ = select.select([master], [], [], 0.2)
        if ready:
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: the child closed the terminal
                break
            if not data:
                break
            chunks.append(data)
            if interrupt_when is not None:
                text, n = interrupt_when
                if b"".join(chunks).decode("utf-8", "replace").count(text) >= n:
                    proc.send_signal(signal.SIGINT)
                    interrupt_when = None
        elif proc.poll() is not None:
            break
    proc.wait(timeout=10)
    os.close(master)
    return proc.returncode, b"".join(chunks).decode("utf-8", "replace")


def wait_for_text(proc: subprocess.Popen, text: str, n: int, timeout_s: float = 180.0) -> str:
    """Read ``proc``'s stdout until ``text`` has appeared ``n`` times; what was read."""
    assert proc.stdout is not None
    seen = ""
    deadline = time.monotonic() + timeout_s
    while seen.count(text) < n:
        if time.monotonic() > deadline or proc.poll() is not None:
            pytest.fail(f"{text!r} ×{n} not seen within {timeout_s} s; got:\n{seen[-2000:]}")
        line = proc.stdout.readline()
        seen += line
    return seen


def test_monitor_redraws_in_place_on_a_terminal(ecu_port):
    code, out = run_in_pty([*PRISM, "monitor", "--duration", "3.5", *bus(ecu_port)])
    assert code == 0, out
    assert out.count("prism-ecu monitor on udp_multicast") >= 2
    assert CURSOR_UP in out  # the block is redrawn, not scrolled
    assert "rates" in out and "monitor:" in out and "Traceback" not in out


def test_monitor_prints_plain_blocks_through_a_pipe(ecu_port):
    got = subprocess.run([*PRISM, "monitor", "--duration", "3.5", *bus(ecu_port)],
                         capture_output=True, text=True, timeout=60)
    assert got.returncode == 0, got.stderr
    assert "\x1b[" not in got.stdout  # no terminal control codes in a pipe
    assert got.stdout.count("prism-ecu monitor on udp_multicast") >= 2
    assert got.stdout.rstrip().splitlines()[-1].startswith("monitor: ")


def test_monitor_json_is_one_document_per_line(ecu_port):
    import json

    got = subprocess.run([*PRISM, "monitor", "--json", "--duration", "2.5", *bus(ecu_port)],
                         capture_output=True, text=True, timeout=60)
    assert got.returncode == 0, got.stderr
    docs = [json.loads(line) for line in got.stdout.splitlines() if line.strip()]
    assert len(docs) >= 2 and docs[-1]["ok"] and docs[-1]["frames"] > 0


def test_ctrl_c_in_monitor_prints_the_summary_and_exits_0(ecu_port):
    proc = subprocess.Popen([*PRISM, "monitor", *bus(ecu_port)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    head = wait_for_text(proc, "prism-ecu monitor on", 2)  # two blocks shown
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    out = head + out
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert out.rstrip().splitlines()[-1].startswith("monitor: ")


def test_run_console_on_a_terminal_and_ctrl_c_summary(tmp_path):
    """``run --sim`` on a terminal: the console block (fix and why, conventions) redrawn in
    place; Ctrl-C leaves the screen and prints the summary after it, exit 0."""

    code, out = run_in_pty([*PRISM, "run", "--sim", "tractor", *bus(free_port())],
                           timeout_s=180, interrupt_when=("fix      ", 3))
    assert code == 0, out
    assert CURSOR_UP in out and "fix      NO FIX" in out
    assert "(+ nose down)" in out or "attitude n/a" in out
    summary = out.rindex("stopped (Ctrl-C) after")
    assert summary > out.rindex("fix      ")  # after the last redraw, not under it
    assert "Traceback" not in out


def test_demo_through_a_pipe_prints_plain_blocks_and_ctrl_c_gives_the_summary():
    proc = subprocess.Popen([*PRISM, "demo", *bus(free_port())], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    head = wait_for_text(proc, "prism-ecu demo — tractor seed 0", 2)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    out = head + out
    assert proc.returncode == 0, err
    assert "\x1b[" not in out and out.count("prism-ecu demo — tractor seed 0") >= 2
    assert "fix      NO FIX" in out and "calibrating" in out  # why there is no fix yet
    tail = out[out.rindex("stopped (Ctrl-C)"):]
    assert "per-PGN messages sent" in tail and "126993" in tail
    assert "Traceback" not in err
