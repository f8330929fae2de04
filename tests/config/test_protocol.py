"""Configuration protocol codecs: header, envelope, padding, value precision, parameter table,
and the single-frame messages against the DBC (decoded by cantools)."""

import math
import struct
from pathlib import Path

import cantools
import pytest
from hypothesis import given
from hypothesis import strategies as st

from prism_ecu.config import protocol as p
from prism_ecu.config.model import SCHEMA, ConfigError, parse_config, with_overrides

REPO = Path(__file__).resolve().parents[2]
H = p.Header(0)  # experimental manufacturer code, industry group 2
BASE = {"geometry": {"lever_arm_imu_to_prism_m": [0, 0, 0.0756],
                     "lever_arm_imu_to_poi_m": [0, 0, -0.992]}}


def pad(payload: bytes) -> bytes:
    return payload + b"\xff" * (8 - len(payload)) if len(payload) < 8 else payload


# --- header and envelope ---------------------------------------------------------------------

def test_header_bytes_follow_the_nmea2000_proprietary_layout():
    # config_protocol.md: manufacturer code 11 bits, reserved 2 bits (1s), industry code 3 bits, LE
    assert H.to_bytes() == bytes([0x00, 0x58])  # 0 | 0b11 << 11 | 2 << 13 = 0x5800
    assert p.Header(1407).to_bytes() == bytes([0x7F, 0x5D])  # Open-Agriculture: 0x57F | 0x5800
    assert p.Header(2046, 7).to_bytes() == bytes([0xFE, 0xFF])
    with pytest.raises(ValueError):
        p.Header(2047)  # NA (docs/network_management.md)
    with pytest.raises(ValueError):
        p.Header(0, 8)


def test_foreign_headers_and_replies_are_not_requests():
    body = bytes([p.Command.READ_STATUS, 1])
    assert p.decode_request(H, H.to_bytes() + body) == p.Request(2, 1, b"")
    assert p.decode_request(H, p.Header(1407).to_bytes() + body) is None
    assert p.decode_request(H, p.Header(0, 4).to_bytes() + body) is None  # marine IG
    assert p.decode_request(H, bytes([0x00, 0x18]) + body) is None  # IG 0
    assert p.decode_request(H, bytes([0x00, 0x40]) + body) is not None  # reserved bits 0: ok
    assert p.decode_request(H, H.to_bytes()) is None  # no command
    assert p.decode_request(H, H.to_bytes() + bytes([0x82, 1])) is None  # a reply
    assert p.decode_request(H, b"\x00") is None


def test_ack_and_nack_envelopes():
    ack = p.encode_ack(H, p.Command.SAVE, 7, struct.pack("<H", 3))
    assert ack.hex() == "0058a3070300"
    assert p.decode_reply(H, pad(ack)) == p.Reply(p.Command.SAVE, 7, bytes([3, 0, 0xFF, 0xFF]))
    nack = p.encode_nack(H, p.Command.SET_PARAM, 9, p.Nack.OUT_OF_RANGE, 0x0101)
    assert nack.hex() == "0058ff0910030101" and len(nack) == 8
    r = p.decode_reply(H, nack)
    assert not r.ok and r.nack is p.Nack.OUT_OF_RANGE and r.detail == 0x0101
    assert r.command == p.Command.SET_PARAM and r.tid == 9
    assert p.decode_reply(H, p.encode_nack(H, 1, 1, 0x77)).nack == 0x77  # unknown code kept
    assert p.decode_reply(H, p.encode_request(H, 1, 1)) is None  # a request is not a reply
    with pytest.raises(ValueError):
        p.encode_request(H, 0x80, 0)
    with pytest.raises(ValueError):
        p.encode_request(H, 1, 0, bytes(p.MAX_PAYLOAD_BYTES))


def test_padding_is_allowed_only_up_to_one_frame():
    assert p.exact(b"\x01\x02", 2) == b"\x01\x02"
    assert p.exact(b"\x01\x02\xff\xff", 2) == b"\x01\x02"  # 4 + 4 = one padded frame
    with pytest.raises(p.ProtocolError):
        p.exact(b"\x01\x02\xff\x00", 2)  # not padding
    with pytest.raises(p.ProtocolError):
        p.exact(b"\x01", 2)  # truncated
    with pytest.raises(p.ProtocolError):
        p.exact(bytes(13), 12)  # TP bodies are exact
    with pytest.raises(p.ProtocolError):
        p.exact(b"\x01\x02\xff\xff\xff", 2)  # longer than a frame


# --- value precision --------------------------------------------------------------------------

def test_value_resolutions_meet_the_issue():
    t = 9_999_999.9999  # translations up to 10 000 km at 0.1 mm
    assert p.TRANSLATION3.decode(p.TRANSLATION3.encode((t, -t, 0.0001))) == (t, -t, 0.0001)
    s = 1.0 + 123.456e-9  # scale at 0.001 ppm
    assert abs(p.SCALE.decode(p.SCALE.encode(s)) - s) < 1e-12
    r = (math.pi, -2 * math.pi, 1e-9)  # rotations at 1e-9 rad, full ±2π range
    assert all(abs(a - b) <= 0.5e-9 for a, b in zip(p.ANGLE3.decode(p.ANGLE3.encode(r)), r,
                                                          strict=True))
    arm = (20.0, -0.0001, 0.0756)  # lever arms at 0.1 mm
    assert p.LENGTH3.decode(p.LENGTH3.encode(arm)) == arm
    assert p.YAW.decode(p.YAW.encode(-math.pi)) == pytest.approx(-math.pi, abs=0.5e-8)
    assert p.RATE.decode(p.RATE.encode(0.2)) == 0.2
    assert p.SECONDS.decode(p.SECONDS.encode(0.03)) == 0.03
    with pytest.raises(ValueError):
        p.LENGTH3.encode((1e6, 0, 0))  # does not fit int32 at 0.1 mm
    with pytest.raises(ValueError):
        p.RATE.encode(-1.0)
    with pytest.raises(ValueError):
        p.LENGTH3.encode((float("nan"), 0, 0))


@given(st.floats(-1e7, 1e7), st.floats(-1e7, 1e7), st.floats(-1e7, 1e7))
def test_translation_round_trip_within_half_a_count(x, y, z):
    back = p.TRANSLATION3.decode(p.TRANSLATION3.encode((x, y, z)))
    assert all(abs(a - b) <= 0.5e-4 + 1e-9 for a, b in zip(back, (x, y, z), strict=True))


def test_choice_and_text_codecs():
    c = p.Choice(("a", "b"))
    assert c.encode("b") == b"\x01" and c.decode(b"\x01") == "b"
    with pytest.raises(ValueError):
        c.encode("z")
    with pytest.raises(ValueError):
        c.decode(b"\x02")
    t = p.Text(4)
    assert t.encode("ETRS") == b"ETRS" and t.encode("W8") == b"W8\0\0"
    assert t.decode(b"W8\0\0") == "W8"
    with pytest.raises(ValueError):
        t.encode("TOOLONG")
    with pytest.raises(ValueError):
        t.decode(b"\xc3\xa9\0\0")


# --- the parameter table against the model ---------------------------------------------------

def test_parameter_table_covers_every_config_key():
    table = {(q.section, q.key) for q in p.PARAMS.values()}
    schema = {(s, k) for s, (_cls, checks) in SCHEMA.items() if s not in p.HIDDEN_SECTIONS
              for k in checks}
    assert table == schema
    assert len({q.pid for q in p.PARAMS.values()}) == len(p.PARAMS)


def test_choice_lists_match_the_model_validators():
    cfg = parse_config(BASE)
    for q in p.PARAMS.values():
        if isinstance(q.codec, p.Choice) and q.section != "geo":
            for v in q.codec.values:
                with_overrides(cfg, {q.section: {q.key: v}})
            with pytest.raises(ConfigError):
                with_overrides(cfg, {q.section: {q.key: "not-a-choice"}})


def test_writable_set_is_what_the_issue_lists():
    writable = {q.name for q in p.PARAMS.values() if q.writable}
    assert {"geometry.lever_arm_imu_to_prism_m", "helmert.scale", "rts.latency_s",
            "output.stale_timeout_s", "output.rate_129025_hz", "ecu.preferred_address",
            "ecu.identity_number"} <= writable
    assert not writable & {"ecu.manufacturer_code", "geo.origin", "attitude.alpha_base"}


def test_param_list_round_trips_a_full_config_and_skips_unknown_ids():
    cfg = parse_config({**BASE, "geo": {"mode": "enu", "origin": [48.1, 11.5, 520.0],
                                        "datum_code": "W84"}})
    blob = p.pack_param_list(cfg)
    sections = p.unpack_param_list(blob + struct.pack("<HB", 0x7777, 2) + b"\x01\x02")
    again = parse_config(sections)
    assert again == cfg
    with pytest.raises(p.ProtocolError):
        p.unpack_param_list(blob + b"\x01\x01")


def test_pages_split_and_join():
    blob = bytes(range(256)) * 10
    pages = p.paginate(blob, p.FORMAT_BINARY, 5)
    assert len(pages) == 2 and all(len(x.chunk) <= p.PAGE_BYTES for x in pages)
    assert b"".join(p.unpack_page(p.pack_page(x)).chunk for x in pages) == blob
    # a full page is TP's 1785 bytes once the 12-byte reply trailer (§6.6) is on
    assert len(p.encode_ack(H, p.Command.READ_ALL, 0, p.pack_page(pages[0]))) == 1785 - 12
    assert p.paginate(b"", 0, 0)[0].pages == 1


def test_body_codecs_round_trip():
    h = p.HelmertParams(1.0 + 2.5e-7, (0.001, -0.002, 3.1), (4.5e6, -1e7, 123.4567),
                        "coordinate_frame")
    assert p.unpack_helmert(p.pack_helmert(h)) == h and len(p.pack_helmert(h)) == p.HELMERT_BYTES
    pairs = [((1.0, 2.0, 3.0), (5e6, 6e5, 70.0)), ((-1.0, 0.5, 0.0), (1.0, 2.0, 3.0))]
    assert p.unpack_points(p.pack_points(3, pairs)) == (3, pairs)
    fit = p.FitReply(h, 0.0012, (0.001, 0.0005))
    assert p.unpack_fit(p.pack_fit(fit)) == fit
    st_ = p.Status(p.StatusFlag.KEY_CONFIGURED | p.StatusFlag.UNLOCKED, 0x23, 42, 7, 2,
                   {1: 5, 0x40: 2**32 - 1})
    assert p.unpack_status(p.pack_status(st_)) == st_
    assert p.unpack_param(p.pack_param(0x0404, "coordinate_frame") + b"\xff") == (0x0404,
                                                                                  "coordinate_frame")


# --- the DBC (single-frame messages) decodes what the codec encodes --------------------------

DBC = cantools.database.load_file(REPO / "dbc" / "prism_ecu_config.dbc", strict=True)
MSG = DBC.get_message_by_name("PrismConfig")

SINGLE_FRAMES = [  # (payload from our codec, expected cantools signals)
    (p.encode_request(H, p.Command.IDENTIFY, 1, b"\x05"), {"identify_duration": 5}),
    (p.encode_request(H, p.Command.READ_STATUS, 2), {}),
    (p.encode_request(H, p.Command.READ_ALL, 3, b"\x01\x02"),
     {"read_all_format": "TOML", "read_all_page": 2}),
    (p.encode_request(H, p.Command.READ_PARAM, 4, struct.pack("<H", 0x0401)),
     {"read_param_id": 0x0401}),
    (p.encode_request(H, p.Command.YAW_RESET, 5, p.YAW.encode(-1.5)), {"yaw_request": -1.5}),
    (p.encode_request(H, p.Command.FIT_HELMERT, 6, bytes([p.FIT_DRY_RUN])),
     {"fit_fix_scale": 0, "fit_dry_run": 1}),
    (p.encode_request(H, p.Command.BEGIN, 7, b"\x09"), {"begin_txn": 9}),
    (p.encode_request(H, p.Command.COMMIT, 8, b"\x09\x03"),
     {"commit_txn": 9, "commit_expected": 3}),
    (p.encode_request(H, p.Command.ABORT, 9, b"\x09"), {"abort_txn": 9}),
    (p.encode_request(H, p.Command.SAVE, 10), {}),
    (p.encode_request(H, p.Command.REVERT, 11), {}),
    (p.encode_request(H, p.Command.UNLOCK_CHALLENGE, 12), {}),
    (p.encode_request(H, p.Command.LOCK, 13), {}),
    (p.encode_ack(H, p.Command.IDENTIFY, 1, p.pack_identify(0x41, 513)),
     {"identify_version": 1, "flag_key_configured": 1, "flag_identify_active": 1,
      "flag_unlocked": 0, "identify_revision": 513}),
    (p.encode_ack(H, p.Command.YAW_RESET, 5, p.YAW.encode(0.25)), {"yaw_in_force": 0.25}),
    (p.encode_ack(H, p.Command.UPLOAD_POINTS, 5, b"\x07"), {"points_total": 7}),
    (p.encode_ack(H, p.Command.BEGIN, 7, b"\x09"), {"begun_txn": 9}),
    (p.encode_ack(H, p.Command.COMMIT, 8, p.pack_fields("BBH", 9, 3, 77)),
     {"committed_txn": 9, "committed_count": 3, "committed_revision": 77}),
    (p.encode_ack(H, p.Command.ABORT, 9, p.pack_fields("BB", 9, 2)),
     {"aborted_txn": 9, "aborted_count": 2}),
    (p.encode_ack(H, p.Command.SAVE, 10, p.pack_fields("H", 300)), {"saved_revision": 300}),
    (p.encode_ack(H, p.Command.REVERT, 11, p.pack_fields("H", 0)), {"reverted_revision": 0}),
    (p.encode_ack(H, p.Command.UNLOCK_RESPONSE, 12, p.pack_fields("H", 60)),
     {"unlock_valid_s": 60}),
    (p.encode_ack(H, p.Command.LOCK, 13), {}),
    (p.encode_nack(H, p.Command.SET_PARAM, 14, p.Nack.LOCKED),
     {"nack_command": "SET_PARAM", "nack_reason": "LOCKED", "nack_detail": 0xFFFF}),
]


@pytest.mark.parametrize(("payload", "expected"), SINGLE_FRAMES)
def test_single_frame_messages_decode_with_cantools(payload, expected):
    assert len(payload) <= 8
    decoded = MSG.decode(pad(payload), decode_choices=True)
    cmd = payload[2]
    name = decoded["command"]
    assert name == ("NACK" if cmd == 0xFF else p.Command(cmd & 0x7F).name
                    + ("_ACK" if cmd & 0x80 else ""))
    assert decoded["manufacturer_code"] == 0 and decoded["header_reserved"] == 3
    assert decoded["industry_group"] == "Agriculture and Forestry"
    assert decoded["tid"] == payload[3]
    for k, v in expected.items():
        assert decoded[k] == (pytest.approx(v, abs=1e-8) if isinstance(v, float) else v), k


def test_cantools_encoded_frames_decode_with_our_codec():
    data = MSG.encode({"manufacturer_code": 0, "header_reserved": 3, "industry_group": 2,
                       "command": int(p.Command.YAW_RESET), "tid": 42, "yaw_request": 0.5},
                      strict=True)
    req = p.decode_request(H, data)
    assert req.command == p.Command.YAW_RESET and req.tid == 42
    assert p.YAW.decode(p.exact(req.body, 4)) == pytest.approx(0.5)
    nack = MSG.encode({"manufacturer_code": 0, "header_reserved": 3, "industry_group": 2,
                       "command": 0xFF, "tid": 1, "nack_command": 0x10, "nack_reason": 4,
                       "nack_detail": 0x0101})
    assert p.decode_reply(H, nack) == p.Reply(0x10, 1, b"", p.Nack.LOCKED, 0x0101)


def test_dbc_frame_id_is_proprietary_a_priority_6():
    assert MSG.frame_id == 0x18EFFFFE and MSG.is_extended_frame and MSG.length == 8
    assert (MSG.frame_id >> 8) & 0x3FF00 == p.PROPRIETARY_A_PGN
    assert MSG.frame_id >> 26 == p.CONFIG_PRIORITY


def test_dbc_value_tables_match_the_enums():
    sig = MSG.get_signal_by_name("nack_reason")
    assert {int(k): str(v) for k, v in sig.choices.items()} == {r.value: r.name for r in p.Nack}
    cmd = MSG.get_signal_by_name("command")
    names = {int(k): str(v) for k, v in cmd.choices.items()}
    for c in p.Command:
        assert names[c] == c.name and names[c | 0x80] == c.name + "_ACK"
