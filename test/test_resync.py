"""Sample alignment after gaps: lockstep fails on a lost input, realtime resynchronises."""

import numpy as np
import pytest

from neuro_mrac import topics
from neuro_mrac.core.config import load_config
from neuro_mrac.core.controller import Controller
from neuro_mrac.core.identifier import Identifier
from neuro_mrac.nodes import aligner
from neuro_mrac.nodes.aligner import Aligner, Input, LostError, StaleError
from neuro_mrac.wire import Codec

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

OUT, R, A, S = (topics.PLANT_OUTPUT, topics.REFERENCE, topics.AUGMENTED_OUTPUT,
                topics.SENSITIVITY)


def controller_aligner(realtime: bool, backlog: int = 50) -> Aligner:
    """The controller's inputs: y(k) (clock), r(k), ym(k) sent at k-1, J(k-1)."""
    inputs = [Input(OUT, Codec.of(OUT.fields), 0, True), Input(R, Codec.of(R.fields)),
              Input(A, Codec.of(A.fields), 1), Input(S, Codec.of(S.fields), 1)]
    return Aligner(inputs, realtime=realtime, backlog=backlog)


def feed(al: Aligner, k: int, lagged: bool = True, resolve: bool = True) -> list:
    """Every input of sample k as the graph sends them: r ahead, then ym and J, y last."""
    v = np.zeros(1)
    fired = al.add(R.name, k, v, resolve)
    if lagged and k >= 1:
        fired += al.add(A.name, k - 1, v, resolve)
        fired += al.add(S.name, k - 1, v, resolve)
    return fired + al.add(OUT.name, k, v, resolve)


def running(n: int, realtime: bool = True, backlog: int = 50) -> Aligner:
    """A controller aligner that has served samples 0 .. n-1."""
    al = controller_aligner(realtime, backlog)
    for k in range(n):
        feed(al, k)
    return al


def test_lockstep_lost_input_fails_naming_topic_and_index():
    """a later index first means the missing one can never come: LostError names it."""
    al = running(3, realtime=False)
    al.add(R.name, 3, np.zeros(1))
    al.add(A.name, 2, np.zeros(1))
    al.add(S.name, 2, np.zeros(1))
    with pytest.raises(LostError, match=r"plant/output\[3\] lost: plant/output\[4\]"):
        al.add(OUT.name, 4, np.zeros(1))


def test_lockstep_out_of_window_index_is_a_drop_not_a_loss():
    """a stray far-future index is dropped as 'future' (the run goes on)."""
    al = controller_aligner(realtime=False)
    with pytest.raises(StaleError) as exc:
        al.add(OUT.name, 5000, np.zeros(1))
    assert exc.value.cause == "future"
    assert [f[0] for f in feed(al, 0)] == [0]


def test_realtime_lost_clock_message_skips_that_sample():
    """y(5) lost: sample 5 is skipped as a gap of 1 once y(6) is in, then 6 runs."""
    al = running(5)
    v = np.zeros(1)
    al.add(R.name, 5, v)
    al.add(A.name, 4, v)
    al.add(S.name, 4, v)
    fired = feed(al, 6)
    assert [(k, gap) for k, _, gap in fired] == [(6, 1)]
    assert al.resyncs == 1 and al.skipped == 1
    assert al.gaps[0]["from"] == 5 and al.gaps[0]["to"] == 6
    # a message of the skipped sample arriving late is counted as such, not as stale
    with pytest.raises(StaleError) as exc:
        al.add(A.name, 4, v)            # ym(5) travels as index 4: sample 5 was skipped
    assert exc.value.cause == "resynced"
    with pytest.raises(StaleError) as exc:
        al.add(A.name, 1, v)
    assert exc.value.cause == "stale"


def test_realtime_backlog_jumps_to_the_newest_sample():
    """a node far behind (it was stopped) serves the newest sample, not the backlog."""
    al = running(3, backlog=5)
    # stopped: what it finds queued when it continues is samples 40..60 (older ones gone)
    for k in range(40, 61):
        feed(al, k, resolve=False)
    fired = al.resolve()
    assert [(k, gap) for k, _, gap in fired] == [(60, 57)]
    assert al.next_k == 61 and al.skipped == 57 and al.resyncs == 1
    assert [f[0] for f in feed(al, 61)] == [61]


def test_realtime_short_backlog_catches_up_in_order():
    """two samples queued (a late wake-up): both run, no resync."""
    al = controller_aligner(realtime=True, backlog=5)
    feed(al, 0)
    feed(al, 1, resolve=False)
    feed(al, 2, resolve=False)
    assert [(k, gap) for k, _, gap in al.resolve()] == [(1, 0), (2, 0)]
    assert al.resyncs == 0


def test_realtime_lagged_input_of_a_stalled_producer_is_not_waited_for():
    """J stopped coming (the sensitivity stalled): each sample runs as soon as y and r are in."""
    al = running(3)
    v = np.zeros(1)
    al.add(A.name, 2, v)
    al.add(R.name, 3, v)
    # J(2) not in, but its producer delivered J(1): worth waiting for
    assert al.add(OUT.name, 3, v) == []
    al.add(R.name, 4, v)
    al.add(A.name, 3, v)
    # a newer clock message: sample 3 runs without J(2); J is now two behind, so
    # sample 4 does not wait for J(3) either
    fired = al.add(OUT.name, 4, v)
    assert [k for k, _, _ in fired] == [3, 4]
    assert fired[0][1][S.name] is None and fired[1][1][S.name] is None
    assert al.incomplete == 2 and al.resyncs == 0


def test_realtime_resyncs_beyond_the_window_after_a_long_stall():
    """after a stall longer than the window, two consecutive clock indices resync the node."""
    al = controller_aligner(realtime=True)
    feed(al, 0)
    v = np.zeros(1)
    far = 5000
    with pytest.raises(StaleError):
        al.add(OUT.name, far, v)       # one far index alone may be a stray: dropped
    al.add(OUT.name, far + 1, v)
    assert al.next_k == far + 1
    assert [(k, g) for k, _, g in al.add(R.name, far + 1, v)] == [(far + 1, far)]
    assert al.resyncs == 1 and al.skipped == far


def test_realtime_single_stray_far_index_does_not_move_the_node():
    """a lone out-of-window index on the clock is dropped; the stream goes on."""
    al = controller_aligner(realtime=True)
    feed(al, 0)
    with pytest.raises(StaleError):
        al.add(OUT.name, 90000, np.zeros(1))
    assert [f[0] for f in feed(al, 1)] == [1]
    assert al.resyncs == 0


def example1_params(section: str) -> dict:
    return load_config("config/example1.yaml").params(section)


class _Clock:
    """``time`` for the aligner, standing still unless moved (``now``)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def monotonic(self) -> float:
        return self.now


def test_realtime_samples_long_past_are_not_served(monkeypatch):
    """a link repaired after a stall delivers old samples: they are skipped, not served.

    On the aligner's own clock: on the wall clock, a test descheduled for more than the
    5-sample backlog (20 ms) between the stall and sample 250 saw 250 as long past too
    (a fresh clone at load average 35 on 2 cores).
    """
    clock = _Clock()
    monkeypatch.setattr(aligner, "time", clock)
    al = controller_aligner(realtime=True, backlog=5)
    al.sample_time = 0.004
    feed(al, 0)
    clock.now += 1.0          # sample 0 was due 1 s ago: sample 250 is due now
    fired = []
    for k in range(1, 30):    # what the repair delivers first: samples 1 s old
        fired += feed(al, k)
    assert fired == [] and al.next_k == 30
    fired = feed(al, 250)
    assert [(k, g) for k, _, g in fired] == [(250, 249)]


def switched_in_controller() -> tuple[Controller, int]:
    """Example 1's controller past its switch-in (a constant J), and the next sample."""
    ctrl = Controller.from_params(example1_params("controller"), 0)
    switch = ctrl.warmup_max_samples + 5
    for k in range(switch):
        ctrl.step(k, [0.1 * np.sin(k / 20)], [np.sin(k / 20)], [0.1], [0.1], [0.5])
    assert ctrl.switch_k is not None
    return ctrl, switch


def test_controller_resync_keeps_weights_and_learns_from_the_next_error():
    """after resync(k) the step at k does not learn; the one at k+1 does."""
    ctrl, switch = switched_in_controller()
    ctrl.resync(switch + 400, u_applied=[0.0], learn_from=switch + 401)
    before = ctrl.net.params.copy()
    ctrl.step(switch + 400, [0.3], [0.5], [0.1], [0.9], [0.5])
    assert np.array_equal(ctrl.net.params, before)       # no step across the gap
    assert np.all(ctrl.x[1:ctrl.ny] == ctrl.x[0])         # y taps held at y(k)
    ctrl.step(switch + 401, [0.3], [0.5], [0.1], [0.9], [0.5])
    assert not np.array_equal(ctrl.net.params, before)   # eps(k+1): learning again


def test_controller_does_not_learn_from_a_command_the_plant_did_not_apply():
    """u_applied differs from the u(k-1) sent (held over, watchdog): no step at k."""
    ctrl, switch = switched_in_controller()
    # eps < 0 here: a step would lower u, away from the limit the output is clipped at
    [u] = ctrl.step(switch, [0.2], [0.5], [0.1], [-0.5], [0.5])
    before = ctrl.net.params.copy()
    ctrl.step(switch + 1, [0.3], [0.5], [0.1], [-0.5], [0.5], u_applied=[u + 0.25])
    assert np.array_equal(ctrl.net.params, before)
    u = ctrl.u_prev
    ctrl.step(switch + 2, [0.3], [0.5], [0.1], [-0.5], [0.5], u_applied=u)
    assert not np.array_equal(ctrl.net.params, before)


def test_identifier_resync_neither_scores_nor_learns_across_the_gap():
    """the first observe after resync returns no prediction and leaves the weights."""
    ident = Identifier.from_params(example1_params("identifier"), 0)
    for k in range(50):
        ident.observe([np.sin(k / 10)], [np.cos(k / 10)])
    ident.resync()
    before = ident.net.params.copy()
    assert ident.observe([2.0], [0.5]) is None
    assert np.array_equal(ident.net.params, before)
    assert ident.observe([2.1], [0.5]) is not None
    assert not np.array_equal(ident.net.params, before)


def test_metrics_skip_missing_samples_instead_of_turning_nan():
    """a graph run's missing samples are left out of the metrics and counted, not NaN."""
    from neuro_mrac.core.metrics import summarize
    n = 300
    t = np.arange(n) * 0.01
    yd = np.sin(t)
    y = yd + 0.01
    u = np.cos(t)
    y[100:160] = np.nan         # a gap: nothing recorded for these samples
    u[100:170] = np.nan
    s = summarize(y, yd, u, None, 0.01, missing="skip")
    assert s["samples_missing"] == 60 and s["commands_missing"] == 70
    assert abs(s["rmse"] - 0.01) < 1e-12 and abs(s["rmse_last_third"] - 0.01) < 1e-12
    assert np.isfinite(s["u_total_variation_per_s_last_third"]) and not s["diverged"]
    assert np.isnan(summarize(y, yd, u, None, 0.01)["rmse"])   # one process: NaN is NaN
    y[250] = np.inf                                            # a non-finite value diverged
    assert summarize(y, yd, u, None, 0.01, missing="skip")["diverged"]


def test_summary_gaps_name_the_missing_ranges_per_topic():
    """signal_gaps: per topic, how many samples are missing and where."""
    from neuro_mrac.orchestrator import signal_gaps
    rows = np.zeros((50, 1))
    rows[10:20] = np.nan
    rows[30] = np.nan
    pred = np.zeros((50, 1))
    pred[-1] = np.nan            # the last prediction is never made: not a gap
    gaps = signal_gaps({"plant/command": rows, "identifier/prediction": pred}, 50)
    assert gaps == {"plant/command": {"missing": 11, "ranges": [[10, 20], [30, 31]]}}
