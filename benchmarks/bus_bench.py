"""Control-loop rate of a 6-servo arm on the wire-timed emulator, beside the wire limit.

One loop = sync write of 6 goals + sync read of 6 present positions, at
1 Mbaud with return delay 0 (DynamixelBus with Fast Sync Read; FeetechBus). The
loop is measured as the teleoperation loop's call, ``JointBus.write_read(q)``
(radians, checked against the calibration of so101 / koch; one compiled call,
:mod:`robot_ik.drivers.tick_kernel`: the headline figures), as the same in ticks
(``bus.tick(plan, goals)``, int64 arrays), as the dict-of-ticks call
``sync_write_read_positions`` (the compiled tick too, dicts converted around it)
and as two calls, ``sync_write_positions`` then ``sync_read_positions`` (Python).
The emulator runs in its own process and paces every reply at 10 bits a byte.
Reported per protocol:

* loop rate [Hz], p50 / p99 loop time [ms], and the ratio to the wire limit
  (the bytes of one loop x 10 / baud);
* CPU use of the client process during the loop (its own user + system time
  from ``getrusage(RUSAGE_SELF)``, over wall time, and per loop, and its context
  switches per loop), for this bus, the plain SDKs and rustypot alike; the
  emulator is another process, not counted: its own CPU per loop (from
  ``/proc/PID/stat``) is reported beside it;
* where this bus's CPU goes, per loop: the I/O floor (the same system calls with
  the same packets, made by a bare Python loop on the port: one ``write`` of both
  packets, or two, then ``select`` and ``read``; its waits and wake-ups
  included), with a 5 ms ``select`` timeout and with the timeout at the bus's
  own deadline (wire time + learned margin); the compiled kernel alone in a bare
  loop; for the teleoperation call, the Python around the kernel (the rest); for
  the Python calls, the packet code (the templates' packing, checks and parsing,
  timed warm in a tight loop) and the rest (the bus's own Python, retry and
  timer bookkeeping included);
* two ways to wait, in the bare loop, alternating in blocks: on the port (Linux's
  terminal wakes a waiter on every receive, VMIN or not: Feetech's 6 status packets
  are about 6 wake-ups a loop, Dynamixel's one Fast Sync Read reply one) and
  sleeping on the clock alone until the replies are due, then one check, then on
  the port for what is missing: rate, CPU and context switches per loop;
* the turnaround: the median loop time past the wire time (emulator and pty
  latency both ways plus the client's own time between a reply's last byte and
  the next request), for this bus and rustypot;
* the loop time after a dropped reply, with the bus's wire-time timeout
  (target <= 5 ms) and, for comparison, a plain call with the SDK's default
  timeout;
* loops lost in 200 with one reply in five loops dropped: retries 0 (a
  "no retries" bus) against the default retries;
* the same loop through the plain SDK objects (default ``PortHandler``,
  ``GroupSyncWrite`` / ``GroupSyncRead``): rate, CPU (the SDKs busy-poll),
  lost loops and the cost of one dropped reply with the SDK's fixed timeout;
* the same loop through rustypot (Pollen Robotics' Rust implementation of both
  protocols, which LeRobot's motor buses run on): ``Bus.sync_write_register``
  + ``Bus.sync_read_register`` (plain Sync Read on Dynamixel), rate and CPU; and
  the teleoperation call and rustypot alternating in blocks, so both meet the
  same load;
* fresh starts: the first write after an emulator has started, over several
  fresh emulator processes (a host pause there once made the first transaction
  of a healthy bus fail).

The numbers come from a shared machine (other jobs run beside it), so they are
lower bounds of what an idle host does; the load average is recorded before and
after, and the ratios to rustypot in the same run are what compare.

Run: ``.venv/bin/python benchmarks/bus_bench.py [--loops 2000]``; writes
``benchmarks/results/bus_bench.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import resource
import select
import statistics
import termios
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import serial

from robot_ik.drivers.bus import ServoBus
from robot_ik.drivers.calibration import ServoCalibration
from robot_ik.drivers.control_tick import I_SAMPLES, S_OK, T_BYTE, T_MARGIN, T_REPLY, T_WIRE_FREE
from robot_ik.drivers.dynamixel import DynamixelBus
from robot_ik.drivers.errors import BusError
from robot_ik.drivers.feetech import FeetechBus
from robot_ik.drivers.joint_bus import JointBus
from robot_ik.drivers.servo_map import load_servo_map
from robot_ik.drivers.sim import sts_codec
from robot_ik.drivers.sim.dxl_codec import encode_fast_sync_status
from robot_ik.drivers.sim.emulator import EmulatorConfig, SimBus
from robot_ik.drivers.sync_packets import SyncReadTemplate, SyncWriteTemplate
from robot_ik.drivers.tables import Register, model_by_name
from robot_ik.models import servo_map_path

IDS = [1, 2, 3, 4, 5, 6]
BAUD = 1_000_000
SETUPS: dict[str, dict[str, Any]] = {
    "feetech": {"bus": FeetechBus, "model": "STS3215", "kwargs": {}, "robot": "so101"},
    "dynamixel": {"bus": DynamixelBus, "model": "XL330-M288", "kwargs": {"fast_sync_read": True},
                  "robot": "koch"},
}  # fmt: skip


def wire_bytes(protocol: str, n: int = 6) -> dict[str, int]:
    """Bytes on the wire of one loop (positions: 2 bytes STS, 4 bytes Dynamixel)."""
    if protocol == "feetech":
        size = 2
        write = FeetechBus.request_size(2 + n * (1 + size))
        read = FeetechBus.request_size(2 + n)
        replies = n * FeetechBus.status_size(size)
    else:
        size = 4
        write = DynamixelBus.request_size(4 + n * (1 + size))
        read = DynamixelBus.request_size(4 + n)
        replies = len(encode_fast_sync_status([(0, i, bytes(size)) for i in range(n)]))
    return {"sync_write": write, "sync_read": read, "replies": replies,
            "total": write + read + replies}  # fmt: skip


def cpu_times() -> tuple[float, float, int, int]:
    """User and system CPU time [s] of this (the client) process so far, and its
    voluntary and involuntary context switches."""
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime, r.ru_stime, r.ru_nvcsw, r.ru_nivcsw


def cpu_figures(start: tuple[float, float, int, int], wall: float, loops: int) -> dict[str, float]:
    """CPU of the client since ``start``: percent of ``wall`` [s], per loop [us], and
    context switches per loop."""
    user, system, vcsw, ivcsw = (b - a for a, b in zip(start, cpu_times(), strict=True))
    return {
        "client_cpu_percent": 100 * (user + system) / wall,
        "client_cpu_us_per_loop": 1e6 * (user + system) / loops,
        "client_user_us_per_loop": 1e6 * user / loops,
        "client_sys_us_per_loop": 1e6 * system / loops,
        "context_switches_per_loop": (vcsw + ivcsw) / loops,
    }


def percentile(xs: list[float], p: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, round(p / 100 * (len(s) - 1)))]


def process_cpu_s(pid: int | None) -> float:
    """User + system CPU time [s] of process ``pid`` so far (``/proc``; 0 elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def loop_once(bus: ServoBus, k: int) -> None:
    """The loop as two calls: sync write the goals, then sync read the positions."""
    bus.sync_write_positions({i: 2048 + (k % 50) for i in IDS})
    bus.sync_read_positions(IDS)


def loop_write_read(bus: ServoBus, k: int) -> None:
    """The loop as one call (both packets in one write, one wait for the replies)."""
    bus.sync_write_read_positions({i: 2048 + (k % 50) for i in IDS}, IDS)


def joint_loop(protocol: str, bus: ServoBus) -> Callable[[ServoBus, int], None]:
    """The teleoperation loop's call: ``JointBus.write_read(q)`` (radians, calibration
    checked; the compiled tick), on the robot's calibration from its servo map (ids 1-6;
    Goal/Present_Position are at the same addresses on every servo model here)."""
    smap = load_servo_map(servo_map_path(SETUPS[protocol]["robot"], must_exist=True))
    arm = JointBus(bus, ServoCalibration.from_servo_map(smap))
    assert list(arm.calibration.ids) == IDS
    scale = arm.calibration.tick_scale()
    lo, hi = scale.rows()[3:]
    mid = (lo + hi) // 2  # the goals sweep 50 ticks about each range's middle
    qs = [scale.to_rad(list(np.clip(mid + k - 25, lo, hi).astype(int))) for k in range(50)]

    def loop(_: ServoBus, k: int) -> None:
        arm.write_read(qs[k % 50])

    return loop


def tick_loop(bus: ServoBus) -> Callable[[ServoBus, int], None]:
    """The loop as one compiled call in ticks: ``bus.tick(plan, goals)`` (int64 arrays)."""
    plan = bus.tick_plan("Goal_Position", "Present_Position", IDS)
    assert plan is not None
    goals = [np.full(len(IDS), 2048 + k, dtype=np.int64) for k in range(50)]

    def loop(_: ServoBus, k: int) -> None:
        bus.tick(plan, goals[k % 50])

    return loop


def kernel_alone(bus: ServoBus, loops: int) -> dict[str, Any]:
    """The compiled kernel called alone in a bare Python loop on the bus's port (its
    system calls, wait and packet code, none of the bus's Python around it)."""
    plan = bus.tick_plan("Goal_Position", "Present_Position", IDS)
    assert plan is not None
    fd, margin = bus._port.descriptor(), bus.margin  # type: ignore[attr-defined]
    assert fd is not None and margin is not None
    times = plan.times
    times[T_BYTE], times[T_REPLY], times[T_MARGIN] = 1e-5, plan.reply_size * 1e-5, margin
    plan.ticks[:] = 2048
    kernel, args = plan.kernel, plan.args

    def once() -> bool:
        times[T_WIRE_FREE] = 0.0
        plan.ints[I_SAMPLES] = 0  # the samples dropped (the bus's reply timer takes them)
        return bool(kernel(fd, *args) == S_OK)

    failed = sum(not once() for _ in range(100))  # warm up
    cpu0, t0 = cpu_times(), time.perf_counter()
    failed += sum(not once() for _ in range(loops))
    wall = time.perf_counter() - t0
    return {"rate_hz": loops / wall, **cpu_figures(cpu0, wall, loops), "failed_loops": failed,
            "margin_ms": margin * 1e3}  # fmt: skip


def raw_sdk(protocol: str, path: str, sim: SimBus, loops: int) -> dict[str, Any]:
    """The same loop through the plain SDK objects (default PortHandler, Group* helpers)."""
    if protocol == "feetech":
        import scservo_sdk as sdk

        port, ph = sdk.PortHandler(path), sdk.PacketHandler(0)
        size, goal_addr, pos_addr = 2, 42, 56
    else:
        import dynamixel_sdk as sdk

        port, ph = sdk.PortHandler(path), sdk.PacketHandler(2.0)
        size, goal_addr, pos_addr = 4, 116, 132
    port.openPort()
    port.setBaudRate(BAUD)
    writer = sdk.GroupSyncWrite(port, ph, goal_addr, size)
    reader = sdk.GroupSyncRead(port, ph, pos_addr, size)
    for i in IDS:
        writer.addParam(i, list((2048).to_bytes(size, "little")))
        reader.addParam(i)

    def once() -> int:
        writer.txPacket()
        return int(reader.txRxPacket() if protocol == "feetech" else reader.fastSyncRead())

    try:
        failed = sum(once() != sdk.COMM_SUCCESS for _ in range(50))
        times = []
        cpu0, t0 = cpu_times(), time.perf_counter()
        for _ in range(loops):
            a = time.perf_counter()
            failed += once() != sdk.COMM_SUCCESS
            times.append(time.perf_counter() - a)
        wall = time.perf_counter() - t0
        out: dict[str, Any] = {
            "rate_hz": loops / wall,
            "p99_ms": percentile(times, 99) * 1e3,
            **cpu_figures(cpu0, wall, loops),
            "failed_loops": failed,
        }
        per_loop = 1 if protocol == "dynamixel" else len(IDS)
        sim.set_faults(f"drop:every={5 * per_loop}")
        out["lost_loops_of_200_drop_1_in_5"] = sum(once() != sdk.COMM_SUCCESS for _ in range(200))
        sim.set_faults("drop:every=1")
        a = time.perf_counter()
        once()
        out["dropped_reply_call_ms"] = (time.perf_counter() - a) * 1e3
        sim.set_faults("")
        return out
    finally:
        port.closePort()


def rustypot_bus(protocol: str, path: str) -> Any:
    """A rustypot bus of the six servos on ``path`` at 1 Mbaud with a 50 ms read timeout
    (LeRobot 0.7's setting), for a ``with``; None where rustypot is not installed."""
    try:
        import rustypot
    except ImportError:
        return None
    controller = (
        rustypot.Sts3215PyController if protocol == "feetech" else rustypot.Xl330PyController
    )
    return rustypot.Bus(path, BAUD, 0.05, dict.fromkeys(IDS, controller.definition()))


def rustypot_loop(protocol: str, path: str, loops: int) -> dict[str, Any] | None:
    """The same loop through rustypot (None where it is not installed)."""
    bus = rustypot_bus(protocol, path)
    if bus is None:
        return None
    with bus:

        def once(k: int) -> bool:
            try:
                bus.sync_write_register(IDS, "goal_position", [2048 + (k % 50)] * len(IDS))
                bus.sync_read_register(IDS, "present_position")
            except (RuntimeError, OSError, ValueError):
                return False
            return True

        failed = sum(not once(k) for k in range(100))  # warm up
        times = []
        cpu0, t0 = cpu_times(), time.perf_counter()
        for k in range(loops):
            a = time.perf_counter()
            failed += not once(k)
            times.append(time.perf_counter() - a)
        wall = time.perf_counter() - t0
        return {
            "rate_hz": loops / wall,
            "p50_ms": statistics.median(times) * 1e3,
            "p99_ms": percentile(times, 99) * 1e3,
            **cpu_figures(cpu0, wall, loops),
            "failed_loops": failed,
            "sync_read": "plain Sync Read" if protocol == "dynamixel" else "Sync Read",
        }


def interleaved(
    protocol: str, bus: ServoBus, loops: int, *, rounds: int = 6
) -> dict[str, Any] | None:
    """The teleoperation call and rustypot in alternating blocks on the same emulator
    (``loops // rounds`` loops each, after 20 to warm up), so that both meet the same
    load; the client's CPU per loop of each block and the ratio of the medians. None
    where rustypot is not installed. Between blocks the bus's port is marked as
    touched (rustypot set the terminal's attributes), so its next tick sets it up again."""
    if importlib.util.find_spec("rustypot") is None:
        return None
    teleop, block = joint_loop(protocol, bus), max(1, loops // rounds)
    port = bus._port  # type: ignore[attr-defined]
    ours: list[float] = []
    theirs: list[float] = []
    switches: dict[str, list[float]] = {"this_bus": [], "rustypot": []}
    rust_failed = 0
    for _ in range(rounds):
        port.stray_input, port.min_read = True, -1
        for k in range(20):
            teleop(bus, k)
        cpu0 = cpu_times()
        for k in range(block):
            teleop(bus, k)
        figures = cpu_figures(cpu0, 1.0, block)
        ours.append(figures["client_cpu_us_per_loop"])
        switches["this_bus"].append(figures["context_switches_per_loop"])
        time.sleep(0.01)  # nothing of the bus's last tick still on the way
        termios.tcflush(port.descriptor(), termios.TCIFLUSH)
        with rustypot_bus(protocol, bus.port) as rb:
            failed = 0
            for k in range(20 + block):
                if k == 20:
                    cpu0 = cpu_times()
                try:
                    rb.sync_write_register(IDS, "goal_position", [2048 + k % 50] * len(IDS))
                    rb.sync_read_register(IDS, "present_position")
                except (RuntimeError, OSError, ValueError):
                    failed += 1
            figures = cpu_figures(cpu0, 1.0, block)
            theirs.append(figures["client_cpu_us_per_loop"])
            switches["rustypot"].append(figures["context_switches_per_loop"])
            rust_failed += failed
    return {"rounds": rounds, "loops_per_block": block, "this_bus_us_per_loop": ours,
            "rustypot_us_per_loop": theirs, "rustypot_failed_loops": rust_failed,
            "context_switches_per_loop": {k: statistics.median(v) for k, v in switches.items()},
            "median_ratio": statistics.median(ours) / statistics.median(theirs)}  # fmt: skip


def loop_templates(protocol: str) -> tuple[Register, SyncWriteTemplate, SyncReadTemplate]:
    """The goal register and the loop's two packet templates, as the bus makes them."""
    model = model_by_name(SETUPS[protocol]["model"])
    goal, present = model.register("Goal_Position"), model.register("Present_Position")
    write = SyncWriteTemplate(protocol, goal.address, goal.size, IDS, code=goal.wire_code)
    read = SyncReadTemplate(protocol, present.address, present.size, IDS, code=present.wire_code)
    return goal, write, read


def io_floor(
    protocol: str, path: str, loops: int, *, combined: bool, wait_s: float = 0.005
) -> dict[str, Any]:
    """The loop's system calls alone, from a bare loop on the port: the bus's packets
    (made once), ``write`` (both packets at once when ``combined``, else the Sync
    Write and then the Sync Read), ``select`` (VMIN at the reply size, timeout
    ``wait_s`` [s]) and ``read``, nothing else: what any client of this I/O pattern
    pays. The default 5 ms timeout is no usable deadline (a dropped reply would cost
    the loop 5 ms); on the development VM a wait whose timeout is near costs more CPU,
    so ``wait_s`` at the bus's own deadline is measured too."""
    _, write, read = loop_templates(protocol)
    packets = [write.packet([2048] * len(IDS)), read.request]
    if combined:
        packets = [b"".join(packets)]
    with serial.Serial(path, BAUD, timeout=0) as ser:
        once = port_wait(ser.fd, packets, read.reply_size, wait_s=wait_s, sleep_first=False)
        failed = sum(not once() for _ in range(100))  # warm up
        cpu0, t0 = cpu_times(), time.perf_counter()
        failed += sum(not once() for _ in range(loops))
        wall = time.perf_counter() - t0
    return {"rate_hz": loops / wall, **cpu_figures(cpu0, wall, loops), "failed_loops": failed}


def port_wait(
    fd: int, packets: list[bytes], reply_size: int, *, wait_s: float, sleep_first: bool
) -> Callable[[], bool]:
    """One bare loop's exchange on ``fd`` (VMIN set to ``reply_size`` here): the
    packets written, then the replies awaited with ``select`` (timeout ``wait_s``
    [s]). ``sleep_first``: before that, a sleep on the clock alone until the replies'
    last byte is due (request and replies at 10 bits a byte), then a check without
    waiting; only replies not yet in are then awaited on the port. Returns whether
    all ``reply_size`` bytes came."""
    attrs = termios.tcgetattr(fd)
    attrs[6][termios.VMIN], attrs[6][termios.VTIME] = min(255, reply_size), 0
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    wire_s = (sum(len(p) for p in packets) + reply_size) * 10 / BAUD

    def once() -> bool:
        start = time.monotonic()
        for packet in packets:
            os.write(fd, packet)
        got = b""
        if sleep_first:
            time.sleep(max(0.0, start + wire_s - time.monotonic()))
            if select.select([fd], [], [], 0)[0]:
                got = os.read(fd, 4096)
        while len(got) < reply_size and select.select([fd], [], [], wait_s)[0]:
            got += os.read(fd, 4096)
        return len(got) == reply_size

    return once


def sleep_first_blocks(protocol: str, path: str, loops: int) -> dict[str, Any]:
    """The bare loop's two ways to wait (:func:`port_wait`), in alternating blocks of
    ``loops // 6`` (so that both meet the same load): on the port, woken by every
    chunk of the replies that arrives (Linux's terminal wakes a waiter on each receive
    even with VMIN at the reply size; Feetech's 6 status packets are 6 receives), and
    sleeping on the clock until the replies are due first. Both wait on the port with
    the 5 ms timeout, which does not expire on a healthy bus (a nearer one costs more
    CPU here, see :func:`io_floor`): what differs is the wake-ups. Rate, client CPU
    and context switches per loop: the median of the blocks of each."""
    _, write, read = loop_templates(protocol)
    packets = [write.packet([2048] * len(IDS)) + read.request]
    blocks: dict[str, list[dict[str, float]]] = {"on_the_port": [], "sleep_first": []}
    block = max(1, loops // 6)
    with serial.Serial(path, BAUD, timeout=0) as ser:
        for k in range(12):
            name = ("on_the_port", "sleep_first")[(k + k // 2) % 2]  # ABBA order
            once = port_wait(
                ser.fd, packets, read.reply_size, wait_s=0.005, sleep_first=name == "sleep_first"
            )
            for _ in range(20):
                once()
            cpu0, t0 = cpu_times(), time.perf_counter()
            failed = sum(not once() for _ in range(block))
            wall = time.perf_counter() - t0
            figures = cpu_figures(cpu0, wall, block)
            blocks[name].append({"rate_hz": block / wall, "failed_loops": failed, **figures})
    keys = ("rate_hz", "client_cpu_us_per_loop", "context_switches_per_loop")
    return {name: {key: statistics.median(b[key] for b in bs) for key in keys}
            | {"failed_loops": sum(b["failed_loops"] for b in bs)}
            for name, bs in blocks.items()}  # fmt: skip


def packet_code_us(protocol: str, reps: int = 20000) -> float:
    """One loop's packet code, warm [us]: the goals checked and packed, the reply's
    headers, checksums and values unpacked and decoded."""
    goal, write, read = loop_templates(protocol)
    model = model_by_name(SETUPS[protocol]["model"])
    present = model.register("Present_Position")
    if protocol == "feetech":
        reply = b"".join(sts_codec.encode_status(i, 0, present.encode(2048)) for i in IDS)
    else:
        reply = encode_fast_sync_status([(0, i, present.encode(2048)) for i in IDS])
    goals = [2048 + k for k in range(len(IDS))]
    t0 = time.process_time()
    for _ in range(reps):
        write.packet(goal.to_wire(goals))
        parsed = read.parse(reply)
        assert parsed is not None
        dict(zip(IDS, present.from_wire(parsed[1]), strict=True))
    return 1e6 * (time.process_time() - t0) / reps


def cpu_breakdown(out: dict[str, Any], floor: dict[str, Any], protocol: str) -> dict[str, float]:
    """This bus's CPU per loop [us] in parts: I/O floor, packet code, the rest."""
    total = out["client_cpu_us_per_loop"]
    io, packets = floor["client_cpu_us_per_loop"], packet_code_us(protocol)
    return {
        "total": total,
        "io_floor_syscalls_and_wakeups": io,
        "packet_code_warm": packets,
        "bus_python_and_cold_caches": total - io - packets,
    }


def fresh_starts(protocol: str, starts: int) -> dict[str, Any]:
    """The first write (torque on, with reply) after each of ``starts`` fresh emulators."""
    setup = SETUPS[protocol]
    servos = tuple((i, setup["model"], 2048.0) for i in IDS)
    firsts, failures = [], 0
    for _ in range(starts):
        cfg = EmulatorConfig(protocol, servos, baudrate=BAUD, wire_timed=True, return_delay=0)
        with SimBus(cfg) as sim:
            bus = setup["bus"](sim.path, baudrate=BAUD, return_delay=0.0, **setup["kwargs"])
            with bus:
                a = time.perf_counter()
                try:
                    bus.set_torque([1], True)
                except BusError:
                    failures += 1
                firsts.append(time.perf_counter() - a)
    return {"starts": starts, "failed": failures, "first_write_max_ms": max(firsts) * 1e3,
            "first_write_p50_ms": statistics.median(firsts) * 1e3}  # fmt: skip


def steady_loop(
    bus: ServoBus, loops: int, *, loop: Callable[[ServoBus, int], None], emulator: int | None
) -> dict[str, Any]:
    """Rate, loop times and client CPU of ``loops`` ``loop`` calls on a healthy bus; the
    emulator's (process ``emulator``) CPU beside it, not counted in the client's."""
    for k in range(100):  # warm up
        try:
            loop(bus, k)
        except BusError:
            pass
    times = []
    failed, retries = 0, bus.stats.retries
    cpu0, sim0, t0 = cpu_times(), process_cpu_s(emulator), time.perf_counter()
    for k in range(loops):
        a = time.perf_counter()
        try:
            loop(bus, k)
        except BusError:
            failed += 1
        times.append(time.perf_counter() - a)
    wall = time.perf_counter() - t0
    return {
        "emulator_cpu_us_per_loop": 1e6 * (process_cpu_s(emulator) - sim0) / loops,
        "loops": loops,
        "rate_hz": loops / wall,
        "p50_ms": statistics.median(times) * 1e3,
        "p99_ms": percentile(times, 99) * 1e3,
        "max_ms": max(times) * 1e3,
        "loops_over_5ms": sum(t > 0.005 for t in times),  # the machine's hiccups
        **cpu_figures(cpu0, wall, loops),
        "retries_during_run": bus.stats.retries - retries,
        "failed_loops": failed,
        "learned_timeout_margin_ms": bus.reply_timer.margin * 1e3,
        "reply_lateness_ms": {"smoothed": (bus.reply_timer.smoothed or 0.0) * 1e3,
                              "deviation": bus.reply_timer.deviation * 1e3},
    }  # fmt: skip


def after_drops(
    bus: ServoBus, sim: SimBus, per_loop: int, loop: Callable[[ServoBus, int], None]
) -> dict[str, Any]:
    """Loop time after a dropped reply: one reply in every 10th loop dropped."""
    sim.set_faults(f"drop:every={10 * per_loop}")
    after_drop = []
    for k in range(600):
        r0 = bus.stats.retries
        a = time.perf_counter()
        try:
            loop(bus, k)
        except BusError:
            pass
        dt = time.perf_counter() - a
        if bus.stats.retries > r0:
            after_drop.append(dt)
    return {
        "count": len(after_drop),
        "p50": statistics.median(after_drop) * 1e3 if after_drop else None,
        "p90": percentile(after_drop, 90) * 1e3 if after_drop else None,
        "max": max(after_drop) * 1e3 if after_drop else None,
        "over_target": sum(t > 0.005 for t in after_drop),
        "target_ms": 5.0,
    }


def lost_loops(
    bus: ServoBus, sim: SimBus, per_loop: int, loop: Callable[[ServoBus, int], None]
) -> dict[str, int]:
    """Loops lost in 200 with one reply in five loops dropped, without and with retries."""
    sim.set_faults(f"drop:every={5 * per_loop}")
    lost = {}
    for retries in (0, bus.retry_policy.retries):
        saved = bus.retry_policy
        bus.retry_policy = type(saved)(retries=retries)
        failures = 0
        for k in range(200):
            try:
                loop(bus, k)
            except BusError:
                failures += 1
        bus.retry_policy = saved
        lost[f"retries={retries}"] = failures
    return lost


def sdk_timeout_drop(bus: ServoBus, sim: SimBus) -> float:
    """One dropped reply with the SDK's default timeout (fixed ~34 ms slack), no retry [ms]."""
    sim.set_faults("drop:every=1")
    bus.timeout_margin = None
    saved = bus.retry_policy
    bus.retry_policy = type(saved)(retries=0)
    a = time.perf_counter()
    try:
        bus.sync_read_positions(IDS)
    except BusError:
        pass
    took = (time.perf_counter() - a) * 1e3
    bus.retry_policy = saved
    bus.timeout_margin = "auto"
    sim.set_faults("")
    return took


def run_protocol(protocol: str, loops: int) -> dict[str, Any]:
    """Every figure of one protocol: this bus, the plain SDKs and rustypot on one emulator."""
    setup = SETUPS[protocol]
    servos = tuple((i, setup["model"], 2048.0) for i in IDS)
    cfg = EmulatorConfig(protocol, servos, baudrate=BAUD, wire_timed=True, return_delay=0)
    wire = wire_bytes(protocol)
    wire_limit_s = wire["total"] * 10 / BAUD
    out: dict[str, Any] = {"wire_bytes_per_loop": wire, "wire_limit_ms": wire_limit_s * 1e3,
                           "wire_limit_hz": 1 / wire_limit_s}  # fmt: skip
    per_loop = 1 if protocol == "dynamixel" else len(IDS)  # replies per loop
    with SimBus(cfg) as sim:
        bus = setup["bus"](sim.path, baudrate=BAUD, return_delay=0.0, **setup["kwargs"])
        with bus:
            bus.scan(IDS)
            bus.set_torque(IDS, True)
            teleop = joint_loop(protocol, bus)
            out.update(steady_loop(bus, loops, loop=teleop, emulator=sim.pid))
            out["ticks_array"] = steady_loop(bus, loops, loop=tick_loop(bus), emulator=sim.pid)
            out["dict_one_call"] = steady_loop(bus, loops, loop=loop_write_read, emulator=sim.pid)
            out["separate_calls"] = steady_loop(bus, loops, loop=loop_once, emulator=sim.pid)
            out["kernel_alone"] = kernel_alone(bus, loops)
            out["interleaved_with_rustypot"] = interleaved(protocol, bus, loops)
            deadline_s = wire_limit_s + bus.reply_timer.margin
            out["ratio_to_wire_limit"] = out["rate_hz"] / out["wire_limit_hz"]
            out["dropped_reply_loop_ms"] = after_drops(bus, sim, per_loop, teleop)
            out["lost_loops_of_200_drop_1_in_5"] = lost_loops(bus, sim, per_loop, teleop)
            out["sdk_default_timeout_dropped_reply_ms"] = sdk_timeout_drop(bus, sim)
        out["plain_sdk"] = raw_sdk(protocol, sim.path, sim, loops // 2)
        out["rustypot"] = rustypot_loop(protocol, sim.path, loops)
        out["io_floor"] = io_floor(protocol, sim.path, loops, combined=True)
        out["io_floor_at_deadline"] = io_floor(
            protocol, sim.path, loops, combined=True, wait_s=deadline_s
        )
        out["io_floor_at_deadline"]["wait_ms"] = deadline_s * 1e3
        out["io_floor_sleep_first"] = sleep_first_blocks(protocol, sim.path, loops)
        out["separate_calls"]["io_floor"] = io_floor(protocol, sim.path, loops, combined=False)
    out["cpu_breakdown_us_per_loop"] = {
        "total": out["client_cpu_us_per_loop"],
        "io_floor_5ms_timeout": out["io_floor"]["client_cpu_us_per_loop"],
        "io_floor_timeout_at_the_deadline": out["io_floor_at_deadline"]["client_cpu_us_per_loop"],
        "compiled_kernel_alone": out["kernel_alone"]["client_cpu_us_per_loop"],
        "python_around_the_kernel": out["client_cpu_us_per_loop"]
        - out["kernel_alone"]["client_cpu_us_per_loop"],
    }
    sep = out["separate_calls"]  # the Python path's parts
    sep["cpu_breakdown_us_per_loop"] = cpu_breakdown(sep, sep["io_floor"], protocol)
    out["turnaround_us_p50"] = 1e3 * (out["p50_ms"] - out["wire_limit_ms"])
    out["fresh_starts"] = fresh_starts(protocol, 10)
    rust = out["rustypot"]
    if rust is not None:
        for figures in (out, out["ticks_array"], out["dict_one_call"], out["separate_calls"]):
            figures["cpu_per_loop_vs_rustypot"] = (
                figures["client_cpu_us_per_loop"] / rust["client_cpu_us_per_loop"]
            )
        out["rustypot"]["turnaround_us_p50"] = 1e3 * (rust["p50_ms"] - out["wire_limit_ms"])
    return out


def cpu_text(figures: dict[str, Any]) -> str:
    """``"26% (270 us/loop)"`` of a result's client CPU."""
    return f"{figures['client_cpu_percent']:.0f}% ({figures['client_cpu_us_per_loop']:.0f} us/loop)"


def one_run(loops: int) -> dict[str, Any]:
    """Every figure of both protocols, with the host's load average before and after."""
    before = os.getloadavg()
    protocols = {p: run_protocol(p, loops) for p in ("feetech", "dynamixel")}
    return {"loadavg_before": before, "loadavg_after": os.getloadavg(), "protocols": protocols}


def report(run: dict[str, Any]) -> None:
    """Print one run's figures."""
    print(f"load average before {run['loadavg_before']}, after {run['loadavg_after']}")
    for p, r in run["protocols"].items():
        d = r["dropped_reply_loop_ms"]
        sdk = r["sdk_default_timeout_dropped_reply_ms"]
        print(f"{p:>9}: {r['rate_hz']:7.0f} Hz (wire limit {r['wire_limit_hz']:.0f} Hz, "
              f"ratio {r['ratio_to_wire_limit']:.2f}), p99 {r['p99_ms']:.2f} ms, "
              f"CPU {cpu_text(r)}, {r['context_switches_per_loop']:.1f} switches/loop, "
              f"turnaround {r['turnaround_us_p50']:.0f} us, "
              f"margin {r['learned_timeout_margin_ms']:.2f} ms, "
              f"retries {r['retries_during_run']}, after drop {d['p50']:.2f} ms "
              f"(p90 {d['p90']:.2f}, max {d['max']:.2f}, {d['over_target']} of {d['count']} "
              f"over 5 ms), SDK default {sdk:.1f} ms, "
              f"lost {r['lost_loops_of_200_drop_1_in_5']}")  # fmt: skip
        parts = ", ".join(f"{k} {v:.0f}" for k, v in r["cpu_breakdown_us_per_loop"].items())
        print(
            f"{'CPU parts':>9}: {parts} us/loop; I/O floor alone {r['io_floor']['rate_hz']:.0f} Hz"
        )
        for name, label in (("ticks_array", "ticks"), ("dict_one_call", "dict"),
                            ("separate_calls", "2 calls")):  # fmt: skip
            f = r[name]
            split = f.get("cpu_breakdown_us_per_loop", {})
            parts = "".join(f", {k} {v:.0f}" for k, v in split.items())
            print(f"{label:>9}: {f['rate_hz']:7.0f} Hz, CPU {cpu_text(f)}, "
                  f"{f['context_switches_per_loop']:.1f} switches/loop, retries "
                  f"{f['retries_during_run']}{parts}")  # fmt: skip
        kern = r["kernel_alone"]
        print(f"{'kernel':>9}: alone in a bare loop {kern['rate_hz']:7.0f} Hz, "
              f"CPU {cpu_text(kern)}; "
              f"I/O floor at the deadline ({r['io_floor_at_deadline']['wait_ms']:.1f} ms) "
              f"{cpu_text(r['io_floor_at_deadline'])}")  # fmt: skip
        print(
            f"{'emulator':>9}: {r['emulator_cpu_us_per_loop']:.0f} us/loop (teleop call), "
            f"{r['separate_calls']['emulator_cpu_us_per_loop']:.0f} (two calls), "
            "not in the client's"
        )
        raw = r["plain_sdk"]
        print(f"{'plain SDK':>9}: {raw['rate_hz']:7.0f} Hz, p99 {raw['p99_ms']:.2f} ms, "
              f"CPU {cpu_text(raw)}, "
              f"dropped reply {raw['dropped_reply_call_ms']:.1f} ms, "
              f"lost {raw['lost_loops_of_200_drop_1_in_5']} of 200")  # fmt: skip
        rust = r["rustypot"]
        if rust is not None:
            print(f"{'rustypot':>9}: {rust['rate_hz']:7.0f} Hz, p99 {rust['p99_ms']:.2f} ms, "
                  f"CPU {cpu_text(rust)}, {rust['context_switches_per_loop']:.1f} switches/loop, "
                  f"turnaround {rust['turnaround_us_p50']:.0f} us, "
                  f"failed {rust['failed_loops']}; this bus's CPU "
                  f"{r['cpu_per_loop_vs_rustypot']:.2f}x")  # fmt: skip
        inter = r.get("interleaved_with_rustypot")
        if inter is not None:
            mine, theirs = inter["this_bus_us_per_loop"], inter["rustypot_us_per_loop"]
            print(f"{'alternate':>9}: {inter['rounds']} blocks of {inter['loops_per_block']}: "
                  f"this bus {' '.join(f'{x:.0f}' for x in mine)} us/loop, rustypot "
                  f"{' '.join(f'{x:.0f}' for x in theirs)}; medians "
                  f"{inter['median_ratio']:.2f}x; switches/loop "
                  f"{inter['context_switches_per_loop']['this_bus']:.1f} against "
                  f"{inter['context_switches_per_loop']['rustypot']:.1f}")  # fmt: skip
        sf = r["io_floor_sleep_first"]
        print(f"{'waits':>9}: bare loop, alternating blocks: " + "; ".join(
            f"{name.replace('_', ' ')} {f['rate_hz']:.0f} Hz, "
            f"{f['client_cpu_us_per_loop']:.0f} us/loop, "
            f"{f['context_switches_per_loop']:.1f} switches/loop" for name, f in sf.items()
        ))  # fmt: skip
        fs = r["fresh_starts"]
        print(f"{'fresh':>9}: first write max {fs['first_write_max_ms']:.1f} ms over "
              f"{fs['starts']} starts, {fs['failed']} failed")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loops", type=int, default=2000)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--out", default=str(Path(__file__).parent / "results" / "bus_bench.json"))
    args = parser.parse_args()
    results: dict[str, Any] = {
        "note": "shared machine (other jobs running); emulator wire-timed at 1 Mbaud, "
        "return delay 0; timeout margin learned (auto), retries 2; one entry per run",
        "host": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "runs": [],
    }
    for _ in range(args.runs):
        results["runs"].append(one_run(args.loops))
        report(results["runs"][-1])
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
