"""Start-up time of the ``dearllava`` command: each command line run in a fresh interpreter.

Times ``dearllava --help`` and ``dearllava results|train|model|navigate|data --help`` (the median
wall and CPU seconds of N runs each, as ``python -m dearllava.cli.main ...`` with this interpreter)
and reports whether torch was imported. Wall time depends on the machine's load; CPU time less so.

    python benchmarks/bench_cli_startup.py [--runs 5] [--out startup.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

COMMANDS = (("--help",), ("results", "--help"), ("train", "--help"), ("model", "--help"), ("navigate", "--help"),
            ("data", "--help"))

# main() then: was torch imported? (help exits through SystemExit, which still runs the finally)
_PROBE = ("import sys\nfrom dearllava.cli.main import main\n"
          "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
          "finally:\n    print('TORCH_IMPORTED=%s' % ('torch' in sys.modules), file=sys.stderr)\n")


def time_once(argv: tuple[str, ...]) -> tuple[float, float, bool]:
    """``(wall_s, cpu_s, torch_imported)`` of one ``dearllava ARGV`` in a fresh interpreter."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    tic = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _PROBE, *argv], check=False, capture_output=True, text=True,
                          env={**os.environ, "OMP_NUM_THREADS": "1"})
    wall = time.perf_counter() - tic
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if "TORCH_IMPORTED=" not in proc.stderr:
        raise SystemExit(f"dearllava {' '.join(argv)} failed (rc {proc.returncode}):\n{proc.stderr}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu, "TORCH_IMPORTED=True" in proc.stderr


def bench(runs: int) -> dict:
    out = {}
    for argv in COMMANDS:
        samples = [time_once(argv) for _ in range(runs)]
        out["dearllava " + " ".join(argv)] = {
            "wall_s_median": round(statistics.median(s[0] for s in samples), 3),
            "cpu_s_median": round(statistics.median(s[1] for s in samples), 3),
            "torch_imported": any(s[2] for s in samples),
            "runs": runs,
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="runs per command (the median is reported)")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = ap.parse_args()
    res = {"python": sys.version.split()[0], "load_average": os.getloadavg(), "commands": bench(args.runs)}
    for cmd, r in res["commands"].items():
        print(f"{cmd:<28} wall {r['wall_s_median']:6.2f} s  cpu {r['cpu_s_median']:6.2f} s  "
              f"torch {'yes' if r['torch_imported'] else 'no'}")
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
