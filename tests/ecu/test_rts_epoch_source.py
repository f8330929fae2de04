"""Which RTS epoch the runtime hands the fusion: the recorded one, or arrival − latency (then
flagged, so the ESKF models the arrival jitter) — real links (GSI, GeoCOM) carry no epoch."""

import dataclasses
import math

import pytest
from ecu_harness import Harness

from prism_ecu.sources.events import RtsEvent


class NoEpochSource:
    """The simulated source with every RTS epoch removed, as a GSI link delivers them."""

    def __init__(self, inner):
        self.inner = inner

    def poll(self, now_s):
        return [dataclasses.replace(e, t_epoch_s=math.nan) if isinstance(e, RtsEvent) else e
                for e in self.inner.poll(now_s)]

    def source_time(self, now_s):
        return self.inner.source_time(now_s)

    @property
    def finished(self):
        return self.inner.finished


@pytest.mark.parametrize(("epoch", "strip", "from_arrival"), [
    ("measured", False, False), ("measured", True, True), ("arrival", False, True)])
def test_the_fusion_is_told_which_epochs_come_from_arrival(epoch, strip, from_arrival):
    h = Harness("pole", seed=2, overrides={"rts": {"epoch": epoch, "latency_s": 0.03}},
                duration_s=30.0)
    try:
        if strip:
            h.rt.source = NoEpochSource(h.rt.source)
        calls = []
        on_rts = h.rt.fusion.on_rts

        def spy(t_epoch_s, t_arrival_s, *polar, epoch_from_arrival=False):
            calls.append((t_epoch_s, t_arrival_s, epoch_from_arrival))
            return on_rts(t_epoch_s, t_arrival_s, *polar, epoch_from_arrival=epoch_from_arrival)

        h.rt.fusion.on_rts = spy
        h.run(3.0)
        assert len(calls) >= 10
        assert all(flag is from_arrival for _, _, flag in calls)
        gaps = [t_arr - t_ep for t_ep, t_arr, _ in calls]
        if from_arrival:
            assert all(g == pytest.approx(0.03, abs=1e-12) for g in gaps)
        else:  # the simulator's own epochs: latency 30 ms ± its jitter
            assert max(abs(g - 0.03) for g in gaps) > 1e-4
    finally:
        h.close()
