"""RtsLineDecoder: CR/LF handling across chunks, arrival stamps, bounded lines, counters and
kept rejections, the GSI unit lock, face II, GeoCOM in the stream, and a round trip of generated
positions against ``cartesian_to_polar``. All times are given, nothing reads a clock."""

import math

import numpy as np
import pytest

from prism_ecu.fusion.polar import cartesian_to_polar, polar_to_cartesian
from prism_ecu.sources import geocom, gsi
from prism_ecu.sources.gsi import GsiUnit
from prism_ecu.sources.rts_lines import (
    EXCERPT_CHARS,
    REASON_INTERNAL,
    RtsLineCounters,
    RtsLineDecoder,
)

GON = math.pi / 200.0
LINE = gsi.format_polar_block("1", 123.4567 * GON, 90.1234 * GON, 12.3456,
                              reflector_height_m=1.5).encode()
LINE_B = gsi.format_polar_block("2", 10.0 * GON, 95.0 * GON, 30.0).encode()


def decode_all(data: bytes, t: float = 1.0, **kw) -> tuple[list, RtsLineDecoder]:
    dec = RtsLineDecoder(**kw)
    return dec.feed(data, t), dec


def as_tuple(e) -> tuple[float, float, float]:
    return (e.D_m, e.Hz_rad, e.V_rad)


def test_a_gsi_line_becomes_an_event_with_arrival_time_and_no_epoch():
    events, dec = decode_all(LINE + b"\r\n", t=12.5)
    (e,) = events
    assert math.isnan(e.t_epoch_s) and e.t_arrival_s == 12.5
    assert as_tuple(e) == (12.3456, pytest.approx(123.4567 * GON), pytest.approx(90.1234 * GON))
    c = dec.counters
    assert (c.lines_completed, c.observations_decoded, c.gsi_polar_observations) == (1, 1, 1)
    assert c.lines_rejected == 0 and c.empty_lines == 0 and c.bytes_received == len(LINE) + 2


@pytest.mark.parametrize("sep", [b"\r", b"\n", b"\r\n"])
def test_every_terminator_alone(sep):
    events, dec = decode_all(LINE + sep + LINE_B + sep)
    assert len(events) == 2 and dec.counters.empty_lines == 0


def test_mixed_terminators_and_blank_lines():
    data = b"\r\n" + LINE + b"\r" + LINE_B + b"\n" + LINE + b"\r\n\r\n" + LINE_B + b"\n\r"
    events, dec = decode_all(data)
    assert [e.D_m for e in events] == [12.3456, 30.0, 12.3456, 30.0]
    assert dec.counters.empty_lines == 3  # leading CRLF, the doubled CRLF, the trailing CR
    assert dec.counters.lines_rejected == 0


def test_crlf_split_across_chunks_is_one_terminator():
    dec = RtsLineDecoder()
    assert len(dec.feed(LINE + b"\r", 1.0)) == 1
    assert dec.feed(b"", 1.5) == []  # a pyserial read timeout in between
    assert dec.feed(b"\n", 2.0) == [] and dec.counters.empty_lines == 0
    assert dec.feed(b"\n", 3.0) == [] and dec.counters.empty_lines == 1


def test_byte_by_byte_feeding_equals_one_chunk_and_stamps_the_completing_chunk():
    data = LINE + b"\r\n" + LINE_B + b"\n"
    whole, _ = decode_all(data)
    dec = RtsLineDecoder()
    events = []
    for i in range(len(data)):
        events += dec.feed(data[i:i + 1], float(i))
    assert [as_tuple(e) for e in events] == [as_tuple(e) for e in whole]
    assert [e.t_arrival_s for e in events] == [float(len(LINE)), float(len(data) - 1)]


def test_partial_line_waits_for_its_terminator():
    dec = RtsLineDecoder()
    assert dec.feed(LINE[:40], 1.0) == [] and dec.pending_bytes == 40
    (e,) = dec.feed(LINE[40:] + b"\n", 2.0)
    assert e.t_arrival_s == 2.0 and dec.pending_bytes == 0


def test_overlong_garbage_is_dropped_counted_and_the_next_line_decodes():
    dec = RtsLineDecoder(max_line_bytes=400)
    junk = b"x" * 1000
    assert dec.feed(junk[:300], 1.0) == []
    assert dec.feed(junk[300:], 2.0) == []
    (e,) = dec.feed(b"\n" + LINE + b"\n", 3.0)
    c = dec.counters
    assert c.rejected_by_reason == {"overlong_line": 1} and c.overlong_bytes_dropped == 1000
    assert len(dec.recent_rejections[-1].excerpt) <= EXCERPT_CHARS and e.D_m == 12.3456


def test_rejections_are_counted_per_reason_and_the_last_n_kept_truncated():
    bad = [b"hello", b"\xff\xfe" + LINE, LINE.replace(b"31..06", b"31..09"),
           LINE.replace(b" 22.322", b"  22.322"), b"%R1P,0,0:1292,0,0,0", b"%R1P,0,0:0,1"]
    dec = RtsLineDecoder(recent_rejections=3)
    for i, line in enumerate(bad * 2):
        dec.feed(line + b"\n", float(i))
    c = dec.counters
    assert c.observations_decoded == 0 and c.lines_rejected == 12
    assert c.rejected_by_reason == {"unknown_format": 2, "non_ascii": 2, "gsi_unit": 2,
                                    "gsi_syntax": 2, "geocom_return_code": 2,
                                    "geocom_parameters": 2}
    assert c.geocom_return_codes == {"TMC_DIST_ERROR": 2, "GRC_OK": 2}
    kept = list(dec.recent_rejections)
    assert [r.t_arrival_s for r in kept] == [9.0, 10.0, 11.0]
    assert kept[1].reason == "geocom_return_code" and "TMC_DIST_ERROR" in kept[1].detail
    assert all(len(r.excerpt) <= EXCERPT_CHARS for r in kept)
    assert REASON_INTERNAL not in c.rejected_by_reason


def test_counters_say_what_they_count():
    names = set(RtsLineCounters.__dataclass_fields__)
    assert {"bytes_received", "lines_completed", "empty_lines", "observations_decoded",
            "lines_rejected", "rejected_by_reason", "overlong_bytes_dropped"} <= names


def test_a_unit_digit_flip_is_caught_by_the_stream_unit_lock():
    plain = gsi.format_polar_block("1", 1.0, 1.5, 100.0).encode()  # only 31 carries a unit
    flipped = plain.replace(b"31..06", b"31..07")  # 0x36 → 0x37: 0.1 mm → 0.0001 ft
    assert isinstance(gsi.decode_block(flipped.decode()), gsi.GsiPolar)  # valid on its own
    events, dec = decode_all(plain + b"\n" + flipped + b"\n" + plain + b"\n")
    assert [e.D_m for e in events] == [100.0, 100.0]
    assert dec.counters.rejected_by_reason == {"unit_changed": 1}


def test_a_lasting_unit_change_relocks_after_n_lines():
    gon = gsi.format_polar_block("1", 1.0, 1.5, 100.0).encode() + b"\n"
    deg = gsi.format_polar_block("1", 1.0, 1.5, 100.0, angle_unit=GsiUnit.DEGREE).encode()
    events, dec = decode_all(gon + (deg + b"\n") * 6, unit_relock_lines=5)
    assert len(events) == 3  # gon, then the 5th and 6th degree lines
    assert dec.counters.rejected_by_reason == {"unit_changed": 4}
    assert dec.counters.unit_relocks == 1


def test_configured_units_never_relock():
    deg = gsi.format_polar_block("1", 1.0, 1.5, 100.0, angle_unit=GsiUnit.DEGREE).encode()
    events, dec = decode_all((deg + b"\n") * 8, angle_unit=GsiUnit.GON,
                             distance_unit=GsiUnit.TENTH_MILLIMETRE)
    assert events == [] and dec.counters.rejected_by_reason == {"unit_changed": 8}


def test_millimetre_lock_is_not_mistaken_for_unset():
    mm = gsi.format_cartesian_block("1", 1.0, 2.0, 3.0, distance_unit=GsiUnit.MILLIMETRE)
    pol = gsi.format_polar_block("1", 1.0, 1.5, 100.0, distance_unit=GsiUnit.MILLIMETRE)
    tenth = gsi.format_polar_block("1", 1.0, 1.5, 100.0)
    events, dec = decode_all(f"{mm}\n{pol}\n{tenth}\n".encode())
    assert len(events) == 2 and dec.counters.rejected_by_reason == {"unit_changed": 1}


def test_face_two_becomes_the_same_direction_in_face_one():
    hz, v, d = 50.0 * GON, 95.0 * GON, 40.0
    face1 = gsi.format_polar_block("1", hz, v, d).encode()
    face2 = gsi.format_polar_block("1", hz + math.pi, 2 * math.pi - v, d).encode()
    (e1, e2), dec = decode_all(face1 + b"\n" + face2 + b"\n")
    assert dec.counters.face_two_observations == 1
    p1 = polar_to_cartesian(e1.D_m, e1.Hz_rad, e1.V_rad)
    p2 = polar_to_cartesian(e2.D_m, e2.Hz_rad, e2.V_rad)
    assert np.allclose(p1, p2, atol=1e-9) and e2.V_rad <= math.pi


def test_cartesian_block_maps_e_n_h_to_x_y_z():
    line = gsi.format_cartesian_block("5", -3.25, 7.5, 1.125, reflector_height_m=1.5)
    (e,), dec = decode_all(line.encode() + b"\r\n")
    D, Hz, V = cartesian_to_polar((-3.25, 7.5, 1.125))
    assert as_tuple(e) == (float(D), float(Hz), float(V))
    assert dec.counters.gsi_cartesian_observations == 1


def test_polar_words_win_over_cartesian_ones_in_a_mixed_block():
    line = ("11....+000P0007 21.324+24943030 22.324+08336237 31..06+00073493 "
            "51....+0000+000 81..06-00068507 82..06-00025318 83..06+00020301 87..16+00000000")
    (e,), _ = decode_all(line.encode() + b"\n")
    assert e.D_m == 7.3493


def test_target_at_the_origin_is_rejected():
    line = gsi.format_cartesian_block("5", 0.0, 0.0, 0.0)
    events, dec = decode_all(line.encode() + b"\n")
    assert events == [] and dec.counters.rejected_by_reason == {"target_at_origin": 1}


def test_geocom_simple_mea_in_the_stream_with_warning_flag():
    data = (b"%R1P,0,0:0,1.0,1.5,20.0\r\n%R1P,0,0:1284,1.1,1.5,20.0\r\n"
            b"%R1P,0,0:1292,0,0,0\r\n")
    dec = RtsLineDecoder()
    obs = dec.feed_observations(data, 4.0)
    assert [o.warning for o in obs] == [None, "TMC_ACCURACY_GUARANTEE"]
    assert [o.source for o in obs] == ["geocom_simple_mea"] * 2
    assert as_tuple(obs[0].event) == (20.0, 1.0, 1.5)
    c = dec.counters
    assert (c.geocom_observations, c.geocom_warning_observations) == (2, 1)
    assert c.geocom_return_codes == {"GRC_OK": 1, "TMC_ACCURACY_GUARANTEE": 1,
                                     "TMC_DIST_ERROR": 1}


def test_geocom_coordinate_replies_when_configured():
    params = ("3.0", "4.0", "1.5", "1000", "3.1", "4.1", "1.5", "1010")
    line = geocom.format_reply(0, params).encode() + b"\n"
    (o,) = RtsLineDecoder(geocom_rpc=geocom.GET_COORDINATE).feed_observations(line, 1.0)
    D, Hz, V = cartesian_to_polar((3.0, 4.0, 1.5))
    assert as_tuple(o.event) == (float(D), float(Hz), float(V))
    assert o.instrument_time_ms == 1000 and o.source == "geocom_coordinate"
    events, dec = decode_all(line)  # default: 2108 expected, 8 parameters are wrong
    assert events == [] and dec.counters.rejected_by_reason == {"geocom_parameters": 1}
    with pytest.raises(ValueError):
        RtsLineDecoder(geocom_rpc=2116)


def test_round_trip_generated_positions_polar_gsi16():
    """Positions → cartesian_to_polar → GSI-16 (1e-5 gon, 0.01 mm) → decoder → same polar."""
    rng = np.random.default_rng(5)
    p = rng.uniform([-800, -800, -30], [800, 800, 30], size=(300, 3))
    D, Hz, V = cartesian_to_polar(p)
    lines = [gsi.format_polar_block(str(i), hz, v, d,
                                    distance_unit=GsiUnit.HUNDREDTH_MILLIMETRE)
             for i, (d, hz, v) in enumerate(zip(D, Hz, V, strict=True))]
    events, dec = decode_all("\r\n".join(lines).encode() + b"\r\n")
    assert len(events) == len(p) and dec.counters.lines_rejected == 0
    got = np.array([as_tuple(e) for e in events])
    half_gon_step = 0.5e-5 * GON
    assert np.max(np.abs(got[:, 0] - D)) <= 0.5e-5 + 1e-12
    assert np.max(np.abs(np.angle(np.exp(1j * (got[:, 1] - Hz))))) <= half_gon_step + 1e-15
    assert np.max(np.abs(got[:, 2] - V)) <= half_gon_step + 1e-15
    back = polar_to_cartesian(got[:, 0], got[:, 1], got[:, 2])
    assert np.max(np.linalg.norm(back - p, axis=1)) < 0.2e-3  # 1e-5 gon at 1.1 km ≈ 0.2 mm


def test_round_trip_generated_positions_cartesian_gsi16_and_gsi8():
    """Cartesian blocks: the event is exactly cartesian_to_polar of the coded E, N, H."""
    rng = np.random.default_rng(6)
    p = np.round(rng.uniform([-900, -900, -40], [900, 900, 40], size=(200, 3)), 4)
    for gsi16 in (True, False):
        lines = [gsi.format_cartesian_block("7", *xyz, gsi16=gsi16,
                                            distance_unit=GsiUnit.TENTH_MILLIMETRE)
                 for xyz in p]
        events, _ = decode_all("\n".join(lines).encode() + b"\n")
        D, Hz, V = cartesian_to_polar(p)
        got = np.array([as_tuple(e) for e in events])
        assert np.array_equal(got, np.stack([D, Hz, V], axis=1))
