"""Fixtures of the ECU runtime tests."""

import pytest
from ecu_harness import Harness


@pytest.fixture
def harness():
    made = []

    def make(**kw):
        h = Harness(**kw)
        made.append(h)
        return h

    yield make
    for h in made:
        h.close()
