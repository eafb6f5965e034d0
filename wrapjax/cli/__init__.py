"""Command-line entry point `wrapjax` (also `python -m wrapjax`).

Each sub-command lives in its own module `wrapjax/cli/<name>.py` exposing
`add_parser(subparsers)` (which registers the sub-command and sets `func` to its runner).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

_SUBCOMMANDS = ("paper", "rollout", "workspace", "design")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available sub-command."""
    parser = argparse.ArgumentParser(
        prog="wrapjax",
        description="Kinematics of cable robots whose cables wrap around their links.",
    )
    parser.add_argument(
        "--float32", action="store_true", help="compute in float32 (default: float64)"
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _SUBCOMMANDS:
        try:
            mod = importlib.import_module(f"wrapjax.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"wrapjax.cli.{name}":
                raise
            continue
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs the CLI; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    os.environ.setdefault("MPLBACKEND", "Agg")  # files only, no windows
    import jax

    jax.config.update("jax_enable_x64", not args.float32)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"wrapjax {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
