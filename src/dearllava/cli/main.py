"""``dearllava`` entry point. Each subcommand module exposes ``register(subparsers)``.

Library errors (:class:`dearllava.errors.DearLlavaError`, missing files) become one readable line on
stderr and exit code 2; Ctrl-C exits with 130.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

# Subcommand modules, in the order they appear in --help. Each must exist and import without the
# optional dependencies (a command imports those when it runs and reports a missing one then); an
# entry that does not exist (a misspelt name) or has no register() fails every start with ImportError.
SUBCOMMAND_MODULES = [
    "dearllava.cli.demo",
    "dearllava.cli.navigate",
    "dearllava.cli.grounding",
    "dearllava.cli.data",
    "dearllava.cli.collect",
    "dearllava.cli.world",
    "dearllava.cli.train",
    "dearllava.cli.eval",
    "dearllava.cli.loss_gap",
    "dearllava.cli.model",
    "dearllava.cli.results",
    "dearllava.cli.robot",
    "dearllava.cli.replay",
    "dearllava.cli.console",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dearllava",
        description="Depth-aware vision-language agent for closed-loop robot navigation.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and (name == exc.name or name.startswith(exc.name + ".")):  # the listed module is missing
                raise ImportError(f"dearllava: subcommand module {name!r} (cli/main.py SUBCOMMAND_MODULES) "
                                  "does not exist") from exc
            raise
        if not callable(getattr(module, "register", None)):
            raise ImportError(f"dearllava: subcommand module {name!r} has no register(subparsers)")
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    from dearllava.errors import DearLlavaError

    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 1
    try:
        rc = args.func(args)
    except KeyboardInterrupt:
        print("dearllava: interrupted", file=sys.stderr)
        return 130
    except (DearLlavaError, FileNotFoundError, NotADirectoryError, IsADirectoryError) as exc:
        print(f"dearllava {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
