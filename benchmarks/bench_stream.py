"""Benchmark of the real-time stream on loopback (issues 7, 10): pacing, loss, commands.

Streams the paper's gait walked by the online generator, with joint angles from the
warm-started whole-body IK (``--source sine``: synthetic sinusoids instead), at
``--rate`` Hz to a listener in another process, on 127.0.0.1: ``--duration`` s without
commands and ``--duration`` s with ``--commands`` step-changing commands per 10 s sent by
that other process (``step_length 2.0`` among them, which the IK check refuses). Each
condition is streamed as two runs of half the duration, in the order without, with,
with, without, so that a slow drift of the machine's own load (which made the second of
two runs the worse one) falls on both alike. It prints the pacing statistics of every
run, what the listener saw, the replies and how long they took, and the cost of the
per-tick send path (in the stream, and in a tight loop). The commands are checked off
the pacing loop, in a worker process at idle priority (docs/streaming.md section 3), so
the late-tick count with commands should equal that without.

Late ticks come from the machine too (other processes, the hypervisor), so two runs of
the same length rarely give the very same count. The benchmark therefore also prints:

* the two-sided p-value that both runs have the same late-tick rate (given the total,
  the count of the run with commands is binomial with p = 1/2 under equal rates);
* each tick's lateness recomputed from the frames the listener received (sequence
  number and send time), independently of the streamer's own count, and the late ticks
  that fell while a command was being checked (from its sending to its reply) against
  those elsewhere, as rates per second: a check that held up the pacing loop would show
  as a run of late ticks inside those windows.

Usage::

    python benchmarks/bench_stream.py                  # 500 Hz, 60 s + 60 s, joints
    python benchmarks/bench_stream.py --duration 10 --realtime
"""

from __future__ import annotations

import argparse
import itertools
import math
import multiprocessing as mp
import socket
import threading
import time
from multiprocessing.connection import Connection

import numpy as np
from scipy.stats import binomtest

from harmonic_gait.realtime.protocol import Command, FrameEncoder
from harmonic_gait.realtime.streaming import (
    FrameSource,
    Listener,
    ListenStats,
    Streamer,
    StreamStats,
)

LOOPBACK = "127.0.0.1"

STEP_COMMANDS = (
    "step_length 2.0",
    "speed 0.1",
    "step_length 0.3",
    "step_length 2.0",
    "speed 0.08",
)
"""The commands sent in turn; ``step_length 2.0`` is out of the legs' reach (refused)."""

NO_REPLY = "(no reply)"
"""What the commander keeps for a command not answered within 5 s."""


class SineSource:
    """Deterministic frames: sinusoids on all 11 components and 12 joints."""

    def __init__(self, rate: float, joints: bool) -> None:
        self.dt = 1.0 / rate
        self.k = 0
        self.joints = joints
        self._phase = np.arange(12, dtype=float)
        self.finished = False

    def next_frame(self):
        t = self.k * self.dt
        self.k += 1
        wave = np.sin(2.0 * math.pi * 0.2 * t + self._phase)
        module = int(t // 5.0)
        side = 1 if module % 2 == 0 else -1
        return t, module, side, 0.1 * wave[:11], (0.5 * wave if self.joints else None)

    def command(self, cmd: Command) -> None:
        pass


def _commander(port: int, interval: float, stop: threading.Event, replies: list) -> None:
    """Send :data:`STEP_COMMANDS` in turn, one every ``interval`` s; keep each reply with
    the monotonic times [ns] the command left and its reply came back.

    A benchmark may wait on the clock: this paces the commands, it checks nothing.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.settimeout(5.0)
        wake = time.monotonic() + interval / 2  # mid-interval: none at the stream's end
        for line in itertools.cycle(STEP_COMMANDS):
            if stop.wait(max(0.0, wake - time.monotonic())):
                return
            wake += interval
            t0 = time.monotonic_ns()
            sock.sendto(line.encode(), (LOOPBACK, port))
            try:
                reply = sock.recv(4096).decode().strip()
            except TimeoutError:
                reply = NO_REPLY
            replies.append((line, reply, t0, time.monotonic_ns()))


def _listener_process(conn: Connection, duration: float, interval: float | None) -> None:
    """Receive the frames and, when ``interval`` is set, send the commands (this process).

    Sends back the listener's statistics, the replies, and every frame's sequence number
    and send time (the sender's monotonic clock, which this process shares)."""
    sent: list[tuple[int, int]] = []
    with Listener(0, host=LOOPBACK) as listener:
        conn.send(listener.address[1])
        command_port = conn.recv()
        stop, replies = threading.Event(), []
        commander = None
        if interval is not None:
            commander = threading.Thread(
                target=_commander, args=(command_port, interval, stop, replies)
            )
            commander.start()
        stats = listener.run(
            duration=duration,
            idle_timeout=2.0,
            report_every=None,
            on_frame=lambda frame, _rx: sent.append((frame.seq, frame.send_ns)),
        )
        stop.set()
        if commander is not None:
            commander.join()
    conn.send((stats, replies, np.array(sent, dtype=np.int64).reshape(-1, 2)))


def lateness_from_frames(sent: np.ndarray, rate: float) -> tuple[np.ndarray, np.ndarray]:
    """Each received tick's lateness in [ns] from the frames alone, and its send time.

    The streamer's deadline of tick ``k`` is ``t0 + k / rate``; ``t0`` is taken as the
    smallest ``send_ns - k / rate`` over the frames (the most punctual tick), so this is
    measured independently of the streamer's own count.
    """
    seq, send_ns = sent[:, 0], sent[:, 1]
    offset = send_ns - np.round(seq * (1e9 / rate)).astype(np.int64)
    return offset - offset.min(), send_ns


def attribute_late_ticks(
    sent: np.ndarray, rate: float, threshold_ns: float, replies: list
) -> tuple[int, int, float, float]:
    """Late ticks (from the frames) while a command was being checked, and elsewhere.

    A command is "being checked" from the moment it was sent until its reply came back
    (the IK check runs off the pacing loop; docs/streaming.md section 3). Returns the
    late ticks inside those windows, outside them, and the seconds inside and outside.
    """
    late, send_ns = lateness_from_frames(sent, rate)
    inside = np.zeros(send_ns.shape, dtype=bool)
    for _line, _reply, t_sent, t_reply in replies:
        inside |= (send_ns >= t_sent) & (send_ns <= t_reply)
    is_late = late > threshold_ns
    span = (send_ns.max() - send_ns.min()) / 1e9 if send_ns.size > 1 else 0.0
    t_inside = float(inside.sum()) / rate
    return (
        int((is_late & inside).sum()),
        int((is_late & ~inside).sum()),
        t_inside,
        max(0.0, span - t_inside),
    )


def tight_loop_cost(n: int, joints: bool) -> tuple[float, float]:
    """Mean cost in [s] of encode+stamp+send, and of encode alone, over ``n`` calls."""
    source = SineSource(500.0, joints)
    frames = [source.next_frame() for _ in range(64)]
    encoder = FrameEncoder()
    with (
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx,
        socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx,
    ):
        rx.bind((LOOPBACK, 0))
        rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
        rx.setblocking(False)
        tx.connect(rx.getsockname())
        t0 = time.perf_counter()
        for k in range(n):
            t, module, side, pose, jnt = frames[k & 63]
            encoder.encode(k, t, module, side, pose, jnt)
        t1 = time.perf_counter()
        for k in range(n):
            t, module, side, pose, jnt = frames[k & 63]
            data = encoder.encode(k, t, module, side, pose, jnt)
            encoder.stamp(time.monotonic_ns())
            tx.send(data)
            if k & 255 == 255:  # drain so the receive buffer never overflows
                try:
                    while True:
                        rx.recv(512)
                except BlockingIOError:
                    pass
        t2 = time.perf_counter()
    return (t2 - t1) / n, (t1 - t0) / n


def run_once(
    args: argparse.Namespace, joints: bool, commands: float | None
) -> tuple[StreamStats, ListenStats, list, np.ndarray]:
    """One stream; ``commands`` per 10 s from the listener's process, or none."""
    interval = None if commands is None else 10.0 / commands
    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_listener_process, args=(child, args.duration + 30.0, interval))
    proc.start()
    try:
        port = parent.recv()
        source = make_source(args, joints)
        with Streamer(
            source, LOOPBACK, port, args.rate, command_port=0, realtime=args.realtime
        ) as s:
            parent.send(s.command_address[1])  # type: ignore[index]
            stats = s.run(duration=args.duration)
        heard, replies, sent = parent.recv()
    finally:
        proc.join(timeout=40.0)
        if proc.is_alive():
            proc.terminate()
    return stats, heard, replies, sent


def make_source(args: argparse.Namespace, joints: bool) -> FrameSource:
    """The online generator with its IK check (as ``hgait stream``), or sinusoids."""
    if args.source == "sine":
        return SineSource(args.rate, joints)
    from harmonic_gait.gait.gaitfile import load_preset
    from harmonic_gait.realtime.online import JointSolver, OnlineGenerator
    from harmonic_gait.robot.robotfile import load_robot

    gait = load_preset("paper")
    ik = JointSolver(load_robot(), gait.gait.k_h)
    gen = OnlineGenerator(gait, rate=args.rate, solver=ik if joints else None, checker=ik.checker)
    gen.prepare_checks()  # the worker is up before the first tick
    gen.request("start")
    return gen


def report(
    title: str, stats: StreamStats, heard: ListenStats, replies: list, sent: np.ndarray
) -> None:
    us = 1e6
    print(title)
    print("  streamer")
    print(f"    ticks             {stats.ticks}  (realtime={stats.realtime})")
    print(f"    achieved rate     {stats.achieved_rate_hz:.3f} Hz (target {stats.rate_hz:g})")
    print(
        f"    late ticks        {stats.misses} ({100 * stats.miss_ratio:.2f} %, "
        f"late > {stats.miss_threshold_s * us:.0f} us)"
    )
    print(
        f"    jitter            p50 {stats.jitter_p50_s * us:.1f} us, "
        f"p99 {stats.jitter_p99_s * us:.1f} us, max {stats.jitter_max_s * us:.1f} us"
    )
    print(
        f"    source next_frame mean {stats.source_mean_s * us:.1f} us, "
        f"max {stats.source_max_s * us:.1f} us"
    )
    print(
        f"    send path         mean {stats.send_path_mean_s * us:.1f} us, "
        f"max {stats.send_path_max_s * us:.1f} us (in the stream, receiver wake-up included)"
    )
    print(f"    send errors       {stats.send_errors}")
    print(
        f"    commands          ok {stats.commands_ok}, refused {stats.commands_refused}, "
        f"malformed {stats.commands_malformed}"
    )
    print("  listener")
    print(f"    received          {heard.received}  (bad {heard.bad}, restarts {heard.restarts})")
    print(
        f"    lost / reordered / duplicates  {heard.lost} / {heard.reordered} / {heard.duplicates}"
    )
    print(f"    rate              {heard.rate_hz:.3f} Hz")
    print(
        f"    latency           p50 {heard.latency_p50_s * us:.1f} us, "
        f"p99 {heard.latency_p99_s * us:.1f} us, max {heard.latency_max_s * us:.1f} us"
    )
    print(
        f"    inter-arrival     mean {heard.interarrival_mean_s * us:.1f} us, "
        f"std {heard.interarrival_std_s * us:.1f} us, RFC 3550 jitter {heard.jitter_s * us:.1f} us"
    )
    late, _ = lateness_from_frames(sent, stats.rate_hz)
    print(
        f"    from the frames   {int((late > stats.miss_threshold_s * 1e9).sum())} late ticks, "
        f"longest run {longest_run(late > stats.miss_threshold_s * 1e9)}"
    )
    answered = [r for r in replies if r[1] != NO_REPLY]
    if answered:
        delays = sorted((t_reply - t_sent) / 1e9 for _, _, t_sent, t_reply in answered)
        print(
            f"  replies           {len(answered)}, delay median "
            f"{1e3 * delays[len(delays) // 2]:.0f} ms, max {1e3 * delays[-1]:.0f} ms; "
            f"{len(replies) - len(answered)} unanswered (sent after the stream ended)"
        )
        for line, reply, t_sent, t_reply in replies[: len(STEP_COMMANDS)]:
            print(f"    {line!r:20} -> {reply[:70]}  ({(t_reply - t_sent) / 1e6:.0f} ms)")


def longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of consecutive ``True`` in ``flags``."""
    best = run = 0
    for flag in flags.tolist():
        run = run + 1 if flag else 0
        best = max(best, run)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--duration",
        type=float,
        default=60.0,
        help="seconds streamed without commands, and again with them (60)",
    )
    parser.add_argument("--rate", type=float, default=500.0, help="frame rate [Hz] (500)")
    parser.add_argument("--no-joints", action="store_true", help="frames without joints")
    parser.add_argument(
        "--source",
        choices=("gait", "sine"),
        default="gait",
        help="gait: the online generator + IK (default); sine: synthetic frames",
    )
    parser.add_argument(
        "--commands",
        type=float,
        default=5.0,
        help="commands per 10 s in the runs with commands (5)",
    )
    parser.add_argument(
        "--realtime", action="store_true", help="ask for SCHED_FIFO (needs privilege)"
    )
    args = parser.parse_args()
    joints = not args.no_joints
    print(
        f"streaming {args.rate:g} Hz to {LOOPBACK}, {args.duration:g} s without commands and "
        f"{args.duration:g} s with, in halves (without, with, with, without), "
        f"source={args.source}, joints={'yes' if joints else 'no'}, "
        f"realtime={'asked' if args.realtime else 'no'}"
    )
    half = argparse.Namespace(**{**vars(args), "duration": args.duration / 2})
    runs = [run_once(half, joints, c) for c in (None, args.commands, args.commands, None)]
    for i, run in enumerate(runs, 1):
        what = "without commands" if i in (1, 4) else f"with {args.commands:g} commands per 10 s"
        report(f"run {i} of 4, {half.duration:g} s {what}", *run)
    quiet, commanded = (runs[0], runs[3]), (runs[1], runs[2])
    n_quiet = sum(run[0].misses for run in quiet)
    n_cmd = sum(run[0].misses for run in commanded)
    # equal rates: given n_quiet + n_cmd late ticks over two conditions of the same
    # length, n_cmd is binomial(n, 1/2); a small p-value would say the commands add some
    p_value = binomtest(n_cmd, n_quiet + n_cmd, 0.5).pvalue if n_quiet + n_cmd else 1.0
    print(
        f"late ticks: {n_quiet} without commands, {n_cmd} with "
        f"({'equal' if n_quiet == n_cmd else 'not equal'}; two-sided p = {p_value:.2f} "
        "that the rates are equal)"
    )
    inside = outside = 0
    t_in = t_out = 0.0
    for stats, _, replies, sent in commanded:
        counts = attribute_late_ticks(sent, stats.rate_hz, stats.miss_threshold_s * 1e9, replies)
        inside, outside = inside + counts[0], outside + counts[1]
        t_in, t_out = t_in + counts[2], t_out + counts[3]
    print(
        f"while a command was checked: {inside} late ticks in {t_in:.2f} s "
        f"({inside / t_in if t_in else 0.0:.2f}/s); otherwise {outside} in {t_out:.1f} s "
        f"({outside / t_out if t_out else 0.0:.2f}/s)"
    )
    hot, enc = tight_loop_cost(100_000, joints)
    print(
        f"send path, tight loop: {hot * 1e6:.2f} us encode+stamp+send, {enc * 1e6:.2f} us encode "
        "(100000 ticks)"
    )


if __name__ == "__main__":
    main()
