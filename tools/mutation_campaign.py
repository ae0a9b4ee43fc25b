#!/usr/bin/env python3
"""Mutated copies of the embedded sample through the CLI, each run bounded in time and memory.

    python3 tools/mutation_campaign.py [--count 10000] [--seed 1] [--timeout 5] [--memory-gb 4]
                                       [--bin target/release/shapecomp] [--keep DIR]

Each copy of tests/data/sample/passes.exr gets 1-6 mutations (a byte XORed, a 32-bit field set
to 0, 1, -1, 2^31-1, 65535 or 100000, a cut, 4 bytes inserted or up to 16 deleted), half of them
in the first 16 KB (the header and the offset table), and goes through `shapecomp info FILE` and
`shapecomp recomposite FILE --modified tests/data/sample/bumped.exr -o OUT`, each under a
wall-clock limit (--timeout seconds) and an address-space limit (--memory-gb, RLIMIT_AS).
Outcomes per command: ok, clean error (exit status 1 with exactly one line on stderr), abort
(killed by a signal: SIGABRT on a failed allocation, SIGSEGV...), panic (a Rust panic message),
timeout, or other (any other status or stderr). Prints the table, the distinct error messages'
count and the slowest runs; exits 1 unless every run is ok or a clean error. Standard library
only; the release CLI must be built (cargo build --release --bin shapecomp). --keep DIR keeps
the files of the runs that were not ok or clean.
"""

import argparse
import collections
import os
import random
import resource
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SAMPLE = os.path.join(ROOT, "tests", "data", "sample")
INTERESTING = [0, 1, 0xFFFFFFFF, 0x7FFFFFFF, 65535, 100000]


def mutate(data: bytearray, rng: random.Random) -> bytearray:
    for _ in range(rng.randint(1, 6)):
        if not data:
            break
        region = min(16384, len(data)) if rng.random() < 0.5 else len(data)
        at = rng.randrange(region)
        kind = rng.randrange(5)
        if kind == 0:
            data[at] ^= rng.randint(1, 255)
        elif kind == 1:
            at = min(at, max(0, len(data) - 4))
            word = struct.pack("<I", rng.choice(INTERESTING))
            data[at:at + 4] = word[: len(data) - at]
        elif kind == 2:
            del data[at:]
        elif kind == 3:
            data[at:at] = bytes(rng.randrange(256) for _ in range(4))
        else:
            del data[at:at + rng.randint(1, 16)]
    return data


def limit(memory_bytes: int):
    def apply():
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    return apply


def run(cmd, timeout, memory_bytes):
    start = time.monotonic()
    try:
        p = subprocess.run(cmd, capture_output=True, timeout=timeout, preexec_fn=limit(memory_bytes))
    except subprocess.TimeoutExpired:
        return "timeout", time.monotonic() - start, ""
    took = time.monotonic() - start
    err = p.stderr.decode("utf-8", "replace")
    lines = [line for line in err.splitlines() if line.strip()]
    if "panicked" in err:
        return "panic", took, err
    if p.returncode < 0:
        return f"abort ({signal.Signals(-p.returncode).name})", took, err
    if p.returncode == 0:
        return "ok", took, ""
    # The CLI prints notes (`shapecomp: note: ...`) before its one error line.
    errors = [line for line in lines if not line.startswith("shapecomp: note:")]
    if p.returncode == 1 and len(errors) == 1:
        return "clean error", took, errors[0]
    return "other", took, err


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=10000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--timeout", type=float, default=5.0)
    ap.add_argument("--memory-gb", type=float, default=4.0)
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "shapecomp"))
    ap.add_argument("--keep", default=None)
    a = ap.parse_args()
    if not os.access(a.bin, os.X_OK):
        sys.exit(f"{a.bin} is not built: cargo build --release --bin shapecomp")
    rng = random.Random(a.seed)
    original = open(os.path.join(SAMPLE, "passes.exr"), "rb").read()
    bumped = os.path.join(SAMPLE, "bumped.exr")
    memory = int(a.memory_gb * (1 << 30))
    outcomes = {"info": collections.Counter(), "recomposite": collections.Counter()}
    messages = set()
    slowest = []
    bad = []
    work = tempfile.mkdtemp(prefix="shapecomp-campaign-")
    t0 = time.monotonic()
    try:
        for k in range(a.count):
            path = os.path.join(work, "m.exr")
            with open(path, "wb") as f:
                f.write(mutate(bytearray(original), rng))
            for name, cmd in (
                ("info", [a.bin, "info", path]),
                ("recomposite", [a.bin, "recomposite", path, "--modified", bumped, "-o", os.path.join(work, "out.exr")]),
            ):
                outcome, took, detail = run(cmd, a.timeout, memory)
                outcomes[name][outcome] += 1
                slowest.append((took, k, name))
                if outcome == "clean error":
                    messages.add(detail.replace(path, "FILE"))
                elif outcome != "ok":
                    bad.append((k, name, outcome, detail[:300]))
                    if a.keep:
                        os.makedirs(a.keep, exist_ok=True)
                        shutil.copy(path, os.path.join(a.keep, f"{k:05d}.exr"))
            if (k + 1) % 500 == 0:
                print(f"[campaign] {k + 1}/{a.count} files, {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    kinds = sorted(set(outcomes["info"]) | set(outcomes["recomposite"]))
    print(f"{a.count} mutated copies of the sample (seed {a.seed}), each run limited to {a.timeout:g} s and "
          f"{a.memory_gb:g} GB of address space; {time.monotonic() - t0:.0f} s in all.\n")
    print("| command | " + " | ".join(kinds) + " |")
    print("| --- |" + " ---: |" * len(kinds))
    for name, c in outcomes.items():
        print(f"| {name} | " + " | ".join(str(c[k]) for k in kinds) + " |")
    slowest.sort(reverse=True)
    print(f"\n{len(messages)} distinct error messages; slowest runs: "
          + ", ".join(f"{t:.2f} s ({n} #{k})" for t, k, n in slowest[:5]))
    for k, name, outcome, detail in bad[:20]:
        print(f"- #{k} {name}: {outcome}: {detail!r}")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
