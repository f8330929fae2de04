"""``EchoFreeBus``: a bus's own frames are not received back, other frames are, and the cost of
telling them apart does not grow with the number of frames sent (counted, not timed)."""

from __future__ import annotations

import sys
from collections import deque
from pathlib import Path
from types import FrameType
from typing import Any

import can
import pytest

from prism_ecu.drivers import multicast
from prism_ecu.drivers.multicast import ECHO_WINDOW_S, EchoFreeBus


class FakeClock:
    """An injected clock the test moves by hand."""

    def __init__(self) -> None:
        self.t_s = 0.0

    def __call__(self) -> float:
        return self.t_s


class FakeInner:
    """The wrapped bus: what it receives is what the test queues (``echo`` queues each send)."""

    channel_info = "fake"

    def __init__(self, echo: bool) -> None:
        self.echo = echo
        self.rx: deque[can.Message] = deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.echo:
            self.rx.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next queued frame, at once (None when none is queued: nothing waits)."""
        return self.rx.popleft() if self.rx else None

    def shutdown(self) -> None:
        pass


def frame(can_id: int, data: bytes, extended: bool = True) -> can.Message:
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=extended)


def make_bus(echo: bool) -> tuple[EchoFreeBus, FakeInner, FakeClock]:
    inner, clock = FakeInner(echo), FakeClock()
    return EchoFreeBus(inner, clock=clock), inner, clock  # type: ignore[arg-type]


def test_own_frames_are_dropped_and_others_received():
    bus, inner, _ = make_bus(echo=True)
    bus.send(frame(0x18EEFF80, b"\x01\x02"))
    inner.rx.append(frame(0x18EEFF81, b"\x01\x02"))  # another node's frame
    got = bus.recv(1.0)
    assert got is not None and got.arbitration_id == 0x18EEFF81
    assert bus.recv(1.0) is None
    assert bus.remembered == 0


def test_each_send_consumes_exactly_one_echo():
    bus, inner, _ = make_bus(echo=True)
    bus.send(frame(0x100, b"\xaa"))
    bus.send(frame(0x100, b"\xaa"))
    inner.rx.append(frame(0x100, b"\xaa"))  # a third, equal frame from elsewhere
    got = bus.recv(1.0)
    assert got is not None and bytes(got.data) == b"\xaa"
    assert bus.recv(1.0) is None


def test_flags_tell_frames_apart():
    bus, inner, _ = make_bus(echo=False)
    bus.send(frame(0x100, b"\xaa", extended=True))
    inner.rx.append(frame(0x100, b"\xaa", extended=False))  # an 11-bit frame is not the echo
    got = bus.recv(1.0)
    assert got is not None and not got.is_extended_id
    assert bus.remembered == 1


def test_a_send_is_forgotten_after_the_window():
    bus, inner, clock = make_bus(echo=False)
    bus.send(frame(0x100, b"\x01"))
    clock.t_s = ECHO_WINDOW_S + 0.1
    inner.rx.append(frame(0x100, b"\x01"))  # too late to be the echo: another node's
    assert bus.recv(1.0) is not None
    assert bus.remembered == 0


def test_a_consumed_send_expiring_does_not_forget_a_later_one():
    bus, inner, clock = make_bus(echo=False)
    bus.send(frame(0x100, b"\x01"))  # t = 0
    clock.t_s = 1.5
    bus.send(frame(0x100, b"\x01"))
    clock.t_s = 1.6
    inner.rx.append(frame(0x100, b"\x01"))  # the first send's echo
    assert bus.recv(1.0) is None
    clock.t_s = ECHO_WINDOW_S + 0.2  # the first send's time is up; the second's is not
    inner.rx.append(frame(0x100, b"\x01"))
    assert bus.recv(1.0) is None
    assert bus.remembered == 0


def test_memory_is_bounded_by_the_window_without_any_receive():
    bus, _, clock = make_bus(echo=False)
    for i in range(10_000):
        clock.t_s = i * 0.001
        bus.send(frame(0x100, i.to_bytes(2, "big")))
    assert bus.remembered <= ECHO_WINDOW_S / 0.001 + 1
    assert len(bus._sent) <= ECHO_WINDOW_S / 0.001 + 1


def lines_per_receive(sent: int, received: int = 50) -> float:
    """Lines of multicast.py run per foreign frame received while ``sent`` echoes are awaited."""
    bus, inner, _ = make_bus(echo=False)
    for i in range(sent):
        bus.send(frame(0x200, i.to_bytes(4, "big")))
    for i in range(received):
        inner.rx.append(frame(0x300, i.to_bytes(4, "big")))
    count = 0

    def tracer(f: FrameType, event: str, arg: Any) -> Any:
        nonlocal count
        if f.f_code.co_filename != multicast.__file__:
            return None
        if event == "line":
            count += 1
        return tracer

    previous = sys.gettrace()
    sys.settrace(tracer)
    try:
        got = [bus.recv(1.0) for _ in range(received)]
    finally:
        sys.settrace(previous)
    assert all(m is not None for m in got)
    return count / received


def test_echo_suppression_work_does_not_grow_with_frames_sent():
    few, many = lines_per_receive(10), lines_per_receive(5_000)
    assert few < 60, few
    assert many <= few + 1, (few, many)  # a scan of the sends would run ~10 000 lines here


def _rmem_max() -> int:
    try:
        return int(Path("/proc/sys/net/core/rmem_max").read_text())
    except OSError:
        return 0


@pytest.mark.skipif(_rmem_max() < multicast.RCVBUF_BYTES,
                    reason="net.core.rmem_max caps the receive buffer below RCVBUF_BYTES")
def test_a_burst_of_a_full_bus_for_a_second_is_held_until_read():
    """1 800 frames (one second of a full 250 kbit/s bus) sent while the receiver does not read
    all arrive: Linux's default receive buffer holds only ≈ 256 of these datagrams."""
    group = "239.74.201.7"
    rx = multicast.open_udp_multicast(group)
    tx = can.Bus(interface="udp_multicast", channel=group)
    try:
        multicast.pin_to_loopback(tx, group)
        for k in range(1800):
            tx.send(can.Message(arbitration_id=0x18EA0000 | k % 250, data=b"\x14\xf0\x01",
                                is_extended_id=True))
        got = 0
        while rx.recv(0.05) is not None:
            got += 1
        assert got == 1800
    finally:
        tx.shutdown()
        rx.shutdown()


def test_the_receive_buffer_is_never_shrunk():
    """A socket that already has a larger buffer than asked keeps it."""
    bus = can.Bus(interface="udp_multicast", channel="239.74.201.8")
    try:
        before = multicast.enlarge_receive_buffer(bus, 1 << 21)
        assert multicast.enlarge_receive_buffer(bus, 1 << 16) == before
    finally:
        bus.shutdown()
