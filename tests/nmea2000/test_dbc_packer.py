"""The hand packer of dbc.encode_payload gives cantools' bytes for every DBC message."""

from __future__ import annotations

import random

import pytest

from prism_ecu.nmea2000 import dbc


def _values(pgn: int, rng: random.Random) -> dict[str, dbc.SignalValue]:
    """Random physical values inside each signal's range, NA (None) and choice names."""
    out: dict[str, dbc.SignalValue] = {}
    for sig in dbc.message_for_pgn(pgn).signals:
        low, high = dbc._raw_limits(sig)
        pick = rng.random()
        if pick < 0.15 and sig.raw_initial is not None:
            out[sig.name] = None
        elif pick < 0.25 and sig.choices:
            out[sig.name] = str(rng.choice(list(sig.choices.values())))
        else:
            raw = rng.choice([low, high, rng.randint(low, high)])
            out[sig.name] = sig.conversion.raw_to_scaled(raw, decode_choices=False)
    return out


@pytest.mark.parametrize("pgn", sorted(dbc.payload_pgns()))
def test_packer_matches_cantools(pgn: int) -> None:
    assert dbc._packer(pgn) is not None  # every DBC message takes the fast path
    rng = random.Random(pgn)
    for _ in range(300):
        values = _values(pgn, rng)
        assert dbc.encode_payload(pgn, values) == dbc._encode_cantools(pgn, values), values


def test_packer_keeps_the_errors() -> None:
    with pytest.raises(dbc.DbcCodecError, match="no signal"):
        dbc.encode_payload(129025, {"latitude": 1.0, "bogus": 2})
    with pytest.raises(dbc.DbcCodecError, match="outside"):
        dbc.encode_payload(129025, {"latitude": 91.0, "longitude": 0.0})
    with pytest.raises(dbc.DbcCodecError, match="not finite"):
        dbc.encode_payload(129026, {"cog": float("nan")})


def test_worked_example_129025() -> None:
    # docs/pgns.md: 48.1234567 N 11.5678901 E
    got = dbc.encode_payload(129025, {"latitude": 48.1234567, "longitude": 11.5678901})
    assert got.hex(" ").upper() == "87 0E AF 1C B5 1E E5 06"
