"""On-time output under load: validity judged at the send instant on the runtime's clock, a
starved loop degrading to "no fix" / silence, address-claim answers in time, bounded receive
work, and the protocol timers reading the clock after the fusion (simulated clock only)."""

import numpy as np

from prism_ecu.isobus.frame import CanFrame, J1939Id
from prism_ecu.isobus.requests import request_frame
from prism_ecu.nmea2000 import dbc
from prism_ecu.nmea2000.pgn129029 import GnssMethod, decode_129029
from prism_ecu.sim import truth_at


class SlowEstimator:
    """Wraps an estimator; every IMU update costs ``cost_s`` of the (simulated) clock."""

    def __init__(self, inner, clock, cost_s=0.0):
        self.inner, self.clock, self.cost_s = inner, clock, cost_s

    def update(self, t_s, gyro_rad_s, accel_m_s2):
        self.clock.advance(self.cost_s)
        self.inner.update(t_s, gyro_rad_s, accel_m_s2)

    def __getattr__(self, name):
        return getattr(self.inner, name)


class RecordingPort:
    """The runtime's bus port, recording every frame with the clock reading at its send."""

    def __init__(self, inner, clock, recv_cost_s=0.0):
        self.inner, self.clock, self.sent = inner, clock, []
        self.recv_cost_s = recv_cost_s

    def send(self, frame):
        self.sent.append((self.clock.now_s(), frame))
        return self.inner.send(frame)

    def recv(self, timeout_s, now_s):
        frame = self.inner.recv(timeout_s, now_s)
        if frame is not None:
            self.clock.advance(self.recv_cost_s)  # handling a frame takes time too
        return frame


def _slow_harness(harness, cost_s=0.0):
    h = harness()
    slow = SlowEstimator(h.rt.fusion.estimator, h.clock, cost_s)
    h.rt.fusion.estimator = slow
    h.rt.port = RecordingPort(h.rt.port, h.clock)
    return h, slow


def _sent(h, pgn):
    return [(t, f) for t, f in h.rt.port.sent if J1939Id.from_can_id(f.can_id).pgn == pgn]


def _gnss_messages(h):
    """(send time of the last frame, decoded 129029) for every 129029 the ECU sent."""
    from prism_ecu.isobus.fast_packet import FastPacketReceiver

    rx, out = FastPacketReceiver({129029}), []
    for t, f in _sent(h, 129029):
        msg = rx.on_frame(f, t)
        if msg is not None:
            out.append((t, decode_129029(msg.payload)))
    return out


def _source_time_of_129029(h, d):
    utc0 = h.rt.outputs.utc_of(0.0)
    day0 = (utc0 - utc0.replace(year=1970, month=1, day=1, hour=0, minute=0, second=0,
                                microsecond=0)).total_seconds()
    return d.date_days * 86400.0 + d.time_s - day0


def test_a_starved_loop_never_sends_old_data_as_a_fix_and_still_answers_claims(harness):
    """The estimator turns 2.5× slower than real time at 20 s: the fusion falls behind, so
    the RTS epoch it has is older and older at each send; 129029 goes to method 0 and the rapid
    position PGNs stop, while a request for address claim is still answered within 250 ms."""
    h, slow = _slow_harness(harness)
    h.run(20.0)
    assert any(d.method == GnssMethod.RTK_FIXED for _, d in _gnss_messages(h))
    t_starve = h.clock.now_s()
    slow.cost_s = 0.025  # 25 ms of work per 10 ms IMU sample
    h.run(3.0)
    t_request = h.clock.now_s()
    h.send(request_frame(60928, 0x30))
    h.run(0.3)
    answers = [t for t, _ in _sent(h, 60928) if t >= t_request]
    assert answers and answers[0] - t_request <= 0.25
    h.run(6.0)
    stale = h.config.output.stale_timeout_s
    late = [(t, d) for t, d in _gnss_messages(h) if t > t_starve]
    assert late, "129029 keeps coming at 1 Hz"
    for t_send, d in late:
        if d.method in (GnssMethod.RTK_FIXED, GnssMethod.RTK_FLOAT):
            age = h.rt.source.source_time(t_send) - _source_time_of_129029(h, d)
            assert age <= stale + 1e-6, f"129029 sent {age:.2f} s after its epoch as a fix"
            assert abs(d.age_of_corrections_s - age) < 0.02
    assert any(d.method == GnssMethod.NO_GNSS for _, d in late)
    for pgn in (129025, 127250):  # neither position nor heading from seconds ago
        rapid = [t for t, _ in _sent(h, pgn) if t > t_starve + 2.0]
        assert rapid == [], f"{pgn} kept coming from a fusion seconds behind"
    assert not h.rt.status().fresh and h.rt.samples_dropped == 0  # backlog still < its bound


def test_timers_read_the_clock_after_the_fusion(harness):
    """A fusion costing 8 ms per sample (the loop just keeps up): nothing but claims within
    250 ms of the claim and 50 ms or more between the packets of a BAM, both measured at the
    instants the frames were sent."""
    h, _ = _slow_harness(harness, cost_s=0.008)
    h.run(3.0)
    sent = h.rt.port.sent
    t_claim = next(t for t, f in sent if J1939Id.from_can_id(f.can_id).pgn == 60928)
    others = [t for t, f in sent if J1939Id.from_can_id(f.can_id).pgn not in (59904, 60928)]
    assert others and min(others) - t_claim >= 0.25
    h.send(request_frame(65242, 0x30))
    h.run(1.0)
    tp = [t for t, f in sent if J1939Id.from_can_id(f.can_id).pgn in (60416, 60160)]
    assert len(tp) >= 2
    assert min(np.diff(tp)) >= 0.050 - 1e-9


def test_a_babbling_node_does_not_delay_the_rapid_outputs(harness):
    """A foreign node sends faster than the ECU can handle (60 frames per ms, 20 µs of work
    each): the ECU takes a bounded number of frames per step and its 129025 still leaves
    within one frame time (≈ 0.5 ms at 250 kbit/s) of each slot."""
    h = harness()
    h.rt.port = RecordingPort(h.rt.port, h.clock, recv_cost_s=20e-6)
    h.run(15.0)
    junk = CanFrame(J1939Id(6, 0x1F801, 0x42).to_can_id(), bytes(8))
    end = h.clock.now_s() + 3.0
    injected, t0 = 0, h.clock.now_s()
    while h.clock.now_s() < end:
        due = int((h.clock.now_s() - t0) * 60_000) - injected  # 60 frames per ms of clock
        for _ in range(due):
            h.send(junk)
        injected += due
        h.rt.step()
        while h.peer.recv(0) is not None:
            pass
        h.clock.advance(max(h.rt.idle_timeout_s(0.002), 10e-6))  # the real-time loop's sleep
    times = [t for t, _ in _sent(h, 129025) if t > end - 3.0]
    assert len(times) >= 29
    late = np.array(h.rt.send_lateness_s)[-len(times):]
    assert late.max() <= 0.0005
    assert h.rt.stack.counters.frames_in > 50_000


def test_rapid_outputs_carry_the_poi_at_their_slot(harness):
    """With the true attitude, each 129025 as sent is the truth at its send instant to within
    the RTS noise and 1e-7° quantization, and it was pre-built for its slot."""
    h = harness(truth_attitude=True)
    h.rt.port = RecordingPort(h.rt.port, h.clock)
    h.run(40.0)
    geo = h.rt.outputs.geo
    errs = []
    for t, f in _sent(h, 129025)[-200:]:
        v = dbc.decode(f)[1]
        t_src = h.rt.source.source_time(t)
        truth = truth_at(h.sim.trajectory, [t_src], h.sim.lever_arm_imu_to_prism_m,
                         h.sim.lever_arm_imu_to_poi_m).p_poi_n_m[0]
        lat, lon, _ = geo.to_geodetic(*map(float, truth))
        errs.append(np.hypot((v["latitude"] - lat) * 111_200.0,
                             (v["longitude"] - lon) * 111_200.0 * np.cos(np.radians(lat))))
    assert np.sqrt(np.mean(np.square(errs))) < 0.03
    assert h.rt.prebuilt_sent > 0.9 * len(h.rt.send_lateness_s)
    assert max(list(h.rt.send_lateness_s)[-300:]) < 1e-6  # simulated clock: on the slot


def _rapid_errors_m(h, last=200):
    """Horizontal error of each 129025 against the truth at the instant it was sent."""
    geo, errs = h.rt.outputs.geo, []
    for t, f in _sent(h, 129025)[-last:]:
        v = dbc.decode(f)[1]
        truth = truth_at(h.sim.trajectory, [h.rt.source.source_time(t)],
                         h.sim.lever_arm_imu_to_prism_m, h.sim.lever_arm_imu_to_poi_m)
        lat, lon, _ = geo.to_geodetic(*map(float, truth.p_poi_n_m[0]))
        errs.append(np.hypot((v["latitude"] - lat) * 111_200.0,
                             (v["longitude"] - lon) * 111_200.0 * np.cos(np.radians(lat))))
    return np.array(errs)


def test_a_late_rebuild_targets_the_instant_its_frame_leaves(harness, monkeypatch):
    """A loop that reaches each slot late and needs 3 ms to propagate the state: the late
    rebuild is built for now + the measured build-to-send time, so the 129025 as sent is
    closer to the truth when it leaves than one built for the instant the rebuild began."""
    from prism_ecu.ecu import runtime

    def run(predict):
        if not predict:
            monkeypatch.setattr(runtime, "LATE_BUILD_MAX_S", 0.0)
        h = harness(truth_attitude=True)
        h.rt.port = RecordingPort(h.rt.port, h.clock)
        state_at = h.rt.fusion.state_at

        def slow_state_at(t_s):
            h.clock.advance(0.003)
            return state_at(t_s)

        h.rt.fusion.state_at = slow_state_at
        h.run(35.0, step_s=0.0047)  # slots reached 0–4.7 ms late
        late = list(h.rt.send_lateness_s)[-200:]
        assert np.mean(np.array(late) > runtime.LATE_REBUILD_S) > 0.5  # mostly rebuilt
        return np.sqrt(np.mean(np.square(_rapid_errors_m(h)))), h.rt._late_build_s

    rms_predicted, learned_s = run(True)
    rms_plain, _ = run(False)
    assert 0.0025 < learned_s < 0.0035  # the 3 ms build, learned
    assert rms_predicted < 0.6 * rms_plain, (rms_predicted, rms_plain)


def test_nothing_rapid_while_the_fix_is_not_valid(harness):
    """129025/129026/65267/65256 start with the first valid fix (the gate of 129029 method
    4/5) and stop with it when the RTS falls silent."""
    h = harness(rts_cut_s=30.0)
    h.rt.port = RecordingPort(h.rt.port, h.clock)
    valid_at = []  # (clock time, fix valid) after every step
    end = h.clock.now_s() + 35.0
    while h.clock.now_s() < end:
        h.rt.step()
        while h.peer.recv(0) is not None:
            pass
        valid_at.append((h.clock.now_s(), h.rt.status().fresh))
        h.clock.advance(0.001)
    valid = dict(valid_at)
    first_valid = min(t for t, ok in valid_at if ok)
    last_valid = max(t for t, ok in valid_at if ok)
    for pgn in (129025, 129026, 65267, 65256):
        times = [t for t, _ in _sent(h, pgn)]
        assert times and all(valid[t] for t in times), pgn
        assert first_valid <= min(times) <= first_valid + 0.2 + 1e-9, pgn
        assert last_valid - 0.2 - 1e-9 <= max(times) <= last_valid, pgn


def test_rtk_fixed_only_while_the_reported_sigma_is_within_2_cm(harness):
    """Method 4 while the POI's horizontal σ ≤ 2 cm, method 5 (float) above it, with the
    same position either way."""
    h = harness()
    h.rt.port = RecordingPort(h.rt.port, h.clock)
    h.rt.fusion.poi_sigma_h_m = lambda: 0.035
    h.run(16.0)
    floats = [d for _, d in _gnss_messages(h) if d.latitude_deg is not None]
    assert floats and all(d.method == GnssMethod.RTK_FLOAT for d in floats)
    h.rt.fusion.poi_sigma_h_m = lambda: 0.019
    n = len(_gnss_messages(h))
    h.run(3.0)
    fixed = [d for _, d in _gnss_messages(h)[n:]]
    assert fixed and all(d.method == GnssMethod.RTK_FIXED for d in fixed)


def test_fast_session_jumps_to_the_next_event(tmp_path):
    """``--fast``: the simulated clock jumps from event to event (at most IDLE_CAP_QUIET_S
    apart), not 1 ms steps, and every output keeps its rate."""
    import can

    from prism_ecu.config.model import parse_config
    from prism_ecu.harness import session
    from prism_ecu.sim import simulate

    sim = simulate("tractor", seed=0)
    steps = []
    real_step = session.EcuRuntime.step

    def counting(self, *a, **kw):
        steps.append(self.clock.now_s())
        return real_step(self, *a, **kw)

    a = can.Bus(interface="virtual", channel="fast-jump")
    b = can.Bus(interface="virtual", channel="fast-jump")
    try:
        session.EcuRuntime.step = counting
        result = session.run_session(parse_config(sim.config), sim.imu, sim.rts, a, b, 30.0,
                                      realtime=False)
    finally:
        session.EcuRuntime.step = real_step
        a.shutdown()
        b.shutdown()
    assert len(steps) < 30.0 / 0.005  # 1 ms steps would be 30 000
    from prism_ecu.ecu.runtime import IDLE_CAP_QUIET_S

    assert max(np.diff(steps)) <= IDLE_CAP_QUIET_S + 1e-9
    sent = result.runtime.outputs.counters.sent
    assert sent["126992"] == 30 and sent["129029"] == 30


class LateClaimPort(RecordingPort):
    """A port on which an address claim takes ``cost_s`` to leave (a busy transmit queue):
    the frame is on the bus at the clock reading after the send, which is what it records."""

    def __init__(self, inner, clock, cost_s):
        super().__init__(inner, clock)
        self.cost_s = cost_s

    def send(self, frame):
        if J1939Id.from_can_id(frame.can_id).pgn == 60928:
            self.clock.advance(self.cost_s)
        return super().send(frame)


def test_nothing_but_claims_within_250_ms_of_when_the_claim_left(harness):
    """The 250 ms of ISO 11783-5 after a claim count from the instant it left: with a claim
    that takes 30 ms to get out, the first other frame still comes ≥ 250 ms after it."""
    h = harness()
    h.rt.port = LateClaimPort(h.rt.port, h.clock, cost_s=0.030)
    h.run(3.0)
    sent = h.rt.port.sent
    t_claim = next(t for t, f in sent if J1939Id.from_can_id(f.can_id).pgn == 60928)
    others = [t for t, f in sent if J1939Id.from_can_id(f.can_id).pgn not in (59904, 60928)]
    assert others and min(others) - t_claim >= 0.25 - 1e-9, min(others) - t_claim
