"""``dearllava`` entry point. Each subcommand module exposes ``COMMAND`` (its name), ``HELP`` (its
one-line help) and ``register(subparsers)``, which adds the full subparser with that name and help.

A start registers only the chosen command fully (:func:`main`); the others are listed by name and
``HELP`` alone, so ``dearllava --help`` or a light command does not import torch. That is why the
subcommand modules import nothing heavy at module level (their ``register`` and run functions do).
:func:`build_parser` registers every command (the complete parser, for tests and tools).

Library errors (:class:`dearllava.errors.DearLlavaError`, missing files) become one readable line on
stderr and exit code 2; Ctrl-C exits with 130.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

# Subcommand modules, in the order they appear in --help. Each must exist and import lightly, without
# torch or the optional dependencies (a command imports those when it registers or runs, and reports a
# missing one then); every start imports all of them (for COMMAND and HELP), so an entry that does not
# exist (a misspelt name) or lacks COMMAND, HELP or register() fails every start with ImportError.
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


def _subcommand_module(name: str):
    """Import the subcommand module ``name`` (light) and check that it has COMMAND, HELP and register."""
    try:
        module = importlib.import_module(name)
    except ModuleNotFoundError as exc:
        if exc.name and (name == exc.name or name.startswith(exc.name + ".")):  # the listed module is missing
            raise ImportError(f"dearllava: subcommand module {name!r} (cli/main.py SUBCOMMAND_MODULES) "
                              "does not exist") from exc
        raise
    missing = [what for what, ok in (("register(subparsers)", callable(getattr(module, "register", None))),
                                     ("COMMAND string", isinstance(getattr(module, "COMMAND", None), str)),
                                     ("HELP string", isinstance(getattr(module, "HELP", None), str))) if not ok]
    if missing:
        raise ImportError(f"dearllava: subcommand module {name!r} has no {', '.join(missing)}")
    return module


def _build(full) -> argparse.ArgumentParser:
    """The parser with the commands for which ``full(command)`` is true registered in full, the others
    as stubs (name and one-line help: the same top-level ``--help``)."""
    parser = argparse.ArgumentParser(
        prog="dearllava",
        description="Depth-aware vision-language agent for closed-loop robot navigation.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in [_subcommand_module(name) for name in SUBCOMMAND_MODULES]:
        if full(module.COMMAND):
            module.register(sub)
        else:
            sub.add_parser(module.COMMAND, help=module.HELP)
    return parser


def build_parser() -> argparse.ArgumentParser:
    """The complete parser: every subcommand registered in full."""
    return _build(lambda command: True)


def chosen_command(argv: list[str]) -> str | None:
    """The command an argument list selects: its first token that is not a top-level option
    (``-v``/``--verbose``, ``-h``; none takes a value), or the token after ``--``; None if none."""
    for i, token in enumerate(argv):
        if token == "--":
            return argv[i + 1] if i + 1 < len(argv) else None
        if not token.startswith("-") or token == "-":
            return token
    return None


def main(argv: list[str] | None = None) -> int:
    from dearllava.errors import DearLlavaError

    if argv is None:
        argv = sys.argv[1:]
    command = chosen_command(argv)
    parser = _build(lambda name: name == command)  # only the chosen command's options are built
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
