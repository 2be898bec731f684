"""Benchmark of the real-time stream on loopback (issue 7): pacing, loss, send-path cost.

Streams the paper's gait walked by the online generator, with joint angles from the
warm-started whole-body IK (``--source sine``: synthetic sinusoids instead), at
``--rate`` Hz for ``--duration`` s to a listener in another process, on 127.0.0.1, then prints the pacing statistics of
the streamer, what the listener saw, and the cost of the per-tick send path
(in the stream, and in a tight loop).

Usage::

    python benchmarks/bench_stream.py                  # 500 Hz, 60 s, joints
    python benchmarks/bench_stream.py --duration 10 --realtime
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import socket
import time
from multiprocessing.connection import Connection

import numpy as np

from harmonic_gait.realtime.protocol import Command, FrameEncoder
from harmonic_gait.realtime.streaming import Listener, ListenStats, stream

LOOPBACK = "127.0.0.1"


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


def _listener_process(conn: Connection, duration: float) -> None:
    with Listener(0, host=LOOPBACK) as listener:
        conn.send(listener.address[1])
        stats = listener.run(duration=duration, idle_timeout=2.0, report_every=None)
    conn.send(stats)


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="stream length [s]")
    parser.add_argument("--rate", type=float, default=500.0, help="frame rate [Hz]")
    parser.add_argument("--no-joints", action="store_true", help="frames without joints")
    parser.add_argument(
        "--source",
        choices=("gait", "sine"),
        default="gait",
        help="gait: the online generator + IK (default); sine: synthetic frames",
    )
    parser.add_argument(
        "--realtime", action="store_true", help="ask for SCHED_FIFO (needs privilege)"
    )
    args = parser.parse_args()
    joints = not args.no_joints

    ctx = mp.get_context("spawn")
    parent, child = ctx.Pipe()
    proc = ctx.Process(target=_listener_process, args=(child, args.duration + 30.0))
    proc.start()
    try:
        port = parent.recv()
        print(
            f"streaming {args.rate:g} Hz for {args.duration:g} s to {LOOPBACK}:{port}, "
            f"source={args.source}, joints={'yes' if joints else 'no'}, "
            f"realtime={'asked' if args.realtime else 'no'}"
        )
        if args.source == "gait":
            from harmonic_gait.gait.gaitfile import load_preset
            from harmonic_gait.realtime.online import JointSolver, OnlineGenerator
            from harmonic_gait.robot.robotfile import load_robot

            gait = load_preset("paper")
            solver = JointSolver(load_robot(), gait.gait.k_h) if joints else None
            source = OnlineGenerator(gait, rate=args.rate, solver=solver)
            source.request("start")
        else:
            source = SineSource(args.rate, joints)
        stats = stream(
            source,
            LOOPBACK,
            port,
            args.rate,
            duration=args.duration,
            realtime=args.realtime,
        )
        heard: ListenStats = parent.recv()
    finally:
        proc.join(timeout=40.0)
        if proc.is_alive():
            proc.terminate()
    hot, enc = tight_loop_cost(100_000, joints)

    us = 1e6
    print("streamer")
    print(f"  ticks             {stats.ticks}  (realtime={stats.realtime})")
    print(f"  achieved rate     {stats.achieved_rate_hz:.3f} Hz (target {stats.rate_hz:g})")
    print(
        f"  deadline misses   {stats.misses} ({100 * stats.miss_ratio:.2f} %, "
        f"late > {stats.miss_threshold_s * us:.0f} us)"
    )
    print(
        f"  jitter            p50 {stats.jitter_p50_s * us:.1f} us, "
        f"p99 {stats.jitter_p99_s * us:.1f} us, max {stats.jitter_max_s * us:.1f} us"
    )
    print(
        f"  source next_frame mean {stats.source_mean_s * us:.1f} us, "
        f"max {stats.source_max_s * us:.1f} us"
    )
    print(
        f"  send path         mean {stats.send_path_mean_s * us:.1f} us, "
        f"max {stats.send_path_max_s * us:.1f} us (in the stream, receiver wake-up included)"
    )
    print(
        f"                    {hot * us:.2f} us encode+stamp+send, {enc * us:.2f} us encode "
        "(tight loop, 100000 ticks)"
    )
    print(f"  send errors       {stats.send_errors}")
    print("listener")
    print(f"  received          {heard.received}  (bad {heard.bad})")
    print(
        f"  lost / reordered / duplicates  {heard.lost} / {heard.reordered} / {heard.duplicates}"
    )
    print(f"  rate              {heard.rate_hz:.3f} Hz")
    print(
        f"  latency           p50 {heard.latency_p50_s * us:.1f} us, "
        f"p99 {heard.latency_p99_s * us:.1f} us, max {heard.latency_max_s * us:.1f} us"
    )
    print(
        f"  inter-arrival     mean {heard.interarrival_mean_s * us:.1f} us, "
        f"std {heard.interarrival_std_s * us:.1f} us, RFC 3550 jitter {heard.jitter_s * us:.1f} us"
    )


if __name__ == "__main__":
    main()
