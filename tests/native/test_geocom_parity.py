"""The board's GeoCOM decoder (firmware/core sp_geocom) against sources/geocom.py: the same reply
lines into both give the same rejection reason, or the same measurement to the last bit.

Lines: replies from ``geocom.format_reply`` for TMC_GetSimpleMea and TMC_GetCoordinate with
numbers printed many ways (repr, fixed decimals, exponents, signs, leading zeros), OK, warning
and error codes, with and without transaction id and CRC; then the same lines mutated
(characters replaced, dropped, inserted; parameters dropped or repeated; terminators), seeded.
"""

from __future__ import annotations

import math
import random
import struct
from decimal import Decimal, getcontext
from typing import Any

import pytest

from prism_ecu.sources import geocom

ALPHABET = "0123456789,,,:%RP1.e+-E \r\nx_"
CASES = 6_000
RPCS = (geocom.GET_SIMPLE_MEA, geocom.GET_COORDINATE)
CODES = (0,) * 12 + (1283, 1284, 1285, 8710, 3077, 2)


def _number(rng: random.Random, x: float) -> str:
    """``x`` printed as an instrument or a fixture might."""
    style = rng.randrange(7)
    if style == 0:
        return repr(x)
    if style == 1:
        return f"{x:.{rng.randrange(0, 13)}f}"
    if style == 2:
        return f"{x:.{rng.randrange(0, 17)}e}"
    if style == 3:
        return f"{x:+.{rng.randrange(1, 10)}f}"
    if style == 4:
        return "00" + f"{abs(x):.6f}" if x >= 0 else f"{x:.6f}"
    if style == 5:
        return f"{x:.{rng.randrange(1, 20)}g}"
    return f"{x:.9f}".rstrip("0")


def _params(rng: random.Random, rpc: int) -> tuple[str, ...]:
    """Parameters of the RPC, now and then just outside their ranges."""
    if rpc == geocom.GET_SIMPLE_MEA:
        def angle() -> float:
            if rng.random() < 0.85:
                return rng.uniform(0, 2 * math.pi)
            return rng.choice([rng.uniform(-1e-8, 1e-8), 2 * math.pi + rng.uniform(-1e-8, 1e-8),
                               rng.uniform(0, 7)])

        sd = (rng.uniform(0.5, 800.0) if rng.random() < 0.85
              else rng.choice([rng.uniform(4999, 5001), 0.0, -1.0]))
        return (_number(rng, angle()), _number(rng, angle()), _number(rng, sd))
    out = []
    for i in range(8):
        if i in (3, 7):
            out.append(str(rng.choice([rng.randrange(10**9)] * 6 + [0, -rng.randrange(3), 10**18])))
        else:
            out.append(_number(rng, rng.choice([rng.uniform(-1e6, 1e7)] * 10 + [
                rng.uniform(-20, 20), rng.uniform(9.99e6, 1.01e7)])))
    return tuple(out)


def _reply(rng: random.Random, rpc: int) -> str:
    """One reply line, maybe with a CRC, a terminator."""
    rc_com = 0 if rng.random() < 0.9 else rng.choice([3077, 3101, 1])
    trid = rng.choice([None, 0, rng.randrange(100000)])
    crc = trid is not None and rng.random() < 0.5
    line = geocom.format_reply(rng.choice(CODES), _params(rng, rpc), rc_com=rc_com, trid=trid,
                               crc=crc)
    return line + rng.choice(["", "", "\r\n", "\n", "\r"])


def _mutate(rng: random.Random, line: str) -> str:
    """One to three random edits of a line."""
    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(6)
        fields = line.split(",")
        if op == 0 and line:
            i = rng.randrange(len(line))
            line = line[:i] + rng.choice(ALPHABET) + line[i + 1:]
        elif op == 1 and line:
            i = rng.randrange(len(line))
            line = line[:i] + line[i + 1:]
        elif op == 2:
            i = rng.randrange(len(line) + 1)
            line = line[:i] + rng.choice(ALPHABET) + line[i:]
        elif op == 3 and len(fields) > 2:
            del fields[rng.randrange(2, len(fields))]
            line = ",".join(fields)
        elif op == 4:
            fields.insert(rng.randrange(1, len(fields) + 1), rng.choice(fields))
            line = ",".join(fields)
        else:
            line = line.rstrip("\r\n") + rng.choice(["", "\r\n", " ", "\r\r\n", ","])
    return line


def _python(line: str, rpc: int, require_crc: bool, max_d: float) -> tuple[str, Any]:
    """(reason, measurement or error) from the Python reference."""
    try:
        if rpc == geocom.GET_SIMPLE_MEA:
            return "ok", geocom.decode_simple_mea(line, max_distance_m=max_d,
                                                  require_crc=require_crc)
        return "ok", geocom.decode_coordinate(line, require_crc=require_crc)
    except geocom.GeoComError as e:
        return e.reason, e


def _c(sp_core: Any, line: str, rpc: int, require_crc: bool, max_d: float) -> tuple[str, Any]:
    """(reason, observation struct) from the C decoder."""
    ffi, lib = sp_core
    s = ffi.new("sp_geocom_settings_t *")
    lib.sp_geocom_default_settings(s)
    s.require_crc = int(require_crc)
    s.max_distance_m = max_d
    out = ffi.new("sp_geocom_obs_t *")
    raw = line.encode("ascii")
    r = lib.sp_geocom_decode(raw, len(raw), rpc, s, out)
    return ffi.string(lib.sp_geocom_reason_name(r)).decode(), out


def _bits(x: float) -> bytes:
    """The IEEE-754 bits (so -0.0 and 0.0 differ)."""
    return struct.pack("<d", x)


def _same(py: Any, c: Any, rpc: int) -> None:
    """Field-by-field identity of a Python measurement and the C struct."""
    assert c.rpc == rpc and c.rc == py.rc
    assert c.trid == (-1 if py.trid is None else py.trid)
    if rpc == geocom.GET_SIMPLE_MEA:
        pairs = [(c.Hz_rad, py.Hz_rad), (c.V_rad, py.V_rad),
                 (c.slope_distance_m, py.slope_distance_m)]
    else:
        pairs = [(c.E_m, py.E_m), (c.N_m, py.N_m), (c.H_m, py.H_m), (c.E_cont_m, py.E_cont_m),
                 (c.N_cont_m, py.N_cont_m), (c.H_cont_m, py.H_cont_m)]
        assert (c.time_ms, c.time_cont_ms) == (py.time_ms, py.time_cont_ms)
    for a, b in pairs:
        assert _bits(a) == _bits(b), (a, b)


@pytest.mark.parametrize("seed", [0, 1])
def test_same_reason_and_values_as_python(sp_core: Any, seed: int) -> None:
    """Every line: the same reason (and code); every accepted line: the same values, bit for bit."""
    rng = random.Random(seed)
    seen: dict[str, int] = {}
    for i in range(CASES):
        rpc = rng.choice(RPCS)
        line = _reply(rng, rpc)
        if i % 3:
            line = _mutate(rng, line)
        require_crc = rng.random() < 0.3
        max_d = rng.choice([5000.0, 5000.0, 300.0])
        reason_py, res_py = _python(line, rpc, require_crc, max_d)
        reason_c, res_c = _c(sp_core, line, rpc, require_crc, max_d)
        assert reason_c == reason_py, (line, rpc, require_crc)
        if reason_py == "ok":
            _same(res_py, res_c, rpc)
        elif reason_py in ("geocom_com_error", "geocom_return_code"):
            assert res_c.code == res_py.code, line
        seen[reason_py] = seen.get(reason_py, 0) + 1
    # the lines reach every rejection reason (else the test proves less than it says)
    assert set(seen) >= {"ok", "geocom_syntax", "geocom_checksum", "geocom_com_error",
                         "geocom_return_code", "geocom_parameters", "geocom_range"}, seen
    assert seen["ok"] > CASES // 10, seen


@pytest.mark.parametrize("line", [
    "", "%R1P", "%R1P,0,6:0,1.939234567,1.415678901,12.3456", "%R1P,0:0,0.5,1.5,10.0\r\n",
    "%R1P,0,0:0,6.2831853072,1.5,2.0", "%R1P,0,0:0,-0.0,1.5,2.0", "%R1P,0,0:0,-1e-10,1.5,2.0",
    "%R1P,0,0:0,.5,1.,+2e+003", "%R1P,0,0:0,1.0,1.5,1e999", "%R1P,0,0:0,1.0,1.5,1e-999",
    "%R1P,0,0:0,0.1234567890123456789012345,1.5,2.0", "%R1P,0,0:0,1.0,1.5,2.0,",
    "%R1P,0,0:0,1.0,1.5, 2.0", "%R1P,0,0:0,1.0,1.5,1_0", "%R1P,0,1,11263:0,1.0,1.5,20.009",
    "%R1P,0,1,99999:0,1.0,1.5,20.009", "%R1P,00000,00007:01283,1,1,1", "%R1P,0,0:0\r\n\r\n",
])
def test_fixed_lines(sp_core: Any, line: str) -> None:
    """Hand-picked edge cases (documented examples, boundaries) agree too, for both RPCs."""
    for rpc in RPCS:
        for require_crc in (False, True):
            reason_py, res_py = _python(line, rpc, require_crc, 5000.0)
            reason_c, res_c = _c(sp_core, line, rpc, require_crc, 5000.0)
            assert reason_c == reason_py, (line, rpc)
            if reason_py == "ok":
                _same(res_py, res_c, rpc)


def test_unknown_rpc_is_refused(sp_core: Any) -> None:
    """An RPC the decoder does not know is an argument error, not a guess (C only)."""
    reason, out = _c(sp_core, "%R1P,0,0:0,1.0,1.5,2.0", 9999, False, 5000.0)
    assert reason == "geocom_rpc" and out.rpc == 0


def _number_texts(rng: random.Random) -> list[str]:
    """Numbers for the decimal conversion: any finite double's repr or fewer digits, near
    halfway cases (midpoints between doubles to 17-40 digits), tiny and subnormal values."""
    getcontext().prec = 60
    out: list[str] = []
    for _ in range(3000):
        x = struct.unpack("<d", struct.pack("<Q", rng.getrandbits(64)))[0]
        if not math.isfinite(x):
            continue
        if abs(x) > geocom.MAX_COORDINATE_M:
            x = math.ldexp(math.frexp(x)[0], rng.randrange(-1074, 23))
        out.append(repr(x))
        out.append(f"{x:.{rng.randrange(1, 25)}e}")
        up = math.nextafter(x, math.inf)
        mid = (Decimal(x) + Decimal(up)) / 2
        out.append(f"{mid:.{rng.randrange(16, 39)}e}")
    return [*out, "5e-324", "2.4703282292062328e-324", "2.4703282292062327e-324", "1e-400",
                  "2.2250738585072011e-308", "2.2250738585072012e-308", "9007199254740993",
                  "9007199254740992.5", "0.1000000000000000055511151231257827",
                  "00000.0000e-05"]


def test_numbers_convert_like_float(sp_core: Any) -> None:
    """Each number as the first TMC_GetCoordinate parameter: the C value is float(text)."""
    rng = random.Random(7)
    rest = ",0,0,0,0,0,0,0"
    for text in _number_texts(rng):
        line = "%R1P,0,0:0," + text + rest
        reason_py, res_py = _python(line, geocom.GET_COORDINATE, False, 5000.0)
        reason_c, res_c = _c(sp_core, line, geocom.GET_COORDINATE, False, 5000.0)
        assert reason_c == reason_py, text
        if reason_py == "ok":
            assert _bits(res_c.E_m) == _bits(res_py.E_m), text
