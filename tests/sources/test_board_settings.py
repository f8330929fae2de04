"""The board fusion's settings kept in force (BoardSettingsSync) and the decoder's POI gate:
retries with a new seq, stale ACKs ignored, refusals reported, a board reset sends them again,
and no board POI is used between a settings command and its ACK (injected times only)."""

from prism_ecu.sources.board_link import BoardLinkEncoder
from prism_ecu.sources.board_messages import (
    Ack,
    AckResult,
    BoardInfo,
    ImuSample,
    MsgType,
    Poi,
    PoiEstimator,
    PoiQuality,
    SetFusion,
    SetLeverArms,
)
from prism_ecu.sources.board_settings import MAX_ATTEMPTS, RETRY_S, BoardSettingsSync
from prism_ecu.sources.decoder import BOARD, InputConfig, InputDecoder
from prism_ecu.sources.events import BoardPoiEvent

FUSION = SetFusion(PoiEstimator.ESKF, 0, 0, 0)
ARMS = SetLeverArms.from_si((0.0, 0.0, 0.2), (0.0, 0.0, -1.8))


def send_all(sync, now_s, seqs):
    """Send what is due, with header seqs from ``seqs``; returns {type: seq}."""
    out = {}
    for msg in sync.due(now_s):
        seq = next(seqs)
        sync.sent(msg.TYPE, seq, now_s)
        out[int(msg.TYPE)] = seq
    return out


def test_in_force_only_after_every_command_is_acked_ok():
    sync = BoardSettingsSync()
    sync.set([FUSION, ARMS])
    assert not sync.in_force
    seqs = iter(range(100))
    sent = send_all(sync, 0.0, seqs)
    assert set(sent) == {MsgType.SET_FUSION, MsgType.SET_LEVER_ARMS}
    assert sync.due(0.1) == []  # waiting for the ACKs
    sync.on_ack(Ack(MsgType.SET_FUSION, sent[MsgType.SET_FUSION], AckResult.OK))
    assert not sync.in_force
    sync.on_ack(Ack(MsgType.SET_LEVER_ARMS, sent[MsgType.SET_LEVER_ARMS], AckResult.OK))
    assert sync.in_force and sync.error is None
    sync.set([FUSION, ARMS])  # unchanged: stays in force, nothing to send
    assert sync.in_force and sync.due(5.0) == []


def test_unanswered_commands_are_retried_with_a_new_seq_then_given_up():
    sync = BoardSettingsSync()
    sync.set([ARMS])
    seqs = iter(range(100))
    first = send_all(sync, 0.0, seqs)[MsgType.SET_LEVER_ARMS]
    assert sync.due(RETRY_S - 0.01) == []
    second = send_all(sync, RETRY_S, seqs)[MsgType.SET_LEVER_ARMS]
    assert second != first
    sync.on_ack(Ack(MsgType.SET_LEVER_ARMS, first, AckResult.OK))  # answer to the old send
    assert not sync.in_force and sync.counters.stale_acks == 1
    t = RETRY_S
    for _ in range(MAX_ATTEMPTS - 2):
        t += RETRY_S
        send_all(sync, t, seqs)
    assert sync.counters.sent == MAX_ATTEMPTS
    assert sync.due(t + RETRY_S) == []  # given up
    assert not sync.in_force and "no answer" in sync.error
    assert sync.counters.unanswered == 1


def test_a_refusal_is_reported_and_a_new_value_is_sent_again():
    sync = BoardSettingsSync()
    sync.set([FUSION, ARMS])
    seqs = iter(range(100))
    sent = send_all(sync, 0.0, seqs)
    sync.on_ack(Ack(MsgType.SET_FUSION, sent[MsgType.SET_FUSION], AckResult.OK))
    sync.on_ack(Ack(MsgType.SET_LEVER_ARMS, sent[MsgType.SET_LEVER_ARMS],
                    AckResult.LEVER_ARM_OUT_OF_RANGE))
    assert not sync.in_force
    assert sync.error == "board refused SET_LEVER_ARMS: LEVER_ARM_OUT_OF_RANGE"
    assert sync.due(10.0) == []  # a refusal is final for these values
    sync.set([FUSION, SetLeverArms.from_si((0.0, 0.0, 0.2), (0.0, 0.0, -1.0))])
    assert sync.error is None
    assert [m.TYPE for m in sync.due(10.0)] == [MsgType.SET_LEVER_ARMS]  # only the change


def test_a_board_reset_sends_everything_again():
    sync = BoardSettingsSync()
    sync.set([FUSION])
    sent = send_all(sync, 0.0, iter(range(10)))
    sync.on_ack(Ack(MsgType.SET_FUSION, sent[MsgType.SET_FUSION], AckResult.OK))
    assert sync.in_force
    sync.restart()
    assert not sync.in_force and [m.TYPE for m in sync.due(0.0)] == [MsgType.SET_FUSION]


def board_stream(*msgs):
    enc = BoardLinkEncoder()
    return b"".join(enc.encode(m) for m in msgs)


def imu(t_us):
    return ImuSample(t_us, (0, 0, 0), (0, 0, 9810000), 2500, 0)


def poi(t_us):
    return Poi.from_si(t_us, (1.0, 2.0, 3.0), (0.004, 0.004, 0.01), (0.0, 0.0, 0.0), 0.01,
                       PoiQuality.FIXED, PoiEstimator.ESKF)


def test_decoder_drops_board_pois_between_a_command_and_its_ack():
    """In stream order: a POI before the ACK may use the old settings (dropped), one after it
    uses the new ones (kept, at its MCU time mapped like the IMU samples)."""
    dec = InputDecoder(InputConfig(board_poi=True))
    sync = dec.board_settings = BoardSettingsSync()
    sync.set([ARMS])
    sync.sent(MsgType.SET_LEVER_ARMS, 7, 0.0)
    info = BoardInfo(1, 2, 0, 4, 0, 0, bytes(12), 0, 1, 10000, 10000, 1000, 115200, 0xB007)
    data = board_stream(info, imu(1_000_000), poi(1_000_000), Ack(MsgType.SET_LEVER_ARMS, 7, 0),
                        imu(1_010_000), poi(1_010_000))
    events = dec.feed(BOARD, data, 5.0)
    pois = [e for e in events if isinstance(e, BoardPoiEvent)]
    assert [p.poi.t_us for p in pois] == [1_010_000]
    assert sync.counters.pois_dropped == 1
    assert pois[0].t_s == dec.clock.to_host(1_010_000)  # mapped as the IMU samples are
    # a new boot_id: the board lost its settings; POIs are dropped until they are ACKed again
    info2 = BoardInfo(1, 2, 0, 4, 0, 0, bytes(12), 0, 1, 10000, 10000, 1000, 115200, 0xB008)
    later = dec.feed(BOARD, board_stream(info2, imu(20_000), poi(20_000)), 6.0)
    assert not any(isinstance(e, BoardPoiEvent) for e in later)
    assert not sync.in_force and sync.counters.restarts == 1
    assert "waiting for the board's ACK" in dec.status(6.0).line()
    sync.sent(MsgType.SET_LEVER_ARMS, 9, 6.0)
    dec.feed(BOARD, board_stream(Ack(MsgType.SET_LEVER_ARMS, 9, 8)), 6.1)
    assert dec.status(6.1).line().endswith(
        "board fusion: board refused SET_LEVER_ARMS: LEVER_ARM_OUT_OF_RANGE")
    assert "board fusion" not in InputDecoder(InputConfig()).status(6.1).line()


def test_decoder_without_board_poi_ignores_the_poi_messages():
    dec = InputDecoder(InputConfig())
    events = dec.feed(BOARD, board_stream(imu(1_000_000), poi(1_000_000)), 1.0)
    assert not any(isinstance(e, BoardPoiEvent) for e in events)
