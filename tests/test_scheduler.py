"""Behaviour of the fixed-rate scheduler, its clocks and statistics (no timing assertions)."""
from __future__ import annotations

import gc
import logging
import os
import re
import signal
import tracemalloc

import numpy as np
import pytest

from hil_runtime.timing import (LockstepClock, RealtimeClock, RingBuffer, Scheduler, SchedulerStats, apply_realtime,
                                percentile, restore_realtime)


class FakeTime:
    """Injectable monotonic source: every read costs read_cost_ns, sleep advances exactly."""

    def __init__(self, start_ns: int = 10**9, read_cost_ns: int = 1000):
        self.ns = start_ns
        self.read_cost_ns = read_cost_ns

    def monotonic_ns(self) -> int:
        self.ns += self.read_cost_ns
        return self.ns

    def sleep(self, s: float) -> None:
        self.ns += round(s * 1e9)


def fake_rt(tick_s=0.01, policy="skip"):
    ft = FakeTime()
    return ft, RealtimeClock(tick_s, spin_margin_s=200e-6, overrun_policy=policy,
                             monotonic_ns=ft.monotonic_ns, sleep=ft.sleep)


# --- order, periods, phases ----------------------------------------------------------------
RUNTIME_TASK_ORDER = ("receive", "estimate", "control", "safety", "transmit", "status", "record")   # an example order
PERIODS = {"receive": (1, 0), "estimate": (1, 0), "control": (5, 2), "safety": (1, 0),
           "transmit": (1, 0), "status": (10, 3), "record": (2, 1)}


def test_fixed_order_and_integer_periods_with_phases():
    log = []
    s = Scheduler(LockstepClock(0.01))
    for name in reversed(RUNTIME_TASK_ORDER):            # register out of order ...
        p, ph = PERIODS[name]
        s.add_task(name, lambda k, t, n=name: log.append((k, n)), p, ph)
    s.set_order(RUNTIME_TASK_ORDER)                      # ... then fix the order explicitly
    s.run(max_ticks=40)
    expected = [(k, n) for k in range(40) for n in RUNTIME_TASK_ORDER
                if k % PERIODS[n][0] == PERIODS[n][1]]
    assert log == expected
    assert [k for k, n in log if n == "control"] == [2, 7, 12, 17, 22, 27, 32, 37]
    assert [k for k, n in log if n == "status"] == [3, 13, 23, 33]
    assert s.stats.tasks["status"].count == 4 and s.stats.tasks["receive"].count == 40
    assert s.due_tasks(13) == ("receive", "estimate", "safety", "transmit", "status", "record")


def test_registration_errors():
    s = Scheduler(LockstepClock())
    s.add_task("a", lambda k, t: None)
    with pytest.raises(ValueError):
        s.add_task("a", lambda k, t: None)
    with pytest.raises(ValueError):
        s.add_task("b", lambda k, t: None, period_ticks=4, phase_ticks=4)
    with pytest.raises(ValueError):
        s.add_task("c", lambda k, t: None, period_ticks=0)
    with pytest.raises(ValueError):
        s.set_order(["a", "zzz"])
    with pytest.raises(ValueError):
        RealtimeClock(overrun_policy="burst")


# --- lockstep determinism -------------------------------------------------------------------
def _lockstep_run(n):
    out, state = [], {"x": 0.3}

    def step(k, t):
        state["x"] = 3.9 * state["x"] * (1.0 - state["x"]) + 1e-3 * np.sin(t)   # chaotic map
        out.append((k, t, state["x"]))

    s = Scheduler(LockstepClock(0.01))
    s.add_task("step", step)
    s.run(max_ticks=n)
    return out, s


def test_lockstep_times_exact_and_runs_identical():
    a, s = _lockstep_run(100_001)
    b, _ = _lockstep_run(100_001)
    assert a == b                                        # bit-identical, run after run
    assert all(t == k * 0.01 for k, t, _ in a)           # index times tick, never accumulated
    assert a[-1][1] == 1000.0
    acc = 0.0
    for _ in range(100_000):
        acc += 0.01
    assert acc != a[-1][1]                               # an accumulating clock would differ
    assert s.stats.ticks == 100_001 and s.stats.slack_us.count == 0 and s.stats.overruns == 0


def test_lockstep_external_driver_run_tick():
    ref, _ = _lockstep_run(30)
    got, state = [], {"x": 0.3}

    def step(k, t):
        state["x"] = 3.9 * state["x"] * (1.0 - state["x"]) + 1e-3 * np.sin(t)
        got.append((k, t, state["x"]))

    s = Scheduler(LockstepClock(0.01))
    s.add_task("step", step)
    for k in range(30):                                  # e.g. one call per sim-tick frame
        assert s.run_tick(k) == ("step",)
    assert got == ref
    with pytest.raises(ValueError):
        s.run_tick(29)                                   # duplicate / old sim tick
    s.run_tick(33)                                       # lost sim ticks 30..32
    assert s.stats.skipped_ticks == 3 and s.last_tick == 33
    s.run(max_ticks=2)                                   # loop mode continues after the last tick
    assert [k for k, _, _ in got[-3:]] == [33, 34, 35]


# --- real-time clock with injected time: skipping, no burst, rate-limited warnings ----------
def _overrun_run(policy, long_ticks, long_s, duration_s, ft_clock=None):
    ft, clock = ft_clock or fake_rt(policy=policy)
    ran = []

    def work(k, t):
        ran.append(k)
        if k in long_ticks:
            ft.sleep(long_s)

    s = Scheduler(clock)
    s.add_task("work", work)
    s.add_task("after", lambda k, t: None)
    s.run(duration_s=duration_s, catch_sigint=False)
    return ran, s


def test_realtime_overrun_skips_missed_ticks_without_burst():
    ran, s = _overrun_run("skip", {5, 20}, 0.025, 0.5)
    # tick 5 ends ~75 ms after t0: releases 6 and 7 have passed -> skipped, next is 8
    assert ran == list(range(0, 6)) + list(range(8, 21)) + list(range(23, 50))
    st = s.stats
    assert st.ticks == len(ran) == 46 and st.skipped_ticks == 4 and st.overruns == 2
    assert st.ticks + st.skipped_ticks == 50
    assert st.max_consecutive_overruns == 1 and st.consecutive_overruns == 0
    assert -16_000 < st.slack_us.min < -14_000           # 60 ms release vs ~75 ms completion
    assert st.summary()["slack_median_us"] > 9_000       # normal ticks have ~all of 10 ms
    assert st.lateness_us.max < 10                       # fake clock: spin hits the release


def test_realtime_late_policy_runs_latest_missed_tick_once():
    ran, s = _overrun_run("late", {5}, 0.025, 0.2)
    assert ran == list(range(0, 6)) + list(range(7, 20))  # 6 skipped, 7 run late, no burst
    assert s.stats.skipped_ticks == 1 and s.stats.overruns == 1


def test_realtime_phase_preserved_after_skip():
    ft, clock = fake_rt()
    starts = {}

    def work(k, t):
        starts[k] = ft.ns
        if k == 3:
            ft.sleep(0.037)

    s = Scheduler(clock)
    s.add_task("work", work)
    s.run(max_ticks=10, catch_sigint=False)
    t0 = clock.t0_ns
    for k, ns in starts.items():                         # every wake-up on the original grid
        assert 0 <= ns - (t0 + k * clock.tick_ns) < 20_000
    assert not {4, 5, 6} & set(starts) and 7 in starts  # 3 ends at ~67 ms


def test_overrun_warning_rate_limited(caplog):
    caplog.set_level(logging.WARNING, logger="hil_runtime.timing")
    long_ticks = {k for k in range(600) if k % 7 == 3}
    ran, s = _overrun_run("skip", long_ticks, 0.015, 5.0)
    recs = [r for r in caplog.records if r.name == "hil_runtime.timing"]
    assert s.stats.overruns == len([k for k in ran if k in long_ticks]) > 60
    assert 4 <= len(recs) <= 5                           # 5 s of (fake) time, <= 1 per second
    ticks = []
    for r in recs:
        msg = r.getMessage()
        m = re.search(r"overrun at tick (\d+).*missed (\d+) tick", msg)
        assert m, msg
        ticks.append(int(m.group(1)))
        assert int(m.group(1)) in long_ticks and int(m.group(2)) == 1
    assert all(b - a >= 99 for a, b in zip(ticks, ticks[1:]))   # >= 1 s of 10 ms ticks apart
    counts = [int(re.search(r"\((\d+) overrun\(s\)", r.getMessage()).group(1)) for r in recs]
    assert counts[0] == 1 and all(c >= 10 for c in counts[1:])  # suppressed ones are counted


def test_an_overrun_names_its_longest_task(caplog):
    """On the injected clock: tick 3's "slow" task takes 15 ms of a 10 ms tick, tick 6's "other" 12 ms. The
    warning names the longest tasks with their times; the summary counts which task was the longest per
    overrun tick and keeps the worst overrun's task times."""
    caplog.set_level(logging.WARNING, logger="hil_runtime.timing")
    ft, clock = fake_rt()
    s = Scheduler(clock)
    s.add_task("quick", lambda k, t: ft.sleep(0.001))
    s.add_task("slow", lambda k, t: ft.sleep(0.015 if k == 3 else 0.0))
    s.add_task("other", lambda k, t: ft.sleep(0.012 if k == 6 else 0.0))
    s.run(max_ticks=8, catch_sigint=False)
    d = s.stats.summary()
    assert d["overruns"] == 2
    assert d["overrun_longest_task"] == {"slow": 1, "other": 1}
    worst = d["worst_overrun"]
    assert worst["tick"] == 3 and worst["slack_us"] == pytest.approx(-6000.0, abs=50.0)
    assert list(worst["tasks_us"]) == ["slow", "quick", "other"]
    assert worst["tasks_us"]["slow"] == pytest.approx(15000.0, abs=50.0)
    msgs = [r.getMessage() for r in caplog.records if r.name == "hil_runtime.timing"]
    assert "longest tasks: slow 15.00 ms, quick 1.00 ms, other 0.00 ms" in msgs[0], msgs


def test_realtime_default_clock_runs_or_skips_every_index_once():
    """The default clock (time.monotonic_ns, time.sleep) on this host: every index of the schedule runs or is
    skipped exactly once, in order, under any load. No timing is asserted (the overrun cases above run on the
    injected clock; timing itself is `hil bench`)."""
    ran = []
    s = Scheduler(RealtimeClock(0.01))
    s.add_task("work", lambda k, t: ran.append(k))
    s.run(duration_s=0.1, catch_sigint=False)
    assert ran[0] == 0 and ran == sorted(set(ran))
    assert len(ran) + s.stats.skipped_ticks == 10 and s.stats.ticks == len(ran)


# --- stop, Ctrl-C -------------------------------------------------------------------------
def test_stop_from_task_finishes_the_tick():
    log = []
    s = Scheduler(LockstepClock())
    s.add_task("a", lambda k, t: (log.append((k, "a")), k == 7 and s.stop()))
    s.add_task("b", lambda k, t: log.append((k, "b")))
    s.run()
    assert log[-2:] == [(7, "a"), (7, "b")] and s.stats.ticks == 8 and s.last_tick == 7


def test_ctrl_c_finishes_tick_then_raises_with_consistent_stats():
    log = []
    before = signal.getsignal(signal.SIGINT)
    s = Scheduler(LockstepClock())
    s.add_task("control", lambda k, t: k == 3 and signal.raise_signal(signal.SIGINT))
    s.add_task("record", lambda k, t: log.append(k))
    with pytest.raises(KeyboardInterrupt):
        s.run(max_ticks=100)
    assert log == [0, 1, 2, 3]                           # the record task of tick 3 still ran
    assert s.stats.ticks == 4 and s.last_tick == 3
    assert s.stats.tasks["control"].count == s.stats.tasks["record"].count == 4
    assert signal.getsignal(signal.SIGINT) is before


def test_keyboard_interrupt_inside_task_propagates():
    s = Scheduler(LockstepClock())

    def boom(k, t):
        if k == 2:
            raise KeyboardInterrupt

    s.add_task("boom", boom)
    with pytest.raises(KeyboardInterrupt):
        s.run(catch_sigint=False)
    assert s.stats.ticks == 2 and s.last_tick == 1       # the interrupted tick is not counted


# --- statistics ---------------------------------------------------------------------------
def test_stats_math_on_known_inputs():
    st = SchedulerStats(window=1000)
    for v in range(1, 101):
        st.record_tick(v, slack_us=float(v), lateness_us=float(v))
        st.record_task("ctl", float(v))
    d = st.summary()
    assert d["slack_median_us"] == 50.5 and d["lateness_median_us"] == 50.5
    assert d["lateness_p99_us"] == pytest.approx(99.01)
    assert d["slack_p99_us"] == pytest.approx(1.99)       # worst side: 99 % of ticks had more
    assert d["slack_min_us"] == 1.0 and d["lateness_max_us"] == 100.0
    assert d["tasks"]["ctl"] == {"runs": 100, "median_us": 50.5,
                                 "p99_us": pytest.approx(99.01), "max_us": 100.0}
    assert d["overruns"] == 0
    # histogram bins [0,5) [5,10) [10,20) [20,50) [50,100) [100,200) ...
    assert d["jitter_hist"]["counts"][:6] == [4, 5, 10, 30, 50, 1]
    for s_us in (-5.0, -1.0, 3.0, -2.0, -2.0, -2.0):
        st.record_tick(0, slack_us=s_us)
    assert st.overruns == 5 and st.max_consecutive_overruns == 3 and st.consecutive_overruns == 3
    txt = st.format()
    assert "slack_us" in txt and "ctl" in txt and "overruns 5" in txt
    assert np.isnan(SchedulerStats().summary()["slack_median_us"])
    assert percentile([3.0, 1.0, 2.0], 50) == 2.0


def test_ring_buffer_keeps_last_window():
    r = RingBuffer(10)
    for v in range(25):
        r.push(float(v))
    assert len(r) == 10 and r.total == 25
    assert r.values().tolist() == [float(v) for v in range(15, 25)]
    st = SchedulerStats(window=10)
    for v in range(25):
        st.record_tick(v, slack_us=float(v))
    assert st.summary()["slack_median_us"] == 19.5 and st.slack_us.min == 0.0


@pytest.mark.slow
def test_bounded_memory_over_long_run():
    s = Scheduler(LockstepClock(), stats_window=64)
    for name in ("a", "b", "c"):
        s.add_task(name, lambda k, t: None)
    s.run(max_ticks=2000)
    tracemalloc.start()
    try:
        base = tracemalloc.take_snapshot()
        s.run(max_ticks=30_000)
        grown = sum(d.size_diff for d in tracemalloc.take_snapshot().compare_to(base, "filename"))
    finally:
        tracemalloc.stop()
    assert s.stats.ticks == 32_000
    assert all(len(t.ring) == 64 for t in s.stats.tasks.values())
    assert grown < 64 * 1024, grown                      # not ~32k samples x 3 tasks x 8 B


# --- real-time process settings -----------------------------------------------------------
def test_realtime_settings_are_reported_not_assumed():
    pol0 = os.sched_getscheduler(0)
    cpus0 = os.sched_getaffinity(0)
    rep = apply_realtime(priority=1, cpus=sorted(cpus0), disable_gc=True)
    try:
        if rep.fifo_priority is not None:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == rep.fifo_priority == 1
        else:
            assert os.sched_getscheduler(0) != os.SCHED_FIFO and rep.notes
        assert set(rep.cpus) == os.sched_getaffinity(0) == cpus0
        assert rep.gc_disabled and not gc.isenabled()
    finally:
        restore_realtime(rep)
    assert os.sched_getscheduler(0) == pol0 and gc.isenabled()
    bad = apply_realtime(priority=1000, cpus=[100_000])  # impossible requests: reported, no raise
    restore_realtime(bad)
    assert bad.fifo_priority is None and len(bad.notes) == 2
    assert bad.cpus == tuple(sorted(cpus0))


def test_host_noise_counts_the_gaps_of_a_busy_loop_and_the_share_of_steps_they_hit():
    """The busy-loop measure returns its gaps' rate and lengths (whatever this host does: consistent figures),
    and the hit share is the Poisson probability of at least one interruption in a step."""
    import math
    from hil_runtime.timing.host_noise import GAP_MIN_NS, HostNoise, measure
    noise = measure(0.05)
    assert noise.rate_per_s >= 0.0
    if noise.rate_per_s > 0:
        assert GAP_MIN_NS / 1e3 <= noise.median_us <= noise.p90_us <= noise.max_us
    h = HostNoise(rate_per_s=400.0, median_us=20.0, p90_us=40.0, max_us=90.0)
    assert h.hit_share(2500.0) == pytest.approx(1.0 - math.exp(-1.0))
    assert h.hit_share(0.0) == 0.0
    assert "400 interruptions/s of median 20 µs" in h.describe()
