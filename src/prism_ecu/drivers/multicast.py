"""A cross-process CAN bus without vcan0: python-can's ``udp_multicast`` kept on the loopback.

python-can's ``udp_multicast`` interface (docs: "Multicast IP Interface"; it needs the
``msgpack`` package) joins the group on the default interface and hears its own frames back,
because the socket that sends is also a member of the group. Two changes make it behave like a
CAN controller on a bus of processes on this machine:

- IPv4 groups are pinned to the loopback (``IP_MULTICAST_IF`` and the group membership on
  127.0.0.1, the membership on the default interface dropped), so frames never leave the machine
  and a host without a default route works too; IPv6 groups are left as python-can opens them.
- Frames this bus sent are not received back (a CAN controller does not report its own frames
  unless asked, and an ISO 11783 node that hears its own address claim would take it for a
  rival's).
- The socket's receive buffer is enlarged to ``RCVBUF_BYTES``. With Linux's default
  (``net.core.rmem_default``, 208 KiB) a socket holds only 256 of these datagrams (measured:
  each small datagram costs ≈ 830 bytes of buffer), i.e. 0.14 s of a full 250 kbit/s bus
  (≈ 1 800 frames/s): a process descheduled that long on a loaded machine loses frames in the
  kernel (``/proc/net/udp``'s drops column) although it keeps up on average. Asking for 1 MiB
  (the kernel doubles the request, within ``net.core.rmem_max``) holds ≈ 2 500 of them: 1.4 s
  of a full bus.
"""

from __future__ import annotations

import contextlib
import ipaddress
import socket
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import can

DEFAULT_GROUP_IPV4 = "239.74.163.2"  # python-can's UdpMulticastBus.DEFAULT_GROUP_IPv4
DEFAULT_PORT = 43113  # python-can's default port of the interface
ECHO_WINDOW_S = 2.0  # a sent frame not heard back within this long is forgotten
LOOPBACK_IPV4 = "127.0.0.1"
IP_MULTICAST_ALL = 49  # Linux <linux/in.h>: 0 = hear only the groups this socket joined
RCVBUF_BYTES = 1 << 20  # receive buffer asked for (see the module docstring)


def pin_to_loopback(bus: can.BusABC, group: str) -> None:
    """Move an IPv4 ``udp_multicast`` bus's sending and membership to the loopback interface."""
    sock: socket.socket = bus._multicast._socket  # type: ignore[attr-defined]
    group_b = socket.inet_aton(group)
    with contextlib.suppress(OSError):  # joined on the default interface: leave it
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_DROP_MEMBERSHIP,
                        group_b + socket.inet_aton("0.0.0.0"))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton(LOOPBACK_IPV4))
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                    group_b + socket.inet_aton(LOOPBACK_IPV4))
    with contextlib.suppress(OSError):  # Linux only: other groups on the same port stay apart
        sock.setsockopt(socket.IPPROTO_IP, IP_MULTICAST_ALL, 0)


def enlarge_receive_buffer(bus: can.BusABC, rcvbuf_bytes: int = RCVBUF_BYTES) -> int:
    """Ask for a receive buffer of ``rcvbuf_bytes`` on a ``udp_multicast`` bus's socket (never
    shrinks it); returns the size the kernel granted (it may cap the request)."""
    sock: socket.socket = bus._multicast._socket  # type: ignore[attr-defined]
    if sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) < rcvbuf_bytes:
        with contextlib.suppress(OSError):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
    return int(sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF))


def is_ipv4_group(channel: str) -> bool:
    """True for an IPv4 multicast address (224.0.0.0/4)."""
    try:
        return ipaddress.ip_address(channel).version == 4
    except ValueError:
        return False


EchoKey = tuple[int, bytes, bool, bool, bool, bool]  # id, data, extended, remote, error, FD


def echo_key(msg: can.Message) -> EchoKey:
    """What an echo has in common with the frame sent (python-can's multicast codec keeps all)."""
    return (msg.arbitration_id, bytes(msg.data), bool(msg.is_extended_id),
            bool(msg.is_remote_frame), bool(msg.is_error_frame), bool(msg.is_fd))


class EchoFreeBus(can.BusABC):
    """Wraps a bus that hears its own transmissions and drops those echoes on receive.

    Each frame sent is remembered for ``ECHO_WINDOW_S``; a received frame equal to one of them
    (``echo_key``) is that frame's echo and consumes the oldest such send. The look-up is O(1)
    per received frame (a dict of per-key FIFOs of send numbers); expiry walks one deque of all
    sends in order, amortised O(1) per send, so a fast sender does not pay per frame heard.
    """

    def __init__(self, inner: can.BusABC, clock: Callable[[], float] = time.monotonic,
                 **kwargs: Any) -> None:
        self._inner = inner
        self._clock = clock
        self._sent: deque[tuple[float, int, EchoKey]] = deque()  # (t_s, send number, key)
        self._pending: dict[EchoKey, deque[int]] = {}  # key → its unconsumed send numbers
        self._count = 0
        super().__init__(channel=inner.channel_info, **kwargs)
        self.channel_info = inner.channel_info

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send through the inner bus and remember the frame, to drop its echo."""
        self._inner.send(msg, timeout)
        now_s = self._clock()
        self._expire(now_s)
        key = echo_key(msg)
        self._count += 1
        self._sent.append((now_s, self._count, key))
        self._pending.setdefault(key, deque()).append(self._count)

    @property
    def remembered(self) -> int:
        """Sends whose echo is still awaited (for tests and diagnostics)."""
        return sum(len(q) for q in self._pending.values())

    def _expire(self, now_s: float) -> None:
        """Forget sends older than the echo window (their echo, if any, was consumed or lost)."""
        cutoff_s = now_s - ECHO_WINDOW_S
        while self._sent and self._sent[0][0] < cutoff_s:
            _, number, key = self._sent.popleft()
            queue = self._pending.get(key)
            # Echoes consume a key's oldest send first, so an expired send still pending is
            # at its queue's head; if it is not there its echo came already.
            if queue and queue[0] == number:
                queue.popleft()
                if not queue:
                    del self._pending[key]

    def _is_echo(self, msg: can.Message) -> bool:
        self._expire(self._clock())
        key = echo_key(msg)
        queue = self._pending.get(key)
        if not queue:
            return False
        queue.popleft()  # its entry in _sent is skipped when it expires
        if not queue:
            del self._pending[key]
        return True

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(end - time.monotonic(), 0.0)
            msg = self._inner.recv(left)
            if msg is None:
                return None, False
            if not self._is_echo(msg):
                return msg, False
            if end is not None and time.monotonic() >= end:
                return None, False

    def fileno(self) -> int:
        """The inner bus's file descriptor (for select-based notifiers)."""
        return self._inner.fileno()

    def shutdown(self) -> None:
        """Shut the inner bus down."""
        self._inner.shutdown()
        super().shutdown()


def local_udp_multicast(inner: can.BusABC, channel: str) -> can.BusABC:
    """An opened ``udp_multicast`` bus made local (IPv4: on the loopback) and echo-free."""
    try:
        if is_ipv4_group(channel):
            pin_to_loopback(inner, channel)
        enlarge_receive_buffer(inner)
    except OSError:
        inner.shutdown()
        raise
    return EchoFreeBus(inner)


def open_udp_multicast(channel: str = DEFAULT_GROUP_IPV4, **kwargs: Any) -> can.BusABC:
    """A ``udp_multicast`` bus on ``channel`` (IPv4: on the loopback) without its own echoes."""
    return local_udp_multicast(can.Bus(interface="udp_multicast", channel=channel, **kwargs),
                               channel)
