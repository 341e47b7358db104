"""``dearllava results``: regenerate docs/RESULTS.md (tables + plots) from saved run outputs."""

from __future__ import annotations

import argparse
from pathlib import Path

COMMAND = "results"
HELP = "write the results tables (Markdown) from saved run outputs"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(COMMAND, help=HELP,
                       description="Regenerate docs/RESULTS.md from RUNS/eval and RUNS/train (see docs/REPRODUCE.md).")
    p.add_argument("--runs", type=Path, default=Path("runs/cpu"), help="runs folder (default runs/cpu)")
    p.add_argument("--out", type=Path, default=Path("docs/RESULTS.md"), help="Markdown file to write")
    p.add_argument("--figures", type=Path, default=Path("docs/results"),
                   help="folder the bird's-eye PNGs are copied to (default docs/results)")
    p.add_argument("--notes", type=Path, default=Path("docs/results_notes.md"),
                   help="hand-written analysis inserted after the targets (default docs/results_notes.md)")
    p.set_defaults(func=run)


def run(args) -> int:
    from dearllava.eval.tables import write_results

    cmd = f"dearllava results --runs {args.runs} --out {args.out} --figures {args.figures}"
    write_results(args.runs, args.out, args.figures, command=cmd, notes=args.notes)
    print(f"wrote {args.out}")
    return 0
