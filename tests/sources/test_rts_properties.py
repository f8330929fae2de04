"""Property-based tests of RtsLineDecoder (hypothesis): random bytes, truncations and single bit
flips of valid lines never crash it nor yield an out-of-range event; outside the digits that
carry the observation, a flip or a GSI truncation never changes a value; and a valid line after
arbitrary garbage and a terminator always decodes exactly.

Each property runs twice: a default tier (10 000 examples in all, ~10 s) and a ``slow`` tier
(100 000 in all: ~110 s on a loaded 2-core box, ~0.7 ms per example of which hypothesis itself
takes ~0.6 ms). Valid lines come from a fixed, seeded pool (every format, unit and option) so
that hypothesis spends its time on the bytes, not on building lines."""

import math
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from prism_ecu.sources import geocom, gsi
from prism_ecu.sources.rts_lines import REASON_INTERNAL, RtsLineDecoder

TWO_PI = 2.0 * math.pi
MAX_D_M = gsi.MAX_SLOPE_DISTANCE_M
TERMINATORS = st.sampled_from([b"\r", b"\n", b"\r\n"])
NOTES_GSI8_DMS = (b"11....+000P0007 21.324+24943030 22.324+08336237 31..06+00073493 "
                  b"51....+0000+000 81..06-00068507 82..06-00025318 83..06+00020301 "
                  b"87..16+00000000")
# random bytes mapped onto the characters of the formats, so that near-valid soup is common
_SOUP = b"0123456789.+-* \r\n%R1P,:0123456789.....++*  00000000112233\r\n"
SOUP_TABLE = bytes(_SOUP[i % len(_SOUP)] for i in range(256))


def _settings(n: int) -> settings:
    return settings(max_examples=n, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _pool(n: int, seed: int = 11) -> list[bytes]:
    """Valid GSI-8/16 polar and Cartesian blocks and GeoCOM TMC_GetSimpleMea replies."""
    rnd = random.Random(seed)
    lines = [NOTES_GSI8_DMS]
    for i in range(n):
        gsi16 = rnd.random() < 0.5
        du = rnd.choice(sorted(gsi.DISTANCE_UNITS))
        hr = None if rnd.random() < 0.3 else rnd.uniform(-2.0, 5.0)
        pid = "".join(rnd.choices("0123456789ABCPJM", k=rnd.randint(1, 8)))
        kind = i % 4
        if kind == 0:
            enh = [rnd.uniform(1.0, 700.0) * rnd.choice([-1, 1]) for _ in range(3)]
            line = gsi.format_cartesian_block(pid, *enh, gsi16=gsi16, distance_unit=du,
                                              reflector_height_m=hr, block_number=None)
        else:
            hz, v, sd = rnd.uniform(0, TWO_PI), rnd.uniform(0.01, TWO_PI - 0.01), \
                rnd.uniform(0.5, 900.0)
            if kind == 1:
                rc = rnd.choice([0, 0, geocom.TMC_NO_FULL_CORRECTION,
                                 geocom.TMC_ACCURACY_GUARANTEE])
                line = geocom.format_reply(rc, (f"{hz:.9f}", f"{v:.9f}", f"{sd:.4f}"),
                                           trid=rnd.randint(0, 7))
            else:
                line = gsi.format_polar_block(
                    pid, hz, v, sd, gsi16=gsi16, angle_unit=rnd.choice(sorted(gsi.ANGLE_UNITS)),
                    distance_unit=du, reflector_height_m=hr,
                    block_number=None if rnd.random() < 0.5 else rnd.randint(0, 9999))
        lines.append(line.encode())
    return lines


POOL = _pool(400)
LINES = st.sampled_from(POOL)


def _expected(line: bytes) -> tuple[float, float, float]:
    (e,) = RtsLineDecoder().feed(line + b"\n", 0.0)
    return (e.D_m, e.Hz_rad, e.V_rad)


def _value_positions(line: bytes) -> frozenset[int]:
    """Byte offsets whose digits carry the observation (a flip there may change a value)."""
    text = line.decode("ascii")
    if text.startswith("%R1P"):
        params_at = text.index(",", text.index(":"))
        return frozenset(i for i in range(params_at, len(text)) if text[i].isdigit())
    wanted = {21, 22, 31} if " 31.." in text else {81, 82, 83}
    out: set[int] = set()
    pos = 1 if text[0] == "*" else 0
    for word in text[pos:].split(" "):
        if int(word[:2]) in wanted:
            out.update(range(pos + 7, pos + len(word)))
        pos += len(word) + 1
    return frozenset(out)


EXPECTED = {line: _expected(line) for line in POOL}
VALUE_POSITIONS = {line: _value_positions(line) for line in POOL}


def triples(events: list) -> list[tuple[float, float, float]]:
    return [(e.D_m, e.Hz_rad, e.V_rad) for e in events]


def chunk_bounds(n: int, cuts: list[int]) -> list[tuple[int, int]]:
    """Chunk i is ``data[start:end]``, fed at time ``float(i)``."""
    ends = [*sorted(min(c, n) for c in cuts), n]
    return list(zip([0, *ends[:-1]], ends, strict=True))


def feed_chunked(dec: RtsLineDecoder, data: bytes, cuts: list[int]) -> list:
    events = []
    for i, (start, end) in enumerate(chunk_bounds(len(data), cuts)):
        events += dec.feed(data[start:end], float(i))
    return events


def assert_sane(dec: RtsLineDecoder, events: list, n_bytes: int) -> None:
    c = dec.counters
    assert REASON_INTERNAL not in c.rejected_by_reason
    assert c.bytes_received == n_bytes
    assert c.lines_completed == c.observations_decoded + c.lines_rejected
    assert len(events) == c.observations_decoded
    for e in events:
        assert math.isnan(e.t_epoch_s)
        assert 0.0 < e.D_m <= MAX_D_M and 0.0 <= e.Hz_rad < TWO_PI and 0.0 <= e.V_rad <= math.pi


def test_the_pool_is_valid_and_diverse():
    kinds = {(b"%R1P" in ln, b"*" in ln[:1], b" 31.." in ln) for ln in POOL}
    assert len(kinds) == 5 and len(EXPECTED) == len(POOL)


RANDOM_BYTES = {"raw": st.binary(max_size=600), "soup": st.booleans(),
                "cuts": st.lists(st.integers(0, 600), max_size=4)}
TRUNCATION = {"line": LINES, "cut": st.integers(0, 400), "term": TERMINATORS}
BIT_FLIP = {"line": LINES, "pos": st.integers(0, 400), "bit": st.integers(0, 7),
            "term": TERMINATORS}
GARBAGE = {"garbage": st.binary(max_size=700), "soup": st.booleans(), "line": LINES,
           "t1": TERMINATORS, "t2": TERMINATORS, "cuts": st.lists(st.integers(0, 1200), max_size=4)}


def check_random_bytes(raw: bytes, soup: bool, cuts: list[int]) -> None:
    """Uniform random bytes, or random bytes mapped onto the formats' characters, any chunks."""
    stream = raw.translate(SOUP_TABLE) if soup else raw
    dec = RtsLineDecoder()
    assert_sane(dec, feed_chunked(dec, stream, cuts), len(stream))


def check_truncation(line: bytes, cut: int, term: bytes) -> None:
    """A line cut short, then the whole line: the whole decodes; a cut GSI line never lies."""
    cut = min(cut, len(line))
    dec = RtsLineDecoder()
    first = dec.feed(line[:cut] + term, 1.0)
    second = dec.feed(line + term, 2.0)
    assert_sane(dec, first + second, cut + len(line) + 2 * len(term))
    assert triples(second) == [EXPECTED[line]]
    if not line.startswith(b"%R1P"):  # a GeoCOM number cut short is still a number
        assert all(t == EXPECTED[line] for t in triples(first))


def check_bit_flip(line: bytes, pos: int, bit: int, term: bytes) -> None:
    """Valid, flipped, valid: the valid ones decode; the flipped one changes no value unless
    the flip hit a digit of the observation itself (GSI and GeoCOM have no checksum)."""
    pos %= len(line)
    flipped = bytearray(line)
    flipped[pos] ^= 1 << bit
    dec = RtsLineDecoder()
    primed = dec.feed(line + term, 0.0)
    hit = dec.feed(bytes(flipped) + term, 1.0)
    after = dec.feed(line + term, 2.0)
    assert_sane(dec, primed + hit + after, 3 * (len(line) + len(term)))
    assert triples(primed + after) == [EXPECTED[line]] * 2
    if pos not in VALUE_POSITIONS[line]:
        assert all(t == EXPECTED[line] for t in triples(hit))


def check_garbage_then_line(garbage: bytes, soup: bool, line: bytes, t1: bytes, t2: bytes,
                            cuts: list[int]) -> None:
    """Garbage, a terminator, a valid line: the line decodes exactly, stamped by its chunk."""
    head = (garbage.translate(SOUP_TABLE) if soup else garbage) + t1 + line
    stream = head + t2
    dec = RtsLineDecoder()
    events = feed_chunked(dec, stream, cuts)
    assert_sane(dec, events, len(stream))
    assert events, "the valid line was lost"
    assert triples(events[-1:]) == [EXPECTED[line]]
    (completing,) = [i for i, (a, b) in enumerate(chunk_bounds(len(stream), cuts))
                     if a <= len(head) < b]
    assert events[-1].t_arrival_s == float(completing)


# default tier: 10 000 examples in all
test_random_bytes_never_crash = _settings(3_000)(given(**RANDOM_BYTES)(check_random_bytes))
test_truncated_lines_never_change_a_gsi_value = _settings(2_000)(
    given(**TRUNCATION)(check_truncation))
test_bit_flips_never_change_a_value_outside_the_observation_digits = _settings(3_000)(
    given(**BIT_FLIP)(check_bit_flip))
test_a_valid_line_after_garbage_decodes_exactly = _settings(2_000)(
    given(**GARBAGE)(check_garbage_then_line))

# slow tier (pytest -m slow): 100 000 examples in all
test_random_bytes_never_crash_100k = pytest.mark.slow(
    _settings(30_000)(given(**RANDOM_BYTES)(check_random_bytes)))
test_truncated_lines_never_change_a_gsi_value_100k = pytest.mark.slow(
    _settings(20_000)(given(**TRUNCATION)(check_truncation)))
test_bit_flips_never_change_a_value_outside_the_observation_digits_100k = pytest.mark.slow(
    _settings(30_000)(given(**BIT_FLIP)(check_bit_flip)))
test_a_valid_line_after_garbage_decodes_exactly_100k = pytest.mark.slow(
    _settings(20_000)(given(**GARBAGE)(check_garbage_then_line)))
