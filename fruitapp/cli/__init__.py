"""The ``fruitapp`` command line: one module per group of subcommands, each parser beside its handler.
``fruitapp SUBCOMMAND --help`` explains each subcommand; package errors become one line and exit 2.

Modules: options, count, models, synth, results, export, serve, __main__.
"""

from __future__ import annotations

import argparse
import logging
import sys

from .. import __version__
from ..core.errors import FruitappError
from ..core.printable import PrintableFormatter, printable
from . import count, export, models, results, serve, synth
from .options import EXIT_ERROR, EXIT_INTERRUPTED

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fruitapp",
        description="Count fruit per tree in orchard video: FCN segmentation, KLT + Kalman tracking, "
                    "structure-from-motion correction (Liu et al., Robust Fruit Counting).",
        epilog="Data layout: a dataset is a folder with one subfolder per tree, each holding frames/ "
               "(images) or one video, an optional camera.json, and an optional ground_truth.csv "
               "(tree,count) at the top. See README.md.")
    parser.add_argument("--version", action="version", version=f"fruitapp {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bars, only errors")
    common.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    for group in (count, models, synth, results, export, serve):
        group.add_parsers(sub, common)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    shown = logging.StreamHandler()  # names in log lines as in messages: one line, no control character
    shown.setFormatter(PrintableFormatter("%(levelname)s %(name)s: %(message)s"))
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING if args.quiet else logging.INFO,
                        handlers=[shown])
    try:
        return args.func(args)
    except (FruitappError, OSError) as exc:
        # a name or a path in the message may come from a crafted file: escaped, and one line
        print(f"fruitapp {args.command}: error: {printable(exc)}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"fruitapp {args.command}: interrupted; finished stages are cached, run the same command to resume.",
              file=sys.stderr)
        return EXIT_INTERRUPTED
