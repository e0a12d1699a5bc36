"""``robot-ik teleop`` and ``robot-ik plot``."""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import time
from pathlib import Path
from typing import Any

from robot_ik.cli.output import json_text, ms, table
from robot_ik.cli.paths import check_outputs
from robot_ik.errors import InputError
from robot_ik.files import check_writable


def _cmd_plot(args: argparse.Namespace) -> int:
    from robot_ik.teleop.plot import plot_recording

    out = Path(args.out) if args.out else Path(args.recording).with_suffix(".png")
    check_writable(out, what="--out")
    path = plot_recording(args.recording, out)
    print(f"wrote {path}")
    return 0


WAITING_FIRST = 1.0  # [s] without any frame before saying so
WAITING_EVERY = 5.0  # [s] between repeats


def _status_printer(enabled: bool, source: Any, address: str) -> Any:
    """The loop's status callback: the live line (when ``enabled``) and, while no frame
    has arrived on a stream, a notice after a second and again every few seconds."""
    tty = sys.stderr.isatty()
    stats = getattr(source, "stats", None)
    started = time.monotonic()
    next_notice = [started + WAITING_FIRST]

    def show(line: str) -> None:
        now = time.monotonic()
        if stats is not None and getattr(stats, "accepted", 1) == 0 and now >= next_notice[0]:
            next_notice[0] = now + WAITING_EVERY
            sys.stderr.write(
                ("\r\n" if tty and enabled else "")
                + f"waiting for frames on {address} ({now - started:.0f} s, none yet; "
                "start a sender, e.g. robot-ik stream CLIP)\n"
            )
        if enabled:  # one line rewritten in place on a terminal; plain lines in a log
            sys.stderr.write("\r" + line if tty else line + "\n")
        sys.stderr.flush()

    return show


def _summary(
    report: Any, follower: Any, source: Any, stop: str, rate: float
) -> list[tuple[str, str]]:
    s = report.stats
    latency = (
        f"p50 {ms(s.latency_p50)}, p99 {ms(s.latency_p99)}, max {ms(s.latency_max)}"
        if math.isfinite(s.latency_p50)
        else "- (no frame arrived)"
    )
    rows = [
        ("stopped because", report.reason),
        ("on stop", stop),
        ("ticks", f"{s.ticks} in {s.duration:.2f} s ({s.rate:.1f} Hz)"),
        *([("rate fell short", short)] if (short := s.shortfall(rate)) else []),
        ("latency arrival->bus write", latency),
        ("loop jitter", f"p99 {ms(s.jitter_p99, 3)}, max {ms(s.jitter_max, 3)}"),
        ("overruns", str(s.overruns)),
        ("frames used", f"{s.frames_used} ({s.frames_refused} refused by the targeter)"),
        ("IK residual", f"mean {1e3 * s.residual_mean:.1f} mm, max {1e3 * s.residual_max:.1f} mm"),
        (
            "tracking error (goal vs present)",
            f"mean {s.tracking_error_mean:.4f} rad, max {s.tracking_error_max:.4f} rad",
        ),
        ("safety interventions", s.interventions_text()),
        ("bus errors", f"{s.bus_errors} (after retries)"),
    ]
    stats = getattr(source, "stats", None)
    if stats is not None and hasattr(stats, "dropped"):
        rows.append(("stream dropped", f"{stats.dropped} ({_drops(stats)})"))
        rows.append(("stream stale", str(getattr(stats, "stale", 0))))
    bus_stats = getattr(follower.bus, "stats", None)
    if bus_stats is not None:
        b = bus_stats
        rows.append(
            (
                "bus",
                f"{b.transactions} transactions, {b.retries} retries, {b.timeouts} timeouts, "
                f"{b.corrupt} corrupt replies, {b.reconnects} reconnects",
            )
        )
    return rows


_DROP_REASONS = ("malformed", "oversized", "replayed", "unauthenticated", "forged")


def _drops(stats: Any) -> str:
    parts = [f"{r} {getattr(stats, r)}" for r in _DROP_REASONS if getattr(stats, r, 0)]
    return ", ".join(parts) or "none"


def _cmd_teleop(args: argparse.Namespace) -> int:
    from robot_ik.cli.models import load_robot
    from robot_ik.teleop.session import open_follower

    check_outputs(args, "record", "plot")
    if args.plot and not args.record:
        raise InputError("--plot draws the recording; give --record FILE.npz too")
    robot = load_robot(args.robot)
    with contextlib.ExitStack() as stack:
        follower = stack.enter_context(
            open_follower(
                robot,
                bus=args.bus,
                calibration=args.calibration,
                wire_timed=args.wire_timed,
                faults=args.faults or "",
            )
        )
        source, targeter = _source_and_targeter(args, robot, stack)
        controller = _controller(args, robot, follower, source, targeter, stack)
        report, stop = _run_until_stopped(controller, follower)
        if not args.no_status and not args.json and sys.stderr.isatty():
            sys.stderr.write("\n")
        _write_recording(args, controller.recorder, robot.name)
        _print_result(args, report, follower, source, stop)
    return 1 if report.error is not None else 0


def _controller(
    args: argparse.Namespace,
    robot: Any,
    follower: Any,
    source: Any,
    targeter: Any,
    stack: contextlib.ExitStack[Any],
) -> Any:
    """The loop of ``teleop``, its safety filter, recorder and live view set up."""
    from robot_ik.cli.view import start_live_view
    from robot_ik.teleop.controller import TeleopConfig, TeleopController
    from robot_ik.teleop.safety import SafetyConfig
    from robot_ik.teleop.session import make_safety
    from robot_ik.teleop.telemetry import Recorder

    config = TeleopConfig(
        rate=args.rate,
        hold_after=args.hold_after,
        safe_after=args.safe_after,
        on_timeout=args.on_timeout,
        duration=args.duration,
        read_every=args.read_every,
    )
    safety = make_safety(
        follower,
        rate=args.rate,
        config=SafetyConfig(
            max_velocity=args.max_velocity, check_collisions=not args.no_collision_check
        ),
    )
    observer = start_live_view(args, robot, follower.joints.joint_names, targeter, stack)
    return TeleopController(
        robot,
        source,
        targeter,
        follower.joints,
        safety=safety,
        config=config,
        recorder=Recorder(follower.joints.joint_names),
        status=_status_printer(not args.no_status and not args.json, source, args.source),
        observer=observer,
    )


def _run_until_stopped(controller: Any, follower: Any) -> tuple[Any, str]:
    """Run the loop with Ctrl-C and SIGTERM asking it to stop safely; then torque off.
    Returns the report and what the stop did."""

    def on_signal(signum: int, _frame: object) -> None:
        controller.stop(f"{signal.Signals(signum).name} received")

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        report = controller.run()
        stop = _torque_off(follower)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return report, stop


def _write_recording(args: argparse.Namespace, recorder: Any, robot_name: str) -> None:
    """``--record`` (and ``--plot``) after the run."""
    if not args.record:
        return
    path = recorder.save(args.record, robot=robot_name)
    print(f"recording: {path}", file=sys.stderr)
    if args.plot:
        from robot_ik.teleop.plot import plot_recording

        print(f"plot: {plot_recording(path, args.plot)}", file=sys.stderr)


def _print_result(
    args: argparse.Namespace, report: Any, follower: Any, source: Any, stop: str
) -> None:
    """The closing summary: a table, or with ``--json`` one JSON object (with the
    stream's counters when the source is a stream)."""
    if not args.json:
        print(table(_summary(report, follower, source, stop, args.rate)))
        return
    doc: dict[str, Any] = {
        "reason": report.reason,
        "on_stop": stop,
        "target_rate": args.rate,
        "rate_shortfall": report.stats.shortfall(args.rate),
        **report.stats.as_dict(),
    }
    stats = getattr(source, "stats", None)
    if stats is not None and hasattr(stats, "dropped"):
        fields = ("datagrams", "accepted", "stale", "missed", "restarts", *_DROP_REASONS)
        doc["stream"] = {f: getattr(stats, f) for f in fields} | {"dropped": stats.dropped}
    print(json_text(doc, indent=2))


def _torque_off(follower: Any) -> str:
    """The safe stop's last act: torque off on every servo of the follower; says what it did."""
    from robot_ik.errors import RobotIKError

    ids = list(follower.servo_map.ids)
    try:
        follower.bus.set_torque(ids, False)
    except RobotIKError as exc:
        print(f"robot-ik: warning: torque off failed: {exc}", file=sys.stderr)
        return f"torque off FAILED ({exc})"
    return f"torque off on servos {_id_ranges(ids)}"


def _id_ranges(ids: list[int]) -> str:
    """``[1, 2, 3, 5]`` -> ``"1-3, 5"``."""
    runs: list[list[int]] = []
    for i in sorted(ids):
        if runs and runs[-1][1] + 1 == i:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def _source_and_targeter(
    args: argparse.Namespace, robot: Any, stack: contextlib.ExitStack[Any]
) -> tuple[Any, Any]:
    """The frame source of ``--source`` (a leader arm or a UDP stream) and its targeter."""
    spec: str = args.source
    if spec.startswith("leader:"):
        return _leader_source(args, robot, stack)
    if not spec.startswith("udp://"):
        raise InputError(
            f"unknown --source {spec!r}; give udp://HOST:PORT or leader:PORT (leader:sim)"
        )
    from robot_ik.retarget.mapping import bundled_mapping, load_mapping

    mapping = load_mapping(args.map) if args.map else bundled_mapping(robot.name)
    calibration = None
    if args.calibrate_from:
        from robot_ik.mocap import read_bvh
        from robot_ik.retarget.calibrate import calibrate
        from robot_ik.retarget.human import HumanMotion

        human = HumanMotion.from_motion(read_bvh(args.calibrate_from))
        calibration = calibrate(robot, mapping, human)
    receiver = _receiver(args, stack)
    return receiver, _stream_targeter(args, robot, mapping, calibration)


def _leader_source(
    args: argparse.Namespace, robot: Any, stack: contextlib.ExitStack[Any]
) -> tuple[Any, Any]:
    """``--source leader:PORT``: the leader arm's bus (torque off) and the mapping of its
    joints (the same model) or of its tool pose (another model) onto the follower."""
    from robot_ik.cli.models import load_robot
    from robot_ik.teleop.leader import JointMirror, LeaderSource, PoseFollower
    from robot_ik.teleop.session import open_follower

    leader_robot = load_robot(args.leader_robot) if args.leader_robot else robot
    leader = stack.enter_context(
        open_follower(
            leader_robot,
            bus=args.source.partition(":")[2],
            calibration=args.leader_calibration,
            torque=False,
        )
    )
    source = LeaderSource(leader.joints.read)
    if leader_robot.name == robot.name:
        return source, JointMirror(robot)
    return source, PoseFollower(leader_robot, robot)


def _receiver(args: argparse.Namespace, stack: contextlib.ExitStack[Any]) -> Any:
    """The UDP receiver of ``--source udp://...`` with its key, open for the run."""
    from robot_ik.stream import UdpReceiver, load_key
    from robot_ik.stream.errors import StreamSecurityError

    key = None
    if args.key_file or args.key_env:
        key = load_key(args.key_file, env=args.key_env or "ROBOT_IK_STREAM_KEY")
    try:
        return stack.enter_context(
            UdpReceiver(args.source, codec=args.codec, key=key, allow_remote=args.allow_remote)
        )
    except StreamSecurityError:  # the same refusal, in the flags of this command
        needs = (("--allow-remote", args.allow_remote), ("--key-file or --key-env", key))
        missing = [flag for flag, ok in needs if not ok]
        raise InputError(
            f"refusing to listen on non-loopback address {args.source!r} without "
            f"{' and '.join(missing)}: remote listeners need an explicit opt-in and HMAC "
            "authentication (give --source udp://127.0.0.1:PORT for local streams)"
        ) from None


def _stream_targeter(args: argparse.Namespace, robot: Any, mapping: Any, calibration: Any) -> Any:
    """The targeter of a stream: the whole-skeleton retargeter, or with ``--sparse`` the
    sparse tracking of what the stream carries (the whole skeleton, or the tracked
    points alone: a VR headset and two controllers)."""
    from robot_ik.ik.style import load_prior
    from robot_ik.retarget.sparse import sparse_frames
    from robot_ik.teleop.stream_targeter import StreamTargeter
    from robot_ik.teleop.tracked_points import SparseTargeter, TrackedPointsTargeter

    if args.prior is not None and args.sparse is None:
        raise InputError("--prior needs --sparse POINTS (e.g. --sparse head,hands)")
    if args.sparse is None:
        return StreamTargeter(robot, mapping, calibration=calibration, balance=args.balance)
    sparse = sparse_frames(mapping, args.sparse)
    prior = None if args.prior is None else load_prior(args.prior)

    def points() -> TrackedPointsTargeter:
        if args.balance is not None:
            raise InputError(
                "--balance needs the whole skeleton; this stream carries only some points"
            )
        reference = None
        if args.calibrate_from:
            from robot_ik.stream import open_clip

            reference = open_clip(args.calibrate_from)[0]
        return TrackedPointsTargeter(robot, mapping, sparse, prior=prior, reference=reference)

    def skeleton() -> StreamTargeter:
        return StreamTargeter(robot, mapping, calibration=calibration, sparse=sparse, prior=prior)

    return SparseTargeter(skeleton, points, mapping)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``teleop`` and ``plot``."""
    from robot_ik.cli.style import add_sparse_arguments
    from robot_ik.cli.view import add_view_flag

    p = sub.add_parser(
        "teleop",
        help="live teleoperation: mocap stream or leader arm -> retarget -> safety -> servo bus",
        description="Drive a robot's servos live from a mocap stream (UDP) or a leader arm: "
        "each tick takes the newest frame, retargets it, passes the safety filter and writes "
        "one sync write. '--bus sim' starts its own simulated bus (an emulator process on a "
        "pty); give a serial port for real servos. Ctrl-C or SIGTERM stops safely (hold, "
        "then torque off) and prints the summary.",
    )
    _add_robot_arguments(p)
    _add_loop_arguments(p)
    _add_stream_arguments(p)
    add_sparse_arguments(p)
    p.add_argument(
        "--balance",
        choices=("com",),
        default=None,
        help="keep the humanoid's centre of mass over its feet in contact (zmp is offline only)",
    )
    add_view_flag(p, "the loop: human frame, commanded and present pose, state, latency")
    p.set_defaults(func=_cmd_teleop)

    p = sub.add_parser(
        "plot",
        help="plot a teleop recording or a trajectory to PNG",
        description="Plot a trajectory (robot-ik retarget --out) or a teleop recording "
        "(teleop --record) to a PNG: joint values over time grouped by limb, the IK residual, "
        "and for a recording the present positions, phases, safety interventions and latency.",
    )
    p.add_argument("recording", help="recording or trajectory .npz")
    p.add_argument("--out", help="PNG path (default: next to the input)")
    p.set_defaults(func=_cmd_plot)


def _add_robot_arguments(p: argparse.ArgumentParser) -> None:
    """The follower, its bus and calibration, the source and the outputs."""
    p.add_argument("--robot", required=True, help="follower model (bundled name or MJCF path)")
    p.add_argument(
        "--bus",
        default="sim",
        help="serial port of the follower, or 'sim' (starts its own simulated bus)",
    )
    p.add_argument(
        "--source",
        default="udp://127.0.0.1:9870",
        help="udp://HOST:PORT (mocap stream) or leader:PORT / leader:sim (a leader arm)",
    )
    p.add_argument("--leader-robot", help="leader model when it differs from the follower")
    p.add_argument("--leader-calibration", help="leader calibration file")
    p.add_argument("--map", help="retarget mapping TOML (default: the robot's bundled one)")
    p.add_argument("--calibrate-from", help="BVH clip whose reference pose calibrates the stream")
    p.add_argument("--calibration", help="follower calibration file (TOML or LeRobot .json)")
    p.add_argument("--record", help="write the recording (.npz) here")
    p.add_argument("--plot", help="with --record: also plot it to this PNG")
    p.add_argument("--wire-timed", action="store_true", help="sim bus: pace replies at the baud")
    p.add_argument("--faults", help="sim bus: fault plan, e.g. drop:every=5")
    p.add_argument("--no-status", action="store_true", help="no live status line")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")


def _add_loop_arguments(p: argparse.ArgumentParser) -> None:
    """Rate, watchdog and safety limits of the loop."""
    p.add_argument("--rate", type=float, default=200.0, help="control rate [Hz]")
    p.add_argument("--duration", type=float, help="stop after this long [s] (default: no limit)")
    p.add_argument("--hold-after", type=float, default=0.1, help="hold after [s] without frames")
    p.add_argument("--safe-after", type=float, default=1.0, help="safe action after [s]")
    p.add_argument(
        "--on-timeout",
        choices=("safe_pose", "torque_off"),
        default="safe_pose",
        help="what to do when the stream is lost",
    )
    p.add_argument("--read-every", type=int, default=1, help="read positions every N ticks")
    p.add_argument("--max-velocity", type=float, default=3.0, help="joint speed limit [rad/s]")
    p.add_argument("--no-collision-check", action="store_true", help="skip self-collision check")


def _add_stream_arguments(p: argparse.ArgumentParser) -> None:
    """The stream's wire format and its authentication."""
    p.add_argument(
        "--codec",
        choices=("auto", "json", "binary"),
        default="auto",
        help="stream wire format (auto: by the first byte of each datagram)",
    )
    p.add_argument("--key-file", help="HMAC key file: every packet must carry a valid tag")
    p.add_argument("--key-env", help="environment variable holding the HMAC key")
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="listen on a non-loopback address (needs a key)",
    )
