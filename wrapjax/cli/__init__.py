"""Command-line entry point `wrapjax` (also `python -m wrapjax`).

Each sub-command lives in its own module `wrapjax/cli/<name>.py` exposing
`add_parser(subparsers)` (which registers the sub-command and sets `func` to its runner).

Shared behaviour, for every sub-command (`main`):

* an option that takes one value keeps a value that starts with `-` and a digit
  (`--a0 -180:180:73`, `--tilt -30`, `--a2 -1,0,1`), as with `--a0=-180:180:73`;
* `--float32` is accepted before or after the sub-command;
* `--compile-cache DIR` (before or after the sub-command; default: the ``WRAPJAX_COMPILE_CACHE``
  environment variable, else off) keeps JAX's compiled programs in DIR, so that a later run
  of the same command loads them instead of compiling (`wrapjax.enable_compile_cache`);
* a closed output pipe (`wrapjax rollout ... | head`) ends the command quietly (exit 0);
* a bad input (ValueError) or an unreadable path (a folder given as a file, no permission,
  ...) is one line on stderr, `wrapjax COMMAND: error: ...`, naming the path; exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import sys

_SUBCOMMANDS = ("paper", "rollout", "workspace", "design", "pose", "tendons")

_COMPILE_CACHE_HELP = (
    "keep JAX's compiled programs in DIR (created if needed) and load them from there in later "
    "runs instead of compiling (default: $WRAPJAX_COMPILE_CACHE, else no cache)"
)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available sub-command."""
    parser = argparse.ArgumentParser(
        prog="wrapjax",
        description="Kinematics of cable robots whose cables wrap around their links.",
    )
    parser.add_argument(
        "--float32", action="store_true", help="compute in float32 (default: float64)"
    )
    parser.add_argument("--compile-cache", metavar="DIR", default=None, help=_COMPILE_CACHE_HELP)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _SUBCOMMANDS:
        try:
            mod = importlib.import_module(f"wrapjax.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"wrapjax.cli.{name}":
                raise
            continue
        mod.add_parser(sub)
    for p in sub.choices.values():
        if "--float32" not in p._option_string_actions:
            # SUPPRESS: absent after the sub-command keeps the value given before it.
            p.add_argument(
                "--float32",
                action="store_true",
                default=argparse.SUPPRESS,
                help="compute in float32 (also accepted before the sub-command)",
            )
        if "--compile-cache" not in p._option_string_actions:
            p.add_argument(
                "--compile-cache",
                metavar="DIR",
                default=argparse.SUPPRESS,
                help=_COMPILE_CACHE_HELP + " (also accepted before the sub-command)",
            )
    return parser


# A value that argparse would take for an option: a negative number, range or list.
_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d|inf|nan)", re.IGNORECASE)


def _one_value_options(parser: argparse.ArgumentParser) -> set[str]:
    """The option strings of `parser` that take exactly one (or an optional) value."""
    return {
        s
        for a in parser._actions
        if a.option_strings and a.nargs in (None, "?")
        for s in a.option_strings
    }


def _subparsers(parser: argparse.ArgumentParser) -> dict:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def keep_negative_values(parser: argparse.ArgumentParser, argv: list[str]) -> list[str]:
    """Rewrites `--opt -180:180:73` as `--opt=-180:180:73` for options that take one value.

    argparse reads a token that starts with `-` as an option unless it is a plain negative
    number, so `--a0 -180:180:73` (a range) failed with "expected one argument". The options
    are looked up in the root parser until the sub-command's name, then in the sub-command's
    parser; everything after `--` is left alone.
    """
    subs = _subparsers(parser)
    opts = _one_value_options(parser)
    in_sub = False
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok == "--":
            out.extend(argv[i:])
            break
        if not in_sub and tok in subs:
            in_sub = True
            opts = _one_value_options(subs[tok])
        elif tok in opts and i + 1 < len(argv) and _NEGATIVE_VALUE.match(argv[i + 1]):
            out.append(f"{tok}={argv[i + 1]}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parses a command line (default `sys.argv[1:]`) as `main` does."""
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    return parser.parse_args(keep_negative_values(parser, argv))


def _quiet_broken_pipe() -> None:
    """Points stdout at /dev/null so that the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # no real file descriptor (captured)
        pass


def _compile_cache(args: argparse.Namespace) -> None:
    """Switches JAX's persistent compilation cache on where --compile-cache or
    WRAPJAX_COMPILE_CACHE names a folder (the option wins; an empty value: off)."""
    from wrapjax._src.compile_cache import compile_cache_from_env, enable_compile_cache

    if args.compile_cache is None:
        compile_cache_from_env()
    elif args.compile_cache.strip():
        enable_compile_cache(args.compile_cache)


def main(argv: list[str] | None = None) -> int:
    """Runs the CLI; returns the process exit code."""
    args = parse_args(argv)
    if args.command is None:
        build_parser().print_help()
        return 2
    os.environ.setdefault("MPLBACKEND", "Agg")  # files only, no windows
    import jax

    jax.config.update("jax_enable_x64", not args.float32)
    try:
        _compile_cache(args)
        code = int(args.func(args) or 0)
        sys.stdout.flush()
        return code
    except BrokenPipeError:  # the reader went away (`| head`): nothing left to say
        _quiet_broken_pipe()
        return 0
    except ValueError as exc:
        print(f"wrapjax {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a folder given as a file, no permission, ...
        what = f"{exc.filename}: {exc.strerror}" if exc.filename and exc.strerror else exc
        print(f"wrapjax {args.command}: error: {what}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
