"""benchmarks/bcm.py's measuring parts, sans I/O: the broadcast-manager port (task started by
the slot's send, data replaced by modify_data, stopped when the fix goes invalid), the
lateness / repeat statistics against the slot grid and the candump log parser."""

from __future__ import annotations

import functools
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import can
import numpy as np
import pytest

from prism_ecu.isobus.frame import CanFrame, J1939Id

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"
ID_129025 = J1939Id(2, 129025, 128).to_can_id()
ID_OTHER = J1939Id(6, 126992, 128).to_can_id()


@functools.cache
def _bcm() -> ModuleType:
    sys.path.insert(0, str(BENCH))
    try:
        spec = importlib.util.spec_from_file_location("bcm_bench", BENCH / "bcm.py")
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules["bcm_bench"] = mod  # its dataclasses look their module up
        spec.loader.exec_module(mod)
        return mod
    finally:
        sys.path.remove(str(BENCH))


class FakeTask:
    """What python-can's CyclicSendTask is asked to do."""

    def __init__(self, msg: can.Message, period_s: float) -> None:
        self.data = [bytes(msg.data)]
        self.period_s = period_s
        self.stopped = False

    def modify_data(self, msg: can.Message) -> None:
        self.data.append(bytes(msg.data))

    def stop(self) -> None:
        self.stopped = True


class FakeBus:
    """CAN_RAW writes and started BCM tasks, recorded."""

    def __init__(self) -> None:
        self.written: list[bytes] = []
        self.tasks: list[FakeTask] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.written.append(bytes(msg.data))

    def send_periodic(self, msg: can.Message, period: float) -> FakeTask:
        task = FakeTask(msg, period)
        self.tasks.append(task)
        return task


def _frame(can_id: int, value: int) -> CanFrame:
    return CanFrame(can_id, bytes([value] * 8))


def _port(mode: str) -> tuple[object, FakeBus]:
    bus = FakeBus()
    port = _bcm().BcmBenchPort(bus, "vcan0", {129025: 0.1})
    port.set_mode(mode)
    return port, bus


def test_direct_mode_writes_every_frame() -> None:
    port, bus = _port("direct")
    port.hand_over(_frame(ID_129025, 1))  # a pre-build: nothing for the kernel
    assert port.send(_frame(ID_129025, 1)) and port.send(_frame(ID_129025, 1))
    assert bus.written == [bytes([1] * 8)] * 2 and not bus.tasks


def test_bcm_task_starts_at_the_slot_send_and_takes_each_build() -> None:
    port, bus = _port("bcm")
    port.hand_over(_frame(ID_129025, 1))  # before the task runs: nothing to update
    assert not bus.tasks
    port.send(_frame(ID_129025, 1))  # the first slot's send starts the task
    (task,) = bus.tasks
    assert task.period_s == 0.1 and bus.written == []
    port.hand_over(_frame(ID_129025, 2))  # the next pre-build replaces the kernel's data
    port.send(_frame(ID_129025, 2))  # … and the slot's send of the same frame is absorbed
    port.send(_frame(ID_129025, 3))  # a late rebuild replaces it again
    assert task.data == [bytes([v] * 8) for v in (1, 2, 3)]
    assert (port.stats.written, port.stats.handed, port.stats.absorbed) == (1, 2, 1)
    port.send(_frame(ID_OTHER, 9))  # not a rapid PGN: written as always
    assert bus.written == [bytes([9] * 8)]


def test_bcm_task_is_stopped_when_the_mode_changes_or_the_fix_goes() -> None:
    port, bus = _port("bcm")
    port.send(_frame(ID_129025, 1))
    port.stop(ID_129025)  # what the runtime hook does when a pre-build has no frame
    assert bus.tasks[0].stopped
    port.send(_frame(ID_129025, 2))  # valid again: a new task, started by this send
    assert len(bus.tasks) == 2 and not bus.tasks[1].stopped
    port.set_mode("direct")
    assert bus.tasks[1].stopped


def test_lateness_is_measured_against_the_slot_grid() -> None:
    bcm = _bcm()
    anchor, period = 100.0, 0.1
    late_ms = np.array([0.5, 2.0, 60.0, -0.3, 0.7])  # -0.3: the clocks' error, not early
    ts = anchor + period * np.arange(1, 6) + late_ms / 1000.0
    st = bcm._stats(ts, [b"a", b"b", b"b", b"c", b"d"], anchor, period)
    assert st["late50"] == pytest.approx(0.7)
    assert st["latemax"] == pytest.approx(60.0)  # more than half a period late, not early
    assert st["repeats"] == 1
    assert st["max"] == pytest.approx(60.3)  # intervals 101.5, 158, 39.7, 101 ms
    assert st["mean"] == pytest.approx(100.05)
    assert st["p99"] == pytest.approx(np.percentile(np.abs(np.diff(late_ms)), 99), abs=1e-6)


def test_candump_log_lines_are_parsed(tmp_path: Path) -> None:
    bcm = _bcm()
    text = ("(1734540000.100200) vcan0 09F80180#0102030405060708\n"
            "(1734540000.200300) vcan0 123#00\n"  # 11-bit: not ours
            "garbage\n")
    path = tmp_path / "candump.log"
    path.write_text(text)
    frames = bcm._read_candump(path)
    assert frames == [(1734540000.1002, 0x09F80180, bytes(range(1, 9)))]
