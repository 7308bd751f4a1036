"""MVNX parse speed (frames/s) of ``read_mvnx``, against baselines measured in the same run.

For a real take (the largest in NAO_IMITATION_TAKES or ../shared/mocap) and a synthetic take
(the largest in mocap/demo), times repeated parses of the whole file and compares with:

- ``ET.parse``: the standard library building the whole element tree, no numbers converted
  (what a naive reader does before it even starts on the values);
- ``iterparse+clear``: a streaming pass over the same file that converts nothing, the floor
  of any streaming reader built on the standard library;
- ``ET.parse+convert``: a naive reader: the whole tree, then ``np.fromstring`` of the same
  per-frame elements ``read_mvnx`` converts (no checks). ``read_mvnx`` should cost about this
  while holding one frame of XML instead of the whole tree.

Run: ``python benchmarks/bench_mvnx.py [--repeats N]``. Prints median and p99 time per parse,
the corresponding frames/s, and the ratio of each time to ``ET.parse``'s median.
"""

from __future__ import annotations

import argparse
import os
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from nao_imitation_env.human.mvnx import read_mvnx

ROOT = Path(__file__).resolve().parents[1]


def takes_dir() -> Path:
    return Path(os.environ.get("NAO_IMITATION_TAKES", ROOT.parent / "shared" / "mocap"))


def iterparse_clear(path: Path) -> None:
    for _, elem in ET.iterparse(path):
        if elem.tag.endswith("}frame"):
            elem.clear()


_CONVERTED = {
    "orientation", "position", "velocity", "acceleration", "angularVelocity",
    "angularAcceleration", "jointAngle", "jointAngleXZY", "centerOfMass", "footContacts",
}  # fmt: skip


def parse_and_convert(path: Path) -> list[np.ndarray]:
    out = []
    for frame in ET.parse(path).getroot().iter("{http://www.xsens.com/mvn/mvnx}frame"):
        for child in frame:
            if child.tag.rpartition("}")[2] in _CONVERTED:
                out.append(np.fromstring(child.text, sep=" "))
    return out


def timings(function, path: Path, repeats: int) -> np.ndarray:
    function(path)  # warm the page cache and imports
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        function(path)
        out.append(time.perf_counter() - t0)
    return np.asarray(out)


def report(label: str, path: Path, repeats: int) -> None:
    take = read_mvnx(path)
    frames = take.num_frames
    size_mb = path.stat().st_size / 1e6
    print(f"\n{label}: {path.name}, {frames} frames, {size_mb:.2f} MB, fields {take.fields()}")
    columns = ("median ms", "p99 ms", "frames/s", "p99 fr/s", "MB/s", "vs ET.parse")
    widths = (10, 9, 10, 10, 7, 11)
    print(f"  {'':<18s} " + " ".join(f"{c:>{w}s}" for c, w in zip(columns, widths, strict=True)))
    results = {
        "ET.parse": timings(ET.parse, path, repeats),
        "iterparse+clear": timings(iterparse_clear, path, repeats),
        "ET.parse+convert": timings(parse_and_convert, path, repeats),
        "read_mvnx": timings(read_mvnx, path, repeats),
    }
    baseline = float(np.median(results["ET.parse"]))
    for name, t in results.items():
        median, p99 = float(np.median(t)), float(np.percentile(t, 99))
        print(
            f"  {name:<18s} {median * 1e3:10.2f} {p99 * 1e3:9.2f} {frames / median:10,.0f}"
            f" {frames / p99:10,.0f} {size_mb / median:7.1f} {median / baseline:10.2f}x"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="parses per measurement")
    args = parser.parse_args()
    real = sorted(takes_dir().glob("*.mvnx"), key=lambda p: p.stat().st_size)
    synthetic = sorted((ROOT / "mocap" / "demo").glob("*.mvnx"), key=lambda p: p.stat().st_size)
    if real:
        report("real take", real[-1], args.repeats)
    else:
        print(f"no real takes in {takes_dir()} (set NAO_IMITATION_TAKES)")
    if synthetic:
        report("synthetic take", synthetic[-1], args.repeats)


if __name__ == "__main__":
    main()
