"""The learned reply timeout (ReplyTimer, RFC 6298 style) on its own and on a bus."""

from __future__ import annotations

import logging
import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_ik.drivers.feetech import FeetechBus
from robot_ik.drivers.retry import ReplyTimer
from robot_ik.drivers.sim.emulator import EmulatorConfig, SimBus
from robot_ik.errors import InputError

SERVOS = ((1, "STS3215", 1000.0), (2, "STS3215", 2000.0))


@settings(max_examples=80, deadline=None)
@given(
    samples=st.lists(
        st.one_of(
            st.floats(min_value=0, max_value=1.0),
            st.just(float("nan")),
            st.floats(min_value=-1.0, max_value=0),
        ),
        max_size=60,
    ),
    timeouts=st.lists(st.integers(min_value=0, max_value=59), max_size=10),
)
def test_margin_stays_within_floor_and_ceiling(samples: list[float], timeouts: list[int]) -> None:
    t = ReplyTimer()
    for k, r in enumerate(samples):
        t.observe(r)
        if k in timeouts:
            t.timed_out()
        assert t.floor <= t.margin <= t.ceiling


def test_a_broken_sample_is_ignored() -> None:
    t = ReplyTimer()
    for bad in (float("nan"), float("inf"), float("-inf")):
        t.observe(bad)
    assert t.samples == 0 and t.smoothed is None and t.margin == t.initial


def test_margin_follows_steady_replies_and_their_jitter() -> None:
    t = ReplyTimer()
    for _ in range(200):
        t.observe(0.0001)  # every reply 0.1 ms late, no jitter
    assert t.margin == t.floor  # 0.1 ms + 4 x 0 -> the 1 ms floor
    for k in range(400):
        t.observe(0.004 + (0.002 if k % 2 else -0.002))  # 4 ms +- 2 ms (slow USB adapter)
    assert t.smoothed == pytest.approx(0.004, abs=5e-4)
    assert t.deviation == pytest.approx(0.002, abs=5e-4)
    assert t.margin == pytest.approx(0.004 + 4 * 0.002, abs=2e-3)


def test_timeouts_back_off_and_a_sample_ends_the_back_off() -> None:
    t = ReplyTimer()
    for _ in range(50):
        t.observe(0.0)
    assert t.margin == t.floor
    t.timed_out()
    assert t.margin == t.backoff * t.floor  # 4 x the 1 ms floor
    t.timed_out()
    assert t.margin == t.backoff**2 * t.floor
    for _ in range(10):
        t.timed_out()
    assert t.margin == t.ceiling
    t.observe(0.0)
    assert t.margin == t.floor
    t.timed_out()
    t.settle(0.002)  # expected timeouts (a scan) do not leave the timer backed off
    assert t.margin == t.floor


def test_bad_settings_are_refused() -> None:
    with pytest.raises(InputError, match="floor <= initial <= ceiling"):
        ReplyTimer(0.0001)
    with pytest.raises(InputError, match="'auto', a number of seconds or None"):
        FeetechBus("/dev/null", timeout_margin="fast")


def test_warm_up_keeps_the_margin_conservative_until_it_has_samples() -> None:
    """Regression: a fresh timer started at 2 ms, so a host pause of 18-33 ms on the
    first write after start-up made a healthy bus raise BusTimeout after 3 tries. The
    margin now stays at its conservative start until ``warmup`` samples have come."""
    t = ReplyTimer()
    assert t.margin == t.initial >= 0.034  # survives what the SDKs' fixed timeout survives
    for k in range(t.warmup - 1):
        t.observe(0.0001)
        assert t.margin == t.initial, f"after {k + 1} samples"
    t.observe(0.0001)
    assert t.margin == t.floor  # then the estimate alone


def test_bus_learns_a_slow_adapter() -> None:
    """Every reply 15 ms late (as through a USB adapter with a long latency timer):
    the conservative start lets the first replies through, and the margin learned from
    them stays above the lateness, so the bus never times out."""
    with SimBus(EmulatorConfig("feetech", SERVOS, faults="delay:ms=15:every=1")) as sim:
        with FeetechBus(sim.path) as bus:
            assert bus.margin == pytest.approx(bus.reply_timer.initial)
            for _ in range(12):
                assert bus.read("Present_Position", [1, 2]) == {1: 1000, 2: 2000}
            assert bus.margin is not None and bus.margin > 0.015
            assert bus.reply_timer.smoothed is not None and bus.reply_timer.smoothed > 0.012
            assert bus.stats.timeouts <= 1  # one pause of the loaded host, at most


def test_bus_learns_from_every_first_try_reply() -> None:
    """Each reply that came on the first try is a sample; the margin is the estimate
    from them; a lost reply is retried and not sampled (Karn's rule). Nothing here
    depends on how loaded the machine is."""
    with SimBus(EmulatorConfig("feetech", SERVOS)) as sim, FeetechBus(sim.path) as bus:
        for _ in range(100):
            bus.read("Present_Position", [1, 2])
        timer = bus.reply_timer
        # one sample per read, except reads whose first try failed (a loaded host)
        assert 100 - bus.stats.retries <= timer.samples <= 100
        assert timer.samples > 50
        assert timer.smoothed is not None and timer.smoothed >= 0
        estimate = min(timer.ceiling, max(timer.floor, timer.smoothed + 4 * timer.deviation))
        if bus.stats.timeouts == 0:
            assert bus.margin == pytest.approx(estimate)
        samples = timer.samples
        sim.set_faults("drop:count=1")
        assert bus.read("Present_Position", [1, 2]) == {1: 1000, 2: 2000}
        assert bus.stats.timeouts >= 1 and bus.stats.retries >= 1
        assert timer.samples == samples  # the retried read gave no sample


def test_a_slow_usb_latency_timer_is_named_and_allowed_for(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """An FTDI adapter holds short replies up to its latency timer (16 ms by default):
    the bus says so, with the fix, and starts with a margin that allows for it."""
    import robot_ik.drivers.usb_latency as usb_latency

    monkeypatch.setattr(usb_latency, "USB_SERIAL_SYSFS", tmp_path)
    with SimBus(EmulatorConfig("feetech", SERVOS)) as sim:
        node = tmp_path / os.path.basename(os.path.realpath(sim.path))
        node.mkdir()
        (node / "latency_timer").write_text("16\n")
        assert usb_latency.usb_latency_timer(sim.path) == 16
        with caplog.at_level(logging.WARNING, logger="robot_ik.drivers.bus"):
            with FeetechBus(sim.path) as bus:
                assert bus.margin is not None and bus.margin >= 0.034
                assert bus.reply_timer.floor >= 0.017
                assert bus.read("Present_Position", [1, 2]) == {1: 1000, 2: 2000}
        assert "latency timer is 16 ms" in caplog.text
        assert str(node / "latency_timer") in caplog.text
        caplog.clear()
        (node / "latency_timer").write_text("1\n")  # already fast: nothing to say
        with caplog.at_level(logging.WARNING, logger="robot_ik.drivers.bus"):
            with FeetechBus(sim.path) as bus:
                assert bus.margin == pytest.approx(bus.reply_timer.initial)
        assert "latency timer" not in caplog.text
        (node / "latency_timer").write_text("garbage")
        assert usb_latency.usb_latency_timer(sim.path) is None
    assert usb_latency.usb_latency_timer("/dev/does-not-exist") is None
