"""Board link messages: byte-exact examples (same as docs/serial_protocol.md), round trips."""

from __future__ import annotations

import math
import re
import struct
from pathlib import Path

import numpy as np
import pytest

from prism_ecu.sources.board_link import BoardLinkDecoder, encode_frame
from prism_ecu.sources.board_messages import (
    MESSAGE_CLASSES,
    Ack,
    AckResult,
    Attitude,
    AttitudeStatus,
    BoardFlags,
    BoardInfo,
    CalibrationKind,
    FusionMode,
    Hello,
    ImuSample,
    ImuStatus,
    ImuType,
    MsgType,
    Poi,
    PoiEstimator,
    PoiFlags,
    PoiQuality,
    ResetCause,
    RtsLine,
    SetFilter,
    SetFusion,
    SetHelmert,
    SetLeverArms,
    SetYaw,
    StartCalibration,
    Status,
    command_refusal,
    decode_payload,
)

GSI8 = b"110001+00000001 21.324+24943030 22.324+08336237 31..06+00073493 \r\n"

EXAMPLES = [  # (seq, message, frame hex) — copied verbatim into docs/serial_protocol.md §5
    (0, BoardInfo(1, 0, 0, 3, 1, 0x1A2B3C4D, bytes(range(0x10, 0x1C)), 2, ImuType.SCH16T_K01,
                  10000, 10000, 1000, 115200, 0xDEADBEEF),
     "00 03 01 01 02 25 02 01 01 1b 03 01 4d 3c 2b 1a 10 11 12 13 14 15 16 17 "
     "18 19 1a 1b 02 01 10 27 10 27 e8 03 03 c2 01 09 ef be ad de 66 b7 cd 79 "
     "00"),
    (7, ImuSample(1234567, (100000, -200000, 5000000), (100000, -200000, 9810000), 2550,
                  ImuStatus.BIAS_CORRECTED),
     "00 05 01 02 07 24 04 87 d6 12 01 01 01 01 04 a0 86 01 08 c0 f2 fc ff 40 "
     "4b 4c 04 a0 86 01 08 c0 f2 fc ff 50 b0 95 03 f6 09 06 01 5d cd 46 f2 00"),
    (8, Attitude(1234567, 1000000, -500000, 15000000, 9000,
                 AttitudeStatus.VALID | AttitudeStatus.GYRO_BIAS_VALID),
     "00 05 01 03 08 18 04 87 d6 12 01 01 01 01 04 40 42 0f 08 e0 5e f8 ff c0 "
     "e1 e4 04 28 23 03 05 1f cf 26 88 00"),
    (9, RtsLine(1200000, 13021, 0, 0, GSI8),
     "00 05 01 04 09 50 04 80 4f 12 01 01 01 01 03 dd 32 01 01 01 47 31 31 30 "
     "30 30 31 2b 30 30 30 30 30 30 30 31 20 32 31 2e 33 32 34 2b 32 34 39 34 "
     "33 30 33 30 20 32 32 2e 33 32 34 2b 30 38 33 33 36 32 33 37 20 33 31 2e "
     "2e 30 36 2b 30 30 30 37 33 34 39 33 20 0d 0a 90 e8 98 14 00"),
    (10, Status(60_000_000, 0xDEADBEEF, 6000, 2, 1, 0, 300, 0, 4, 0,
                BoardFlags.IMU_OK | BoardFlags.GYRO_BIAS_VALID | BoardFlags.RTS_ACTIVE
                | BoardFlags.HOST_SEEN, ResetCause.POWER_ON),
     "00 05 01 05 0a 2f 01 04 87 93 03 01 01 01 07 ef be ad de 70 17 01 02 02 "
     "01 01 02 01 01 01 01 01 01 01 03 2c 01 01 01 01 01 01 02 04 01 01 01 01 "
     "01 01 02 2d 01 05 58 0e 29 d0 00"),
    (11, Ack(MsgType.SET_FILTER, 2, AckResult.OK),
     "00 05 01 06 0b 03 03 83 02 05 03 b7 37 ea 00"),
    (12, Poi(2_000_000, 123456789, -9876543, 4567890, 400, 500, 1200, 1000000, -500000,
             15000000, 30000, PoiQuality.FIXED, PoiEstimator.ESKF,
             PoiFlags.RTS_FRESH | PoiFlags.HEADING_VALID | PoiFlags.PROPAGATED),
     "00 05 01 07 0c 40 04 80 84 1e 01 01 01 01 05 15 cd 5b 07 01 01 01 0c c1 "
     "4b 69 ff ff ff ff ff 52 b3 45 01 01 01 01 03 90 01 01 03 f4 01 01 03 b0 "
     "04 01 04 40 42 0f 08 e0 5e f8 ff c0 e1 e4 03 30 75 01 04 03 01 29 05 5d "
     "55 f7 4d 00"),
    (0, Hello(1, 0), "00 03 01 81 02 02 02 01 05 9c 21 c0 8c 00"),
    (1, SetYaw(-15707963), "00 05 01 82 01 04 09 c5 50 10 ff 6e 9b 4a 49 00"),
    (2, SetFilter(9000, 1000, 0), "00 05 01 83 02 05 05 28 23 e8 03 05 fd 28 af 02 00"),
    (3, StartCalibration(CalibrationKind.GYRO_BIAS, 1000),
     "00 05 01 84 03 03 01 07 e8 03 15 90 0e 1c 00"),
    (4, SetLeverArms(12000, -34000, 250000, 0, 0, -1800000),
     "00 05 01 85 04 18 03 e0 2e 01 08 30 7b ff ff 90 d0 03 01 01 01 01 01 01 "
     "01 01 09 c0 88 e4 ff bb c7 8a 3e 00"),
    (5, SetHelmert(12, (877582562, -479425539, 0, 479425539, 877582562, 0, 0, 0, 1000000000),
                   (260000000000, 120000000000, 45000000)),
     "00 05 01 86 05 40 02 0c 01 01 09 e2 d8 4e 34 fd 8b 6c e3 01 01 01 09 03 "
     "74 93 1c e2 d8 4e 34 01 01 01 01 01 01 01 01 01 01 01 01 04 ca 9a 3b 05 "
     "28 35 89 3c 01 01 01 05 b0 8e f0 1b 01 01 05 40 a5 ae 02 01 01 01 05 50 "
     "36 14 bd 00"),
    (6, SetFusion(PoiEstimator.ESKF, FusionMode.POLE, 20000, 0),
     "00 05 01 87 06 07 02 01 03 20 4e 01 01 05 59 b6 6c 8a 00"),
    (13, Ack(MsgType.SET_HELMERT, 5, AckResult.NOT_A_ROTATION),
     "00 05 01 06 0d 03 08 86 05 0a ae f7 5e a9 00"),
]

DOC = Path(__file__).resolve().parents[2] / "docs" / "serial_protocol.md"


def doc_wire_examples() -> list[str]:
    """The ``wire   :`` hex blocks of docs/serial_protocol.md §7, whitespace-normalised."""
    hex_line = re.compile(r"[0-9a-f]{2}( [0-9a-f]{2})*")
    blocks: list[str] = []
    inside = False
    for line in DOC.read_text(encoding="utf-8").splitlines():
        head, rest = line[:9], line[9:]
        if head == "wire   : " and hex_line.fullmatch(rest):
            blocks.append(rest)
            inside = True
        elif inside and head == " " * 9 and hex_line.fullmatch(rest):
            blocks[-1] += " " + rest
        else:
            inside = False
    return blocks


PAYLOAD_SIZES = {BoardInfo: 37, ImuSample: 36, Attitude: 24, Status: 47, Ack: 3, Poi: 64,
                 Hello: 2, SetYaw: 4, SetFilter: 5, StartCalibration: 3, SetLeverArms: 24,
                 SetHelmert: 64, SetFusion: 7}


def test_every_message_type_has_an_example():
    assert {type(m) for _, m, _ in EXAMPLES} == set(MESSAGE_CLASSES.values())
    assert set(MESSAGE_CLASSES) == set(MsgType)


@pytest.mark.parametrize(("seq", "msg", "hex_frame"), EXAMPLES,
                         ids=[type(m).__name__ for _, m, _ in EXAMPLES])
def test_encoding_is_byte_exact(seq, msg, hex_frame):
    assert encode_frame(msg, seq) == bytes.fromhex(hex_frame)


def test_doc_shows_the_same_examples():
    assert doc_wire_examples() == [" ".join(h.split()) for _, _, h in EXAMPLES]


@pytest.mark.parametrize(("seq", "msg", "hex_frame"), EXAMPLES,
                         ids=[type(m).__name__ for _, m, _ in EXAMPLES])
def test_round_trip_every_type(seq, msg, hex_frame):
    assert type(msg).from_bytes(msg.to_bytes()) == msg
    assert decode_payload(msg.TYPE, msg.to_bytes()) == msg
    got = BoardLinkDecoder().feed(bytes.fromhex(hex_frame), 12.5)
    assert [(r.msg, r.seq, r.host_time_s) for r in got] == [(msg, seq, 12.5)]


@pytest.mark.parametrize(("cls", "size"), PAYLOAD_SIZES.items(), ids=lambda v: str(v))
def test_fixed_payload_sizes_and_wrong_size_rejected(cls, size):
    example = next(m for _, m, _ in EXAMPLES if type(m) is cls)
    assert len(example.to_bytes()) == size
    for bad in (size - 1, size + 1):
        with pytest.raises(ValueError):
            cls.from_bytes(bytes(bad))


def test_imu_sample_layout_and_si_values():
    s = EXAMPLES[1][1]
    raw = s.to_bytes()
    assert struct.unpack("<Q3i3ihH", raw) == (1234567, 100000, -200000, 5000000, 100000,
                                              -200000, 9810000, 2550, 0x0100)
    np.testing.assert_allclose(s.gyro_rad_s, [0.01, -0.02, 0.5], atol=1e-12)
    np.testing.assert_allclose(s.accel_m_s2, [0.1, -0.2, 9.81], atol=1e-12)
    assert s.temperature_c == pytest.approx(25.5)
    assert s.valid
    assert ImuSample.from_si(1234567, (0.01, -0.02, 0.5), (0.1, -0.2, 9.81), 25.5,
                             ImuStatus.BIAS_CORRECTED) == s


@pytest.mark.parametrize("bit", [ImuStatus.SENSOR_FAIL, ImuStatus.SPI_CRC_ERROR,
                                 ImuStatus.GYRO_SATURATED, ImuStatus.ACCEL_SATURATED,
                                 ImuStatus.GYRO_STATUS_FAIL, ImuStatus.ACCEL_STATUS_FAIL])
def test_imu_fault_bits_make_sample_invalid(bit):
    s = ImuSample(0, (0, 0, 0), (0, 0, 0), 0, ImuStatus.BIAS_CORRECTED | bit)
    assert not s.valid


def test_imu_info_bits_keep_sample_valid():
    s = ImuSample(0, (0, 0, 0), (0, 0, 0), 0,
                  ImuStatus.BIAS_CORRECTED | ImuStatus.CALIBRATING | ImuStatus.TEMP_STATUS_FAIL)
    assert s.valid


def test_attitude_and_command_si_helpers():
    att = EXAMPLES[2][1]
    assert att.rpy_rad == pytest.approx((0.1, -0.05, 1.5))
    assert SetYaw.from_rad(-math.pi / 2) == SetYaw(-15707963)
    assert SetFilter.from_si(0.9, 1.0) == SetFilter(9000, 1000, 0)
    assert SetFilter.from_si(0.95, 2.5, persist=True) == SetFilter(9500, 2500, 1)
    info = EXAMPLES[0][1]
    assert info.imu_rate_hz == pytest.approx(100.0)


def test_rts_line_limits():
    assert RtsLine(0, 0, 0, 0, b"x" * 256).to_bytes()[14:] == b"x" * 256
    with pytest.raises(ValueError):
        RtsLine(0, 0, 0, 0, b"")
    with pytest.raises(ValueError):
        RtsLine(0, 0, 0, 0, b"x" * 257)
    with pytest.raises(ValueError):
        RtsLine.from_bytes(bytes(14))
    line = RtsLine(5, 7, 1, 0, b"\r\n")
    assert line.t_end_us == 12
    assert RtsLine.from_bytes(line.to_bytes()) == line


def test_out_of_range_fields_raise_value_error():
    with pytest.raises(ValueError):
        Ack(256, 0, 0).to_bytes()
    with pytest.raises(ValueError):
        ImuSample(-1, (0, 0, 0), (0, 0, 0), 0, 0).to_bytes()
    with pytest.raises(ValueError):
        ImuSample(0, (2**31, 0, 0), (0, 0, 0), 0, 0).to_bytes()
    with pytest.raises(ValueError):
        BoardInfo(1, 0, 0, 0, 0, 0, b"short", 0, 0, 0, 0, 0, 0, 0)


def test_poi_si_values_and_quantisation():
    """POI from SI values: rounded to 10 µm / 1e-7 rad, σ_h from the per-axis σ, no-σ form."""
    m = Poi.from_si(5, (1234.56789, -98.76543, 45.6789), (0.003, 0.004, 0.01), (0.1, -0.05, 1.5),
                    0.03, PoiQuality.FIXED, PoiEstimator.ESKF, PoiFlags.RTS_FRESH)
    assert m.poi_n_m.tolist() == pytest.approx([1234.56789, -98.76543, 45.6789], abs=5e-6)
    assert m.sigma_h_m == pytest.approx(0.005, abs=1e-9)
    assert m.rpy_rad == pytest.approx((0.1, -0.05, 1.5), abs=5e-8)
    assert m.rts_age_s == pytest.approx(0.03)
    acf = Poi.from_si(5, (0.0, 0.0, 0.0), None, (0.0, 0.0, 0.0), None, PoiQuality.CONVERGING,
                      PoiEstimator.ACF)
    assert acf.sigma_n_m is None and acf.sigma_h_m is None and acf.rts_age_s is None
    assert Poi.from_bytes(acf.to_bytes()) == acf
    with pytest.raises(ValueError):
        Poi.from_si(5, (1e15, 0.0, 0.0), None, (0.0, 0.0, 0.0), None, 0, 0).to_bytes()


def test_fusion_commands_si_helpers_match_the_doc_example():
    """SI → wire of the §7 examples: 1 µm lever arms, R in 1e-9, s − 1 in ppb, t in 10 µm."""
    c, s = math.cos(0.5), math.sin(0.5)
    arms = SetLeverArms.from_si((0.012, -0.034, 0.25), (0.0, 0.0, -1.8))
    assert arms == EXAMPLES[11][1]
    assert arms.lever_arm_imu_to_poi_m == pytest.approx((0.0, 0.0, -1.8), abs=1e-12)
    h = SetHelmert.from_si(1.0 + 12e-9, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]),
                           (2_600_000.0, 1_200_000.0, 450.0))
    assert h == EXAMPLES[12][1]
    assert h.scale == pytest.approx(1.0 + 12e-9, abs=1e-15)
    assert h.t_m.tolist() == pytest.approx([2_600_000.0, 1_200_000.0, 450.0], abs=1e-9)
    assert h.refusal() is None and arms.refusal() is None
    assert EXAMPLES[13][1].refusal() is None
    with pytest.raises(ValueError):
        SetLeverArms.from_si((3000.0, 0.0, 0.0), (0.0, 0.0, 0.0))


IDENTITY_RAW = (10**9, 0, 0, 0, 10**9, 0, 0, 0, 10**9)


@pytest.mark.parametrize(("msg", "result"), [
    (SetLeverArms.from_si((20.0, 0.0, 0.0), (0.0, 0.0, 0.0)), None),  # the limit itself
    (SetLeverArms.from_si((0.0, 0.0, 0.0), (12.0, 12.0, 12.0)), AckResult.LEVER_ARM_OUT_OF_RANGE),
    (SetHelmert(1_000_000, IDENTITY_RAW, (0, 0, 0)), None),
    (SetHelmert(1_000_001, IDENTITY_RAW, (0, 0, 0)), AckResult.SCALE_OUT_OF_RANGE),
    (SetHelmert(0, (10**9, 0, 0, 0, 10**9, 0, 0, 0, -10**9), (0, 0, 0)),
     AckResult.NOT_A_ROTATION),  # a reflection
    (SetHelmert(0, (10**9 + 2000, 0, 0, 0, 10**9, 0, 0, 0, 10**9), (0, 0, 0)),
     AckResult.NOT_A_ROTATION),  # 4e-6 off orthonormal
    (SetHelmert(0, IDENTITY_RAW, (0, 10**12, 0)), None),
    (SetHelmert(0, IDENTITY_RAW, (0, 0, -(10**12) - 1)), AckResult.TRANSLATION_OUT_OF_RANGE),
    (SetFusion(2, 0, 0), AckResult.UNKNOWN_ESTIMATOR),
    (SetFusion(0, 3, 0), AckResult.UNKNOWN_MODE),
    (SetFusion(1, 2, 2_000_001), AckResult.LATENCY_OUT_OF_RANGE),
    (SetFusion(1, 1, 0, 1), AckResult.INVALID_ARGUMENT),
    (SetFusion(0, 2, 2_000_000), None),
    (SetYaw(0), None),  # not a fusion settings command
])
def test_fusion_command_refusals(msg, result):
    assert command_refusal(msg) == result
