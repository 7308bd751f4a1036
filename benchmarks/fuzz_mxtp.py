"""Fuzz the MXTP decoder and the MVN listener with a million hostile datagrams.

Three runs on a real take (the largest in NAO_IMITATION_TAKES or ../shared/mocap), each
``--datagrams`` long (default 1,000,000), pieces in benchmarks/mxtp_fuzz.py:

1. decoder: mutated datagrams of every type and random bytes through ``mxtp.decode``: each
   decodes to finite, well-shaped arrays or raises ``MxtpError``; nothing else;
2. assembler: the take's stream with 20 % loss, duplication, reordering and split samples, about
   30 % hostile datagrams mixed in, through a bare ``StreamAssembler`` (its exceptions surface);
3. listener: the same kind of stream over UDP on loopback to a live ``MvnListener``.

In 2 and 3 every published frame must be exactly the take's pose of its sample counter (or, for a
counter a hostile datagram carried, exactly one of the take's poses), joint angles and CoM
likewise, and the listener's exclusive counters must add up to the datagrams received.

Run: ``python benchmarks/fuzz_mxtp.py [--datagrams N] [--seed S]``. Prints the outcome counts,
the time per datagram, and the listener's counters.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from mxtp_fuzz import fuzz_assembler, fuzz_decoder, fuzz_listener  # noqa: E402

from nao_imitation_env.human.mvnx import read_mvnx  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def takes_dir() -> Path:
    return Path(os.environ.get("NAO_IMITATION_TAKES", ROOT.parent / "shared" / "mocap"))


def show(name: str, count: int, seconds: float, outcome) -> None:
    print(f"\n{name}: {count:,} datagrams in {seconds:.1f} s ({seconds / count * 1e6:.1f} us each)")
    fields = {k: v for k, v in dataclasses.asdict(outcome).items() if k != "last_error"}
    print("  " + ", ".join(f"{k} {v:,}" for k, v in fields.items()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--datagrams", type=int, default=1_000_000, help="datagrams per run")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    takes = sorted(takes_dir().glob("*.mvnx"), key=lambda p: p.stat().st_size)
    if not takes:
        sys.exit(f"no real takes in {takes_dir()} (set NAO_IMITATION_TAKES)")
    take = read_mvnx(takes[-1])
    print(f"take {takes[-1].name}: {take.num_frames} frames; seed {args.seed}")
    for name, run in (
        ("decoder", fuzz_decoder),
        ("assembler (in process)", fuzz_assembler),
        ("listener (UDP loopback)", fuzz_listener),
    ):
        t0 = time.perf_counter()
        outcome = run(take, args.seed, args.datagrams)
        show(name, args.datagrams, time.perf_counter() - t0, outcome)
    print("\nno exception but MxtpError, no wrong pose published, counters add up")


if __name__ == "__main__":
    main()
