"""Session log: format round trip, robustness, and a recorded live session (simulated devices
on fake links, simulated clock) that replays to the same broadcast and exports to CSVs that
``prism-ecu process`` accepts."""

import gzip
import math
from datetime import UTC, datetime
from types import SimpleNamespace

import can
import numpy as np
import pytest

from prism_ecu.cli.main import main
from prism_ecu.clock import SimulatedClock
from prism_ecu.config.model import parse_config, with_overrides
from prism_ecu.drivers.live import LiveSource
from prism_ecu.drivers.serial_port import SerialLink
from prism_ecu.drivers.session_log import (
    META_UTC,
    LogRecord,
    ReplaySource,
    SessionLogError,
    SessionLogWriter,
    decode_session,
    log_utc_at,
    read_session_log,
)
from prism_ecu.harness.session import run_source_session
from prism_ecu.io.csv_files import read_columns, read_rts_csv
from prism_ecu.io.toml_write import dump_toml
from prism_ecu.nmea2000.pgn129029 import GnssMethod
from prism_ecu.sim import simulate, truth_at
from prism_ecu.simdev.devices import DeviceSettings, Endpoint, board_script, cs20_script
from prism_ecu.sources.board_link import BoardLinkEncoder
from prism_ecu.tool.monitor import BusMonitor

UTC0 = datetime(2025, 6, 1, 12, 0, 0, tzinfo=UTC)
T_START = 100.0  # simulated runtime clock at the start of the live run


@pytest.mark.parametrize("name", ["s.log", "s.log.gz"])
def test_round_trip_is_exact(tmp_path, name):
    path = tmp_path / name
    with SessionLogWriter(path, {"rts": "socket://127.0.0.1:1", META_UTC: "x 1.0"}) as w:
        w.event(0.1, "rts.open", "socket://127.0.0.1:1")
        w.data(0.1 + 1e-9, "rts", b"*110001+\r\n")
        w.data(1 / 3, "board", bytes(range(256)))
        w.data(0.5, "board", b"")  # empty chunks are not written
        w.data(0.6, "board.tx", b"\x00\x01")
        w.event(2.0, "board.lost", "SerialException: read failed\nsecond line")
    log = read_session_log(path)
    assert log.meta == {"rts": "socket://127.0.0.1:1", META_UTC: "x 1.0"}
    assert log.records == [
        LogRecord(0.1, "rts.open", b"", "socket://127.0.0.1:1"),
        LogRecord(0.1 + 1e-9, "rts", b"*110001+\r\n"),
        LogRecord(1 / 3, "board", bytes(range(256))),
        LogRecord(0.6, "board.tx", b"\x00\x01"),
        LogRecord(2.0, "board.lost", b"", "SerialException: read failed\\nsecond line")]
    assert log.duration_s == pytest.approx(1.9) and not log.truncated_tail
    if name.endswith(".gz"):
        with gzip.open(path) as fh:
            assert fh.read().startswith(b"# prism-ecu session log 1\n")


def test_a_cut_off_last_line_is_tolerated_a_bad_line_elsewhere_is_not(tmp_path):
    path = tmp_path / "s.log"
    with SessionLogWriter(path) as w:
        w.data(1.0, "rts", b"abc")
    path.write_text(path.read_text() + "1.5 board 00ff1")  # killed mid-line
    log = read_session_log(path)
    assert len(log.records) == 1 and log.truncated_tail
    path.write_text(path.read_text() + "\n2.0 rts 00\n")
    with pytest.raises(SessionLogError, match=r"s\.log:3: odd number"):
        read_session_log(path)
    bad = tmp_path / "bad.log"
    bad.write_text("t,gx,gy\n")
    with pytest.raises(SessionLogError, match="not a prism-ecu session log"):
        read_session_log(bad)
    with SessionLogWriter(bad) as w, pytest.raises(ValueError, match="unknown"):
        w.data(0.0, "gnss", b"x")


class FakePort:
    def __init__(self):
        self.buf = bytearray()

    def read(self, size=1):
        out = bytes(self.buf[:size])
        del self.buf[:size]
        return out

    def write(self, data):
        pass

    def close(self):
        pass


class Devices:
    """The simulated CS20 and board behind fake ports, fed as the runtime clock advances:
    an item scripted at simulator time t reaches the host at T_START + t + 0.4 ms."""

    def __init__(self, sim):
        self.rts = Endpoint("rts", cs20_script(sim))
        self.board = Endpoint("board", board_script(sim, DeviceSettings()), BoardLinkEncoder())
        self.ports = {"rts": FakePort(), "board": FakePort()}

    def link(self, name):
        return SerialLink(name, opener=lambda url, **kw: self.ports[url])

    def feed(self, now_s):
        t = now_s - T_START - 0.0004
        self.ports["rts"].buf += self.rts.take_due(t)
        self.ports["board"].buf += self.board.take_due(t)


class FeedingSource:
    """LiveSource whose devices are advanced to the runtime clock before every poll."""

    def __init__(self, live, devices):
        self.live, self.devices = live, devices

    def poll(self, now_s):
        self.devices.feed(now_s)
        return self.live.poll(now_s)

    def source_time(self, now_s):
        return self.live.source_time(now_s)

    @property
    def finished(self):
        return False


def run_ecu(config, source, clock, duration_s, channel, utc_start, **kw):
    """Run the ECU and collect every RTK-fixed 129029 as (time of day s, lat, lon, h)."""
    fixes = []

    def on_message(src, pgn, values, now):
        if pgn == 129029 and values["method"] == GnssMethod.RTK_FIXED:
            fixes.append((values["time_s"], values["latitude_deg"], values["longitude_deg"],
                          values["altitude_m"]))

    ecu_bus = can.Bus(interface="virtual", channel=channel)
    mon_bus = can.Bus(interface="virtual", channel=channel)
    try:
        result = run_source_session(config, source, clock, ecu_bus, mon_bus, duration_s,
                                    monitor=BusMonitor(), on_message=on_message,
                                    utc_start=utc_start, **kw)
    finally:
        ecu_bus.shutdown()
        mon_bus.shutdown()
    return result, np.array(fixes)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A 36 s pole session recorded live (deterministic: simulated clock, fake links)."""
    tmp = tmp_path_factory.mktemp("session")
    sim = simulate("pole", 1, motion="axes", max_tilt_rate_deg_s=15.0, duration_s=36.0)
    config = with_overrides(parse_config(sim.config), {"output": {"rate_129029_hz": 5.0}})
    (tmp / "config.toml").write_text(dump_toml(sim.config))
    devices = Devices(sim)
    path = tmp / "session.log"
    writer = SessionLogWriter(path, {META_UTC: f"{UTC0.isoformat()} {T_START!r}",
                                     "rts": "rts", "board": "board"})
    live = LiveSource(devices.link("rts"), devices.link("board"), recorder=writer)
    clock = SimulatedClock(T_START)
    result, fixes = run_ecu(config, FeedingSource(live, devices), clock, 36.5, "log-live", UTC0)
    live.close()
    return SimpleNamespace(sim=sim, config=config, tmp=tmp, path=path, result=result,
                           fixes=fixes, live=live)


def test_replay_as_fast_as_possible_reproduces_the_live_broadcast(recorded):
    config, path, live_result, live_fixes = (recorded.config, recorded.path, recorded.result,
                                             recorded.fixes)
    assert len(live_fixes) >= 40  # RTK-fixed 129029 after calibration, at 5 Hz
    log = read_session_log(path)
    assert log_utc_at(log, T_START) == UTC0
    clock = SimulatedClock(0.0)
    source = ReplaySource(log, clock.now_s())
    result, fixes = run_ecu(config, source, clock, log.duration_s + 0.5, "log-replay",
                            log_utc_at(log, log.records[0].t_s), stop_when_finished=False)
    assert source.finished
    assert result.runtime.imu_samples == live_result.runtime.imu_samples
    assert result.runtime.rts_samples == live_result.runtime.rts_samples
    # the same epochs with the same positions (129029 resolution: 1e-16°, 1e-6 m, 1e-4 s)
    live_set = {tuple(np.round(f, 9)) for f in live_fixes}
    replay_set = {tuple(np.round(f, 9)) for f in fixes}
    assert replay_set == live_set  # same chunks, same times, same decoders: identical
    st = source.status(clock.now_s())
    assert st.imu_samples == recorded.live.status(T_START + 36.5).imu_samples


def test_decode_session_gives_the_events_of_the_live_run(recorded):
    sim, path, live_result = recorded.sim, recorded.path, recorded.result
    imu, rts, dec = decode_session(read_session_log(path))
    assert len(imu) == live_result.runtime.imu_samples
    assert len(rts) == live_result.runtime.rts_samples == len(sim.rts)
    assert np.all(np.isnan(rts.t_s)) and rts.t_arrival_s is not None
    # one time base: host arrival = T_START + simulated arrival + 0.4 ms (1 ms poll grid)
    d = rts.t_arrival_s - T_START - sim.rts.t_arrival_s
    assert np.all((d >= 0.0004 - 1e-9) & (d <= 0.0014 + 1e-9))
    # IMU: the MCU clock (+30 ps/µs drift) mapped back to the least read latency, 1 ms here
    # (an item available 0.4 ms after its time is read at the next 1 ms step)
    e = imu.t_s - T_START - sim.imu.t_s
    assert np.abs(e[-1000:] - 0.001).max() < 1e-4
    assert dec.clock.status.synced


def test_export_writes_the_offline_contract_that_process_accepts(recorded, capsys):
    sim, tmp, path = recorded.sim, recorded.tmp, recorded.path
    out = tmp / "export"
    assert main(["export", str(path), "--out", str(out), "--config",
                 str(tmp / "config.toml")]) == 0
    assert "IMU samples" in capsys.readouterr().out
    rts = read_rts_csv(out / "rts.csv")
    assert np.all(np.isnan(rts.t_s)) and np.all(np.isfinite(rts.t_arrival_s))
    assert main(["process", "--imu", str(out / "imu.csv"), "--rts", str(out / "rts.csv"),
                 "--config", str(tmp / "config.toml"), "--out", str(tmp / "poi.csv")]) == 0
    poi = read_columns(tmp / "poi.csv")
    exported = read_columns(out / "poi.csv")
    np.testing.assert_array_equal(poi["poi_x"], exported["poi_x"])
    ok = poi["valid"] > 0
    # valid once the ESKF (which models the arrival jitter of these epochs) says so: 28.7 s
    assert ok.sum() >= 30
    # the offline result on the exported data matches the truth like the offline path does
    # (0.98 mm; 2.56 mm when the jitter of the epochs derived from arrival was ignored)
    t_sim = poi["t"][ok] - T_START
    truth = truth_at(sim.trajectory, t_sim, sim.lever_arm_imu_to_prism_m,
                     sim.lever_arm_imu_to_poi_m).p_poi_n_m
    err = np.column_stack([poi["poi_x"], poi["poi_y"], poi["poi_z"]])[ok] - truth
    assert math.sqrt(np.mean(np.sum(err ** 2, axis=1))) < 0.002
