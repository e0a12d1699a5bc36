"""UDP loopback: sender -> receiver, newest-frame semantics, drop counters, auth, loss, shutdown.

Everything waits on the receiver's condition (``wait_for``) with generous timeouts;
no test sleeps or measures time.
"""

from __future__ import annotations

import itertools
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import pytest

from robot_ik.errors import InputError, RobotIKError
from robot_ik.stream import (
    DropReason,
    ReceiverStats,
    StreamError,
    StreamFrame,
    StreamKeyError,
    StreamSecurityError,
    UdpAddress,
    UdpReceiver,
    auth,
    encode,
    stream_frames,
)
from robot_ik.stream.sender import session_seq

KEY = b"0123456789abcdef-test-key"
OTHER_KEY = b"fedcba9876543210-other-key"
TIMEOUT = 20.0


def frame(seq: int, t: float | None = None, **points: tuple[float, float, float]) -> StreamFrame:
    return StreamFrame.from_points(
        points or {"hand": (0.1 * seq, 0.0, 1.0)}, seq=seq, timestamp=float(seq if t is None else t)
    )


@contextmanager
def receiver(**kw: Any) -> Iterator[UdpReceiver]:
    rx = UdpReceiver("udp://127.0.0.1:0", **kw)
    try:
        yield rx
    finally:
        rx.close()
        assert not rx.running, "receiver thread was not joined"


@contextmanager
def sender_thread(target: Callable[[], object]) -> Iterator[dict[str, Any]]:
    """Run ``target`` in a thread; its result (or exception) lands in the yielded dict."""
    out: dict[str, Any] = {}

    def run() -> None:
        try:
            out["result"] = target()
        except BaseException as exc:  # surfaced in the test below
            out["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    try:
        yield out
    finally:
        t.join(TIMEOUT)
        assert not t.is_alive(), "sender thread did not finish"
        if "error" in out:
            raise out["error"]


@pytest.fixture()
def raw() -> Iterator[Callable[[UdpReceiver, bytes], None]]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def send(rx: UdpReceiver, data: bytes) -> None:
        sock.sendto(data, UdpAddress.parse(rx.address).sockaddr)

    try:
        yield send
    finally:
        sock.close()


def handled(n: int) -> Callable[[ReceiverStats], bool]:
    return lambda s: s.datagrams >= n


# ------------------------------------------------------------------ delivery
@pytest.mark.parametrize("codec", ["json", "binary"])
def test_frames_arrive_in_order_and_the_newest_is_kept(codec: str) -> None:
    got: list[StreamFrame] = []
    src = [frame(k, hand=(0.01 * k, 0.2, 0.3)) for k in range(40)]
    with receiver(codec=codec, on_frame=got.append) as rx:
        assert rx.latest() is None
        with sender_thread(lambda: stream_frames(src, rx.address, rate=400, codec=codec)) as out:
            assert rx.wait_for(lambda s: s.accepted >= 40, TIMEOUT), rx.stats
        stats = out["result"]
        assert stats.sent == 40 and stats.skipped == 0 and not stats.stopped
        seqs = [f.seq for f in got]
        assert seqs == list(range(stats.first_seq, stats.first_seq + 40))
        # restamped on the sender's clock, content untouched
        assert all(a.timestamp < b.timestamp for a, b in itertools.pairwise(got))
        assert [f.position("hand")[0] for f in got] == pytest.approx([0.01 * k for k in range(40)])
        newest = rx.latest()
        assert newest is not None and newest.seq == stats.last_seq
        assert newest.received_at is not None and newest.received_at == rx.stats.last_arrival
        assert rx.stats.dropped == 0


def test_unread_frames_are_counted_stale_and_latest_does_not_block(
    raw: Callable[[UdpReceiver, bytes], None],
) -> None:
    with receiver() as rx:
        for k in range(5):
            raw(rx, encode(frame(k)))
        assert rx.wait_for(handled(5), TIMEOUT)
        assert rx.new_frame.is_set()
        f = rx.latest()
        assert f is not None and f.seq == 4
        assert not rx.new_frame.is_set()
        assert rx.stats.stale == 4  # frames 0..3 were superseded unread
        assert rx.latest() is f  # reading twice gives the same newest frame
        raw(rx, encode(frame(5)))
        assert rx.wait_for(handled(6), TIMEOUT)
        assert rx.stats.stale == 4  # frame 4 had been read before 5 replaced it
        assert rx.latest().seq == 5  # type: ignore[union-attr]


def test_auto_codec_takes_both_formats(raw: Callable[[UdpReceiver, bytes], None]) -> None:
    with receiver(codec="auto") as rx:
        raw(rx, encode(frame(1), codec="json"))
        raw(rx, encode(frame(2), codec="binary"))
        assert rx.wait_for(handled(2), TIMEOUT)
        assert rx.stats.accepted == 2


def test_garbage_is_counted_as_malformed(raw: Callable[[UdpReceiver, bytes], None]) -> None:
    with receiver() as rx:
        raw(rx, encode(frame(1)))
        for data in (b"", b"\x00\xffgarbage", b"{not json", b"RIKF" + bytes(30), b'{"seq": 2}'):
            raw(rx, data)
        assert rx.wait_for(handled(6), TIMEOUT)
        assert (rx.stats.malformed, rx.stats.accepted) == (5, 1)
        assert rx.latest().seq == 1  # type: ignore[union-attr]


def test_a_fixed_codec_drops_the_other_format(raw: Callable[[UdpReceiver, bytes], None]) -> None:
    with receiver(codec="json") as rx:
        raw(rx, encode(frame(1), codec="binary"))
        assert rx.wait_for(handled(1), TIMEOUT)
        assert rx.stats.malformed == 1 and rx.latest() is None


# ------------------------------------------------------------- bad datagrams
def test_every_bad_datagram_is_dropped_and_counted_by_reason(
    raw: Callable[[UdpReceiver, bytes], None],
) -> None:
    good = encode(frame(10), codec="binary", key=KEY)
    with receiver(key=KEY, max_size=2000, max_age=0.5) as rx:
        assert rx.authenticated
        raw(rx, good)
        assert rx.wait_for(handled(1), TIMEOUT)
        first = rx.latest()
        assert first is not None and first.seq == 10
        # with a key, content is authenticated before it is parsed: untagged garbage
        # counts as unauthenticated; malformed means a bad header or a signed bad body
        signed_garbage = b"{not json" + b"\n" + auth.tag(KEY, b"{not json").hex().encode()
        bad = [
            (b"\x00\xffgarbage", DropReason.UNAUTHENTICATED),
            (b"RIKF\x09" + bytes(40), DropReason.MALFORMED),
            (signed_garbage, DropReason.MALFORMED),
            (b"x" * 2001, DropReason.OVERSIZED),
            (good, DropReason.REPLAYED),  # the same datagram again
            (encode(frame(5), codec="json", key=KEY), DropReason.REPLAYED),  # older seq
            (encode(frame(11, t=9.0), key=KEY), DropReason.REPLAYED),  # newer seq, old time
            (encode(frame(12), codec="binary", key=OTHER_KEY), DropReason.FORGED),
            (encode(frame(13), codec="json", key=OTHER_KEY), DropReason.FORGED),
            (encode(frame(14), codec="binary"), DropReason.UNAUTHENTICATED),
            (encode(frame(15), codec="json"), DropReason.UNAUTHENTICATED),
        ]
        for data, _ in bad:
            raw(rx, data)
        assert rx.wait_for(handled(1 + len(bad)), TIMEOUT), rx.stats
        s = rx.stats
        for reason in DropReason:
            assert s.count(reason) == sum(r is reason for _, r in bad), reason
        assert (s.accepted, s.dropped, s.last_seq, s.missed) == (1, len(bad), 10, 0)
        assert rx.latest() is first  # nothing bad replaced the good frame
        assert rx.running
        # a newer authenticated frame (timestamp within max_age of the newest) is taken
        raw(rx, encode(frame(20, t=9.6), codec="json", key=KEY))
        assert rx.wait_for(lambda st: st.accepted == 2, TIMEOUT)
        assert rx.latest().seq == 20  # type: ignore[union-attr]
        assert rx.stats.missed == 9  # 11..19 never accepted


def test_without_a_key_tags_are_ignored_and_forged_high_seqs_cannot_block_later_frames(
    raw: Callable[[UdpReceiver, bytes], None],
) -> None:
    # with a key, an unauthenticated frame with a huge seq must not poison the replay check
    with receiver(key=KEY) as rx:
        raw(rx, encode(frame(2**64 - 1), codec="binary"))
        raw(rx, encode(frame(1), codec="binary", key=KEY))
        assert rx.wait_for(handled(2), TIMEOUT)
        assert (rx.stats.unauthenticated, rx.stats.accepted, rx.stats.last_seq) == (1, 1, 1)
    with receiver() as rx:
        raw(rx, encode(frame(1), codec="binary", key=OTHER_KEY))
        assert rx.wait_for(handled(1), TIMEOUT)
        assert rx.stats.accepted == 1


def test_reset_forgets_the_replay_state(raw: Callable[[UdpReceiver, bytes], None]) -> None:
    with receiver() as rx:
        raw(rx, encode(frame(100)))
        assert rx.wait_for(handled(1), TIMEOUT)
        rx.reset()
        assert rx.latest() is None and rx.stats.last_seq is None
        raw(rx, encode(frame(1)))  # a new session starting over
        assert rx.wait_for(handled(2), TIMEOUT)
        assert rx.stats.replayed == 0 and rx.latest().seq == 1  # type: ignore[union-attr]


def test_a_new_sender_session_is_a_restart_not_a_billion_missed_frames(
    raw: Callable[[UdpReceiver, bytes], None],
) -> None:
    """Regression: a sender's session starts its sequence numbers from the wall clock
    [us], so the first frame of a new session after one with small numbers showed up as
    about 1.8e15 missed frames in the teleop summary."""
    with receiver() as rx:
        raw(rx, encode(frame(1)))
        raw(rx, encode(frame(session_seq(), t=2.0)))  # a sender started a session just now
        assert rx.wait_for(handled(2), TIMEOUT)
        assert (rx.stats.accepted, rx.stats.missed, rx.stats.restarts) == (2, 0, 1)
        last = rx.stats.last_seq
        assert last is not None
        raw(rx, encode(frame(last + 6, t=3.0)))  # five frames of the session lost on the way
        assert rx.wait_for(handled(3), TIMEOUT)
        assert (rx.stats.missed, rx.stats.restarts) == (5, 1)


def test_a_failing_on_frame_callback_does_not_stop_the_receiver(
    raw: Callable[[UdpReceiver, bytes], None],
) -> None:
    def boom(f: StreamFrame) -> None:
        raise RuntimeError("callback bug")

    with receiver(on_frame=boom) as rx:
        raw(rx, encode(frame(1)))
        raw(rx, encode(frame(2)))
        assert rx.wait_for(handled(2), TIMEOUT)
        assert rx.running and rx.stats.accepted == 2


# -------------------------------------------------------------- loss, pacing
def test_ten_percent_loss_leaves_gaps_exactly_where_frames_were_dropped() -> None:
    got: list[int] = []
    src = [frame(k) for k in range(100)]
    with receiver(codec="binary", on_frame=lambda f: got.append(f.seq)) as rx:
        with sender_thread(
            lambda: stream_frames(
                src, rx.address, rate=1000, codec="binary", drop=lambda k: k % 10 == 3
            )
        ) as out:
            assert rx.wait_for(lambda s: s.accepted >= 90, TIMEOUT), rx.stats
        stats = out["result"]
        assert (stats.produced, stats.sent, stats.skipped) == (100, 90, 10)
        offsets = [s - stats.first_seq for s in got]
        assert offsets == [k for k in range(100) if k % 10 != 3]
        assert (rx.stats.missed, rx.stats.dropped) == (10, 0)


def test_looping_sender_stops_on_its_event() -> None:
    stop = threading.Event()
    with receiver() as rx:
        with sender_thread(
            lambda: stream_frames([frame(0), frame(1)], rx.address, rate=500, loop=True, stop=stop)
        ) as out:
            try:
                assert rx.wait_for(lambda s: s.accepted >= 7, TIMEOUT), rx.stats
            finally:
                stop.set()
        stats = out["result"]
        assert stats.stopped and stats.sent >= 7
        assert rx.stats.replayed == 0  # restamped loops stay newer


class FakeClock:
    """A monotonic clock whose sleeps overshoot: ``overshoot(k)`` extra seconds on the k-th."""

    def __init__(self, overshoot: Callable[[int], float]) -> None:
        self.t = 100.0
        self.sleeps = 0
        self.overshoot = overshoot

    def __call__(self) -> float:
        return self.t

    def sleep(self, delay: float) -> None:
        self.t += delay + self.overshoot(self.sleeps)
        self.sleeps += 1


def test_pacing_follows_absolute_deadlines_without_drift() -> None:
    period = 1 / 50
    clock = FakeClock(lambda k: 0.4 * period)  # every wake-up is 40 % of a period late
    sent_at: list[float] = []
    stream_frames(
        [frame(k) for k in range(30)],
        "udp://127.0.0.1:9",
        rate=50,
        on_send=lambda f: sent_at.append(clock()),
        clock=clock,
        sleep=clock.sleep,
    )
    lag = [t - (100.0 + k * period) for k, t in enumerate(sent_at)]
    # a sleep-one-period-per-frame sender would lag 0.4 * period more on every frame
    assert max(lag) <= 0.4 * period + 1e-9
    assert min(lag) >= 0.0


def test_late_frames_are_counted_and_sent_at_once() -> None:
    period = 1 / 100
    clock = FakeClock(lambda k: 3.5 * period if k == 2 else 0.0)  # one long stall
    stats = stream_frames(
        [frame(k) for k in range(10)],
        "udp://127.0.0.1:9",
        rate=100,
        clock=clock,
        sleep=clock.sleep,
    )
    # the stalled frame and the two whose deadlines passed during the stall are > 1 period late
    assert (stats.sent, stats.late) == (10, 3)
    assert stats.duration == pytest.approx(9 * period)  # back on schedule afterwards


def test_sender_without_restamp_sends_frames_as_they_are() -> None:
    got: list[StreamFrame] = []
    src = [frame(7, t=1.0), frame(9, t=2.0)]
    with receiver(on_frame=got.append) as rx:
        stats = stream_frames(src, rx.address, rate=None, restamp=False, max_frames=5)
        assert rx.wait_for(handled(2), TIMEOUT)
    assert stats.sent == 2
    assert [(f.seq, f.timestamp) for f in got] == [(7, 1.0), (9, 2.0)]


def test_signed_stream_is_accepted_by_a_keyed_receiver() -> None:
    with receiver(key=KEY) as rx:
        stats = stream_frames([frame(k) for k in range(5)], rx.address, rate=None, key=KEY)
        assert rx.wait_for(handled(5), TIMEOUT)
        assert rx.stats.accepted == stats.sent == 5


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"rate": 0}, "rate must be a positive number of frames per second; got 0"),
        ({"rate": float("nan")}, "rate must be a positive number"),
        ({"to": "udp://127.0.0.1:0"}, "cannot send to port 0"),
        ({"loop": True, "frames": []}, "cannot loop over an empty frame source"),
        ({"key": b"short"}, "5 bytes; it must be at least 16"),
    ],
)
def test_sender_refuses_bad_arguments(kw: dict[str, Any], match: str) -> None:
    args: dict[str, Any] = {"frames": [frame(0)], "to": "udp://127.0.0.1:9", **kw}
    with pytest.raises(InputError if "key" not in kw else StreamKeyError, match=match):
        stream_frames(args.pop("frames"), args.pop("to"), **args)


# ---------------------------------------------------------- lifecycle, security
def test_receiver_stops_cleanly_on_failure_and_frees_its_port() -> None:
    with pytest.raises(RuntimeError, match="test failure"):
        with UdpReceiver("udp://127.0.0.1:0") as rx:
            address = rx.address
            raise RuntimeError("test failure")
    assert not rx.running
    rx.close()  # idempotent
    with UdpReceiver(address) as again:  # the port was released
        assert again.address == address


def test_port_in_use_is_a_clear_error() -> None:
    with receiver() as rx:
        with pytest.raises(StreamError, match=f"cannot listen on {rx.address}"):
            UdpReceiver(rx.address)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({}, "without allow_remote=True and a key"),
        ({"allow_remote": True}, "without a key:"),
        ({"key": KEY}, "without allow_remote=True:"),
    ],
)
def test_non_loopback_listener_needs_allow_remote_and_a_key(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(StreamSecurityError, match=match):
        UdpReceiver("udp://0.0.0.0:0", **kw)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"max_size": 0}, "max_size 0 is not in 1..65507 bytes"),
        ({"max_age": -1.0}, r"max_age must be >= 0 \[s\]; got -1.0"),
        ({"codec": "xml"}, "unknown codec 'xml'; codecs: auto, binary, json"),
        ({"key": b"short"}, "it must be at least 16"),
    ],
)
def test_receiver_refuses_bad_arguments(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(RobotIKError, match=match):
        UdpReceiver("udp://127.0.0.1:0", **kw)
