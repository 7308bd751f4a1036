"""MVNX parse speed (frames/s) and peak memory of ``read_mvnx``, against baselines of the same run.

Takes: the largest real take (NAO_IMITATION_TAKES or ../shared/mocap) and a 240 Hz full-body take
written here: a synthetic motion (``human/synth.py``) at 240 Hz with every kinematic element a
full-body MVN export has (velocities, accelerations, angular ones from finite differences,
``jointAngleXZY`` a stand-in of the right size), 6 decimals as MVN writes them.

Speed, per take, median and p99 of repeated whole-file parses:

- ``reference``: the previous reader (benchmarks/mvnx_reference.py: ``xml.etree`` iterparse,
  ``np.fromstring`` per element); ``read_mvnx`` must give the same arrays bit for bit;
- ``ET.parse``: the standard library building the whole tree, converting nothing;
- ``read_mvnx``, and its ratio to ``reference``.

Memory: a long take (``--long-minutes``, default 60 min at 240 Hz, written by repeating the
240 Hz take's frames with new times) is read in a fresh subprocess; its peak RSS above the
interpreter's RSS before the read is compared with the bytes of the output arrays. The reference
reader gets the same treatment on a shorter take (``--reference-minutes``).

Run: ``python benchmarks/bench_mvnx.py [--repeats N] [--long-minutes M]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from nao_imitation_env.human import rotations, synth
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.mvnx_writer import write_mvnx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from mvnx_reference import read_mvnx_reference  # noqa: E402

RATE_HZ = 240.0
MOTION = "arm_swings_fast"


def takes_dir() -> Path:
    return Path(os.environ.get("NAO_IMITATION_TAKES", ROOT.parent / "shared" / "mocap"))


def write_full_body_240hz(path: Path) -> Path:
    """A synthetic motion at 240 Hz with every kinematic element of a full-body MVN export."""
    take = synth.generate(MOTION, RATE_HZ)

    def rate(x: np.ndarray) -> np.ndarray:
        return np.gradient(x, take.times, axis=0)

    velocities = rate(take.positions)
    q = take.orientations
    omega = 2.0 * rotations.multiply(rate(q), rotations.conjugate(q))[..., 1:]  # world frame
    full = dataclasses.replace(
        take,
        velocities=velocities,
        accelerations=rate(velocities),
        angular_velocities=omega,
        angular_accelerations=rate(omega),
        joint_angles_xzy=take.joint_angles[:, :, [1, 0, 2]],
    )
    write_mvnx(full, path, decimals=6)
    return path


def write_long(source: Path, path: Path, minutes: float) -> int:
    """``source``'s header and its normal frames repeated (new times and indices) for ``minutes``.

    Returns the number of frames written."""
    text = source.read_text(encoding="utf-8")
    frames = list(re.finditer(r"[ \t]*<frame [^>]*type=\"normal\"[^>]*>.*?</frame>\n", text, re.S))
    head, tail = text[: frames[0].start()], text[frames[-1].end() :]
    bodies = [m.group(0).split(">", 1)[1] for m in frames]
    total = int(minutes * 60 * RATE_HZ)
    step_ms = 1000.0 / RATE_HZ
    with open(path, "w", encoding="utf-8") as out:
        out.write(head)
        for n in range(total):
            out.write(f'\t\t\t<frame time="{n * step_ms:.3f}" index="{n}" type="normal">')
            out.write(bodies[n % len(bodies)])
        out.write(tail)
    return total


def timings(function, path: Path, repeats: int) -> np.ndarray:
    function(path)  # warm the page cache and imports
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        function(path)
        out.append(time.perf_counter() - t0)
    return np.asarray(out)


def speed(label: str, path: Path, repeats: int) -> None:
    take = read_mvnx(path)
    frames = take.num_frames
    size_mb = path.stat().st_size / 1e6
    print(f"\n{label}: {path.name}, {frames} frames at {take.frame_rate:g} Hz, {size_mb:.2f} MB")
    print(f"  fields: {', '.join(take.fields())}")
    columns = ("median ms", "p99 ms", "frames/s", "p99 fr/s", "MB/s", "vs reference")
    widths = (10, 9, 10, 10, 7, 12)
    print(f"  {'':<12s} " + " ".join(f"{c:>{w}s}" for c, w in zip(columns, widths, strict=True)))
    results = {
        "reference": timings(read_mvnx_reference, path, repeats),
        "ET.parse": timings(ET.parse, path, repeats),
        "read_mvnx": timings(read_mvnx, path, repeats),
    }
    baseline = float(np.median(results["reference"]))
    for name, t in results.items():
        median, p99 = float(np.median(t)), float(np.percentile(t, 99))
        print(
            f"  {name:<12s} {median * 1e3:10.2f} {p99 * 1e3:9.2f} {frames / median:10,.0f}"
            f" {frames / p99:10,.0f} {size_mb / median:7.1f} {baseline / median:11.2f}x"
        )


_MEMORY_PROBE = """
import resource, sys, time
sys.path.insert(0, sys.argv[3])
from nao_imitation_env.human.mvnx import read_mvnx
from mvnx_reference import read_mvnx_reference
reader = read_mvnx if sys.argv[1] == "read_mvnx" else read_mvnx_reference
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
take = reader(sys.argv[2])
seconds = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
arrays = sum(getattr(take, f).nbytes for f in take.fields()) + take.times.nbytes
print(take.num_frames, before * 1024, peak * 1024, arrays, seconds)
"""


def memory(reader: str, path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-c", _MEMORY_PROBE, reader, str(path), str(Path(__file__).parent)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    frames, before, peak, arrays = (int(v) for v in out[:4])
    seconds = float(out[4])
    grown = peak - before
    print(
        f"  {reader:<10s} {frames:>9,d} frames, {path.stat().st_size / 1e9:6.2f} GB of XML:"
        f" {seconds:6.1f} s ({frames / seconds:,.0f} frames/s), output arrays"
        f" {arrays / 1e9:.3f} GB, peak RSS growth {grown / 1e9:.3f} GB"
        f" = {grown / arrays:.2f}x the arrays"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20, help="parses per measurement")
    parser.add_argument("--long-minutes", type=float, default=60.0, help="long take, minutes")
    parser.add_argument(
        "--reference-minutes", type=float, default=5.0, help="long take for the reference reader"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        full = write_full_body_240hz(Path(tmp) / f"{MOTION}_240hz.mvnx")
        speed("240 Hz full-body take", full, args.repeats)
        real = sorted(takes_dir().glob("*.mvnx"), key=lambda p: p.stat().st_size)
        if real:
            speed("largest real take", real[-1], args.repeats)
        else:
            print(f"no real takes in {takes_dir()} (set NAO_IMITATION_TAKES)")
        print("\npeak memory (fresh subprocess, ru_maxrss)")
        runs = (
            ("reference", args.reference_minutes),
            ("read_mvnx", args.reference_minutes),
            ("read_mvnx", args.long_minutes),
        )
        for reader, minutes in runs:
            long_path = Path(tmp) / f"long_{minutes:g}min.mvnx"
            if not long_path.exists():
                write_long(full, long_path, minutes)
            memory(reader, long_path)


if __name__ == "__main__":
    main()
