"""Authenticated replies (docs/config_protocol.md §6.6): a tool that asks for them in its unlock
response gets every reply to an authentic request of its session sealed with the reply key
Kr = HMAC(Ks, "prism-ecu reply v1"), a reply freshness and a 64-bit MAC bound to the request;
the tool refuses anything else. Checked on the service directly (no bus, no clock but
``now``), the worked example byte for byte."""

import random

import pytest

from prism_ecu.config import protocol as p
from prism_ecu.config.model import parse_config
from prism_ecu.config.protocol import Command as C  # noqa: N817
from prism_ecu.config.protocol import Nack as N  # noqa: N817
from prism_ecu.config.security import (
    REPLY_AUTH_FLAG,
    SecurityPolicy,
    UnlockManager,
    WriteSession,
    reply_key,
    reply_mac,
    seal_reply,
    session_key,
    unlock_mac,
)
from prism_ecu.config.service import ConfigService, ServiceHooks
from prism_ecu.isobus.fast_packet import CompletedMessage

KEY, NE, NT = bytes(range(32)), bytes(range(16)), bytes(range(16, 32))
ECU, SA, OTHER = 0x80, 0xF9, 0x42
TOOL_NAME, ECU_NAME = 0xA000820000001F00, 0xA07891000001E240
BASE = {"geometry": {"lever_arm_imu_to_prism_m": [0, 0, 0.0756],
                     "lever_arm_imu_to_poi_m": [0, 0, -0.992]}}
H = p.Header(0)
YAW = p.YAW.encode(1.5707963267948966)


def hexb(text):
    return bytes.fromhex(text.replace(" ", ""))


class Bench:
    """The service (nonce = NE, as in the worked example) and the tool's side of it."""

    def __init__(self, flags=REPLY_AUTH_FLAG):
        self.now = 0.0
        security = UnlockManager(SecurityPolicy(key=KEY), lambda: ECU_NAME,
                                 nonce_source=lambda n: NE,
                                 peer_name={SA: TOOL_NAME, OTHER: TOOL_NAME + 1}.get)
        self.svc = ConfigService(parse_config(BASE), security,
                                 hooks=ServiceHooks(reset_yaw=lambda yaw: yaw))
        self.flags = flags
        self.session = WriteSession.after_unlock(KEY, NE, NT, TOOL_NAME, ECU_NAME,
                                                 authenticated_replies=flags is not None)

    def send(self, payload, source=SA):
        if len(payload) < 8:
            payload += b"\xff" * (8 - len(payload))
        (out,) = self.svc.handle(CompletedMessage(p.PROPRIETARY_A_PGN, source, ECU, 6, payload,
                                                  self.now), self.now)
        self.now += 0.01
        return payload, out.payload

    def unlock(self):
        assert p.decode_reply(H, self.send(p.encode_request(H, C.UNLOCK_CHALLENGE, 0x12))[1]).ok
        tail = b"" if self.flags is None else bytes([self.flags])
        return self.send(p.encode_request(
            H, C.UNLOCK_RESPONSE, 0x13, NT + unlock_mac(KEY, NE, NT, SA, TOOL_NAME, ECU_NAME,
                                                        self.flags) + tail))

    def sealed(self, cmd, tid, body=b""):
        return p.encode_request(H, cmd, tid, self.session.seal(cmd, body))


def test_worked_example_bytes_match_the_document():
    b = Bench()
    request, reply = b.unlock()
    assert request == hexb(
        "00 58 31 13 10 11 12 13 14 15 16 17 18 19 1A 1B 1C 1D 1E 1F 76 E6 5B 5C 89 B3 B8 A7 36"
        " AA 49 F1 A4 9F 94 3D DF A1 D7 9A 97 03 A8 A8 11 AE 2B 17 85 F0 B5 0B 01")
    assert reply_key(session_key(KEY, NE, NT, TOOL_NAME, ECU_NAME)) == hexb(
        "AA 40 9D D8 AF 8C BA AB 29 64 49 4C 96 6E 05 34 F7 8F 7F A5 A3 63 51 1C 42 00 97 CC 80"
        " 5C 74 75")
    assert reply == hexb("00 58 B1 13 3C 00 01 00 00 00 8D 92 08 B9 3F E8 7B 2B")
    assert b.session.open_reply(request, reply) == hexb("00 58 B1 13 3C 00")
    yaw_request, yaw_reply = b.send(b.sealed(C.YAW_RESET, 0x15, YAW))
    assert yaw_request == hexb("00 58 12 15 51 D8 5C 09 01 00 00 00 D5 F3 54 50 04 D3 A3 BB")
    assert yaw_reply == hexb("00 58 92 15 51 D8 5C 09 02 00 00 00 27 5F 0E AE E6 A5 4D CB")
    assert b.session.open_reply(yaw_request, yaw_reply) == hexb("00 58 92 15 51 D8 5C 09")


def test_every_reply_to_an_authentic_request_is_sealed_reads_and_nacks_too():
    b = Bench()
    b.unlock()
    b.session.open_reply(b"", b"")  # (refused: counted below)
    for cmd, body in [(C.READ_STATUS, b""), (C.READ_PARAM, bytes((0x01, 0x04))),
                      (C.IDENTIFY, b"\x00"), (C.SET_PARAM, bytes((0xFF, 0xFF, 0)))]:
        request, reply = b.send(b.sealed(cmd, 0x20 + cmd, body))
        inner = b.session.open_reply(request, reply)
        assert inner is not None, C(cmd).name
        r = p.decode_reply(H, inner)
        assert r is not None and r.tid == 0x20 + cmd and r.command == cmd
    assert r.nack == N.UNKNOWN_PARAMETER  # a NACK after the authenticator passed: sealed too
    assert b.session.replies_refused == 1


def test_a_spoofed_replayed_tampered_or_misdirected_reply_is_refused():
    b = Bench()
    b.unlock()
    request, reply = b.send(b.sealed(C.READ_STATUS, 0x30))
    other_request, other_reply = b.send(b.sealed(C.READ_STATUS, 0x31))
    forged = p.encode_ack(H, C.READ_STATUS, 0x30, bytes(20))  # what a spoofer can send
    assert b.session.open_reply(request, forged) is None
    assert b.session.open_reply(request, forged + bytes(12)) is None
    for i in range(len(reply)):  # every bit of a genuine reply is covered
        for bit in (0, 7):
            flipped = bytearray(reply)
            flipped[i] ^= 1 << bit
            assert b.session.open_reply(request, bytes(flipped)) is None
    assert b.session.open_reply(other_request, reply) is None  # bound to its own request
    assert b.session.open_reply(request, reply) is not None
    assert b.session.open_reply(request, reply) is None  # the same reply again: a replay
    assert b.session.open_reply(other_request, other_reply) is not None  # newer: fine
    assert b.session.replies_refused == 2 + 2 * len(reply) + 2


def test_a_writes_mac_can_never_pass_as_a_replys():
    """Direction-bound: the tool's sealed write (MAC under Ks) echoed back as the 'reply'
    fails, because replies are checked under Kr = HMAC(Ks, label)."""
    b = Bench()
    b.unlock()
    write = b.sealed(C.YAW_RESET, 0x40, YAW)
    assert b.session.open_reply(write, write) is None
    ks = session_key(KEY, NE, NT, TOOL_NAME, ECU_NAME)
    assert reply_mac(ks, write, write[:-12], 1, TOOL_NAME, ECU_NAME) != reply_mac(
        reply_key(ks), write, write[:-12], 1, TOOL_NAME, ECU_NAME)
    sealed = seal_reply(reply_key(ks), write, p.encode_ack(H, C.YAW_RESET, 0x40, YAW), 9,
                        TOOL_NAME, ECU_NAME)
    assert b.session.open_reply(write, sealed) is not None  # the same fields under Kr: fine


def test_without_the_flag_replies_are_byte_for_byte_as_before():
    """Backward compatible: a 48-byte unlock response (a tool that predates §6.6) gets the
    replies of §3 unchanged, unsealed, whatever it sends."""
    b = Bench(flags=None)
    _, reply = b.unlock()
    assert reply == hexb("00 58 B1 13 3C 00")  # one frame (the stack pads it), no trailer
    _, reply = b.send(b.sealed(C.YAW_RESET, 0x15, YAW))
    assert reply == hexb("00 58 92 15 51 D8 5C 09")
    _, reply = b.send(p.encode_request(H, C.READ_PARAM, 0x16, bytes((0x01, 0x04))))
    assert p.decode_reply(H, reply).ok and len(reply) < 20


def test_plain_reads_from_the_unlocked_address_get_plain_replies():
    """Only an authentic request's reply is sealed: a second tool process at the same address
    (no session) reads as ever; a node spoofing the address gets nothing sealed for free."""
    b = Bench()
    b.unlock()
    _, reply = b.send(p.encode_request(H, C.READ_PARAM, 0x50, bytes((0x01, 0x04))))
    r = p.decode_reply(H, reply)
    assert r.ok and r.body[:2] == bytes((0x01, 0x04))
    forged_write = p.encode_request(H, C.YAW_RESET, 0x51, YAW + bytes(12))
    _, reply = b.send(forged_write)
    assert reply == p.encode_nack(H, C.YAW_RESET, 0x51, N.NOT_AUTHENTIC, 1)  # unsealed


def test_the_flag_is_covered_by_the_response_so_it_cannot_be_stripped_or_added():
    for sent_flags, mac_flags in [(None, REPLY_AUTH_FLAG), (REPLY_AUTH_FLAG, None)]:
        b = Bench()
        b.send(p.encode_request(H, C.UNLOCK_CHALLENGE, 0x12))
        mac = unlock_mac(KEY, NE, NT, SA, TOOL_NAME, ECU_NAME, mac_flags)
        tail = b"" if sent_flags is None else bytes([sent_flags])
        _, reply = b.send(p.encode_request(H, C.UNLOCK_RESPONSE, 0x13, NT + mac + tail))
        assert p.decode_reply(H, reply).nack == N.AUTH_FAILED
    b = Bench()
    b.send(p.encode_request(H, C.UNLOCK_CHALLENGE, 0x12))
    _, reply = b.send(p.encode_request(H, C.UNLOCK_RESPONSE, 0x13, NT + bytes(32) + b"\x02"))
    r = p.decode_reply(H, reply)
    assert (r.nack, r.detail) == (N.OUT_OF_RANGE, 2)  # reserved flag bits


def test_a_lost_sealed_reply_is_sent_again_for_the_same_request_even_after_a_spoofer():
    b = Bench()
    b.unlock()
    request = b.sealed(C.YAW_RESET, 0x60, YAW)
    _, first = b.send(request)
    b.send(p.encode_request(H, C.READ_STATUS, 0x61))  # a spoofer's request from SA in between
    _, again = b.send(request)
    assert again == first and b.session.open_reply(request, again) is not None


@pytest.mark.parametrize("seed", range(3))
def test_lock_reply_is_sealed_with_the_session_it_ends(seed):
    b = Bench()
    b.unlock()
    rng = random.Random(seed)
    for k in range(rng.randrange(1, 5)):
        request, reply = b.send(b.sealed(C.READ_STATUS, 0x70 + k))
        assert b.session.open_reply(request, reply) is not None
    request, reply = b.send(b.sealed(C.LOCK, 0x7F))
    assert p.decode_reply(H, b.session.open_reply(request, reply)).ok
    assert b.svc.security.owner(b.now) is None
