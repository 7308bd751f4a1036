"""MXTP decode speed and MVN listener latency, each against a baseline measured in the same run.

Decode: time per ``mxtp.decode`` call for MVN's three per-frame datagrams (02 pose, 20 joint
angles, 24 CoM), against (a) a bare ``struct.unpack`` of the 24-byte header (the floor any
decoder pays) and (b) ``json.loads`` of the same 23-segment pose as JSON (a common text format).

Latency: from ``sendto`` of a type 02 datagram on loopback to the frame being available in the
listener's slot (``StreamSample.available_s``) and to a consumer blocked in ``wait_for_frame``
waking up with it; against a bare receiving thread that only ``recvfrom``s and signals a
condition (same thread hand-off, no decoding), and against a same-thread sendto + recvfrom.

Run: ``python benchmarks/bench_mxtp.py [--samples N]``. Prints median and p99 and the ratios.
"""

from __future__ import annotations

import argparse
import json
import socket
import threading
import time

import numpy as np

from nao_imitation_env.human import mxtp
from nao_imitation_env.human.listener import MvnListener


def percentiles(values_s: list[float]) -> tuple[float, float]:
    """(median, p99) in microseconds."""
    us = np.asarray(values_s) * 1e6
    return float(np.median(us)), float(np.percentile(us, 99))


def time_calls(function, argument, repeats: int) -> list[float]:
    clock = time.perf_counter
    out = []
    for _ in range(repeats):
        t0 = clock()
        function(argument)
        out.append(clock() - t0)
    return out


def row(name: str, values_s: list[float], baseline_median_us: float | None = None) -> str:
    median, p99 = percentiles(values_s)
    ratio = "" if baseline_median_us is None else f"{median / baseline_median_us:8.1f}x"
    return f"  {name:<44s} {median:9.2f} {p99:9.2f} {1e6 / median:12,.0f} {ratio}"


def bench_decode(repeats: int) -> None:
    rng = np.random.default_rng(0)
    pose = mxtp.PoseQuaternion(np.arange(1, 24), rng.normal(size=(23, 3)), rng.normal(size=(23, 4)))
    joints = mxtp.JointAngles.from_body(rng.normal(size=(22, 3)))
    packets = {
        "02 pose (760 B)": mxtp.encode(pose, sample_counter=1),
        "20 joint angles (464 B)": mxtp.encode(joints, sample_counter=1),
        "24 centre of mass (36 B)": mxtp.encode(mxtp.CenterOfMass(np.ones(3)), sample_counter=1),
    }
    as_json = json.dumps(
        {
            "sample": 1,
            "segments": [
                [i, *pose.positions_m[i - 1], *pose.orientations_wxyz[i - 1]] for i in range(1, 24)
            ],
        }  # fmt: skip
    )
    for packet in packets.values():  # warm up
        time_calls(mxtp.decode, packet, 200)
    header = time_calls(mxtp.HEADER.unpack_from, packets["02 pose (760 B)"], repeats)
    loads = time_calls(json.loads, as_json, repeats)
    base = percentiles(header)[0]
    print(f"decode, per call ({repeats} calls each)")
    print(f"  {'':<44s} {'median us':>9s} {'p99 us':>9s} {'per second':>12s} vs header")
    print(row("baseline: struct.unpack of the header", header, base))
    print(row(f"baseline: json.loads of the pose ({len(as_json)} B)", loads, base))
    decoded = {}
    for name, packet in packets.items():
        decoded[name] = time_calls(mxtp.decode, packet, repeats)
        print(row(f"mxtp.decode {name}", decoded[name], base))
    pose_median = percentiles(decoded["02 pose (760 B)"])[0]
    print(
        f"  02 pose decode / json.loads of the same pose: {pose_median / percentiles(loads)[0]:.2f}"
    )


def bench_latency(samples: int) -> None:
    rng = np.random.default_rng(1)
    pose = mxtp.PoseQuaternion(np.arange(1, 24), rng.normal(size=(23, 3)), rng.normal(size=(23, 4)))
    packets = [mxtp.encode(pose, sample_counter=i, time_code_ms=i) for i in range(samples)]
    send = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    # baseline 1: same-thread sendto + recvfrom (kernel loopback only)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", 0))
    target = raw.getsockname()
    same_thread = []
    for packet in packets:
        t0 = time.perf_counter()
        send.sendto(packet, target)
        raw.recvfrom(65535)
        same_thread.append(time.perf_counter() - t0)

    # baseline 2: a receiving thread that recvfroms and notifies a condition, no decoding
    cond = threading.Condition()
    state = {"n": -1, "t": 0.0}

    def receive() -> None:
        for _ in range(samples):
            raw.recvfrom(65535)
            with cond:
                state["n"] += 1
                state["t"] = time.perf_counter()
                cond.notify_all()

    thread = threading.Thread(target=receive)
    thread.start()
    handoff, handoff_wake = [], []
    for i, packet in enumerate(packets):
        t0 = time.perf_counter()
        send.sendto(packet, target)
        with cond:
            cond.wait_for(lambda i=i: state["n"] >= i, timeout=5.0)
            t_available = state["t"]
        handoff_wake.append(time.perf_counter() - t0)
        handoff.append(t_available - t0)
    thread.join()
    raw.close()

    # the listener
    available, woken = [], []
    with MvnListener(port=0) as listener:
        target = listener.address
        previous = None
        for i, packet in enumerate(packets):
            t0 = time.perf_counter()
            send.sendto(packet, target)
            sample = listener.wait_for_sample(previous, timeout_s=5.0)
            t1 = time.perf_counter()
            if sample is None or sample.frame.sample != i:
                raise RuntimeError(f"sample {i} did not arrive")
            available.append(sample.available_s - t0)
            woken.append(t1 - t0)
            previous = i
        stats = listener.stats()
    send.close()
    base = percentiles(handoff)[0]
    print(f"\nlatency on loopback, send -> available ({samples} samples)")
    print(f"  {'':<44s} {'median us':>9s} {'p99 us':>9s} {'per second':>12s} vs thread")
    print(row("baseline: same-thread sendto + recvfrom", same_thread, base))
    print(row("baseline: recv thread, signalled (no decode)", handoff, base))
    print(row("baseline: recv thread, consumer woken", handoff_wake, base))
    print(row("MvnListener: frame in the slot", available, base))
    print(row("MvnListener: wait_for_frame returns", woken, base))
    print(
        f"  listener stats: samples {stats.samples}, lost {stats.lost}, rejected {stats.rejected}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20000, help="decode calls per case")
    parser.add_argument("--samples", type=int, default=3000, help="latency samples")
    args = parser.parse_args()
    bench_decode(args.repeats)
    bench_latency(args.samples)


if __name__ == "__main__":
    main()
