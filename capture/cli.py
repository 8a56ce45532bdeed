"""The `wirescan` command.

Subcommands are found through the ``wirescan.commands`` entry-point group:
each part of wirescan registers its own, so this module never imports
``process`` or ``sim``. An entry point is a function ``register(subparsers)``
that adds a parser and sets ``func`` (taking the parsed args, returning an exit
code) as its default.

Entry points are loaded when used: ``wirescan capture ...`` loads only
capture's, so the drone's base install (no scipy, no pycolmap) runs every
command it has. A command whose part needs an extra that is not installed
(``wirescan process`` on the companion computer) says in one line which extra
to install; ``wirescan --help`` lists it as not installed.

Errors the user caused (:class:`WirescanError`) become one line on stderr and
a non-zero exit code; a traceback is printed only with ``--debug``.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, entry_points, requires

from .errors import WirescanError

ENTRY_POINT_GROUP = "wirescan.commands"
EXIT_INTERNAL = 70
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """An argument mistake is one line (and the exit code 2), not a usage dump."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


class MissingExtraError(WirescanError):
    """A command needs a package of an extra that this install does not have."""


def extra_providing(module: str) -> str | None:
    """Which of wirescan's extras lists the distribution that provides ``module``.

    Read from the installed package's own metadata (pyproject's optional
    dependencies), so the advice never drifts from what ``pip`` would install.
    """
    wanted = module.split(".")[0].lower().replace("-", "_")
    try:
        reqs = requires("wirescan") or []
    except PackageNotFoundError:
        return None
    for req in reqs:
        name = re.split(r"[\s;<>=!~\[(]", req, maxsplit=1)[0].lower().replace("-", "_")
        extra = re.search(r"extra\s*==\s*[\"']([^\"']+)[\"']", req)
        if extra and name == wanted:
            return extra.group(1)
    return None


def missing_extra_message(command: str, exc: ModuleNotFoundError) -> str:
    module = exc.name or str(exc)
    extra = extra_providing(module)
    if extra is None:
        return f"'{command}' cannot run here: Python module {module!r} is not installed"
    return (f"'{command}' needs the '{extra}' extra, which this install lacks (no module "
            f"{module!r}): pip install 'wirescan[{extra}]'")


def _requested_command(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line (global options take no values)."""
    for arg in argv:
        if arg == "--":
            return None
        if not arg.startswith("-"):
            return arg
    return None


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser, with only the subcommand that ``argv`` names loaded (all of them
    for ``--help`` or an unknown name)."""
    parser = _Parser(
        prog="wirescan",
        description="Measure overhead power lines in 3D from a handful of photos.",
    )
    parser.add_argument("--debug", action="store_true", help="full tracebacks and debug logs")
    parser.add_argument("-v", "--verbose", action="store_true", help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    eps = sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name)
    wanted = _requested_command(sys.argv[1:] if argv is None else argv)
    chosen = [ep for ep in eps if ep.name == wanted] or eps
    for ep in chosen:
        try:
            register = ep.load()
        except ModuleNotFoundError as exc:
            if len(chosen) == 1:
                raise MissingExtraError(missing_extra_message(ep.name, exc)) from exc
            extra = extra_providing(exc.name or "")
            hint = f"pip install 'wirescan[{extra}]'" if extra else f"needs {exc.name}"
            sub.add_parser(ep.name, help=f"(not installed here: {hint})")
            continue
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = build_parser(argv)
    except MissingExtraError as exc:
        print(f"wirescan: error: {exc}", file=sys.stderr)
        return exc.exit_code
    args = parser.parse_args(argv)
    level = logging.DEBUG if args.debug else logging.INFO if args.verbose else logging.WARNING
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except WirescanError as exc:
        if args.debug:
            raise
        print(f"wirescan: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except ModuleNotFoundError as exc:  # a part of the command needs an extra not installed
        if args.debug:
            raise
        print(f"wirescan: error: {missing_extra_message(args.command, exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("wirescan: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        return 0
    except Exception as exc:  # a bug: still one line, unless asked for the traceback
        if args.debug:
            raise
        print(f"wirescan: internal error: {type(exc).__name__}: {exc} "
              "(run with --debug for the traceback)", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
