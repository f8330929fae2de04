"""The bus monitor decodes what the ECU sends and measures rates per source."""

from prism_ecu.tool.monitor import BusMonitor


def test_monitor_shows_the_ecu_position_and_rates(harness):
    h = harness()
    h.run(25.0)
    mon = BusMonitor()
    for f in h.frames():
        mon.feed(f, f.timestamp_s)
    now = h.clock.now_s()
    view = mon.sources[128]
    assert abs(view.rate_hz(129025, now) - 10.0) < 0.3
    assert abs(view.rate_hz(65267, now) - 5.0) < 0.2
    text = "\n".join(mon.render(now))
    assert "source 128 (0x80)" in text and "method RTK_FIXED" in text
    assert "129025 lat 48.40" in text
    assert mon.feed(type(h.frames()[0])(0x18FFFF01, b"\x01"), now) is None  # foreign PGN
