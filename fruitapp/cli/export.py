"""`fruitapp export`: a counted run's report, counts.csv, XLSX, GeoJSON or MOTChallenge tracks, without a
browser (views.exports: the same writers as the dashboard's Export)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..core.config import PipelineConfig
from ..run.runfolder import RunFolder
from ..views.exports import WRITERS, export_run
from .options import add_threshold_options, config_from_args


def cmd_export(args: argparse.Namespace) -> int:
    config = config_from_args(args, RunFolder(args.run).read_config(default=PipelineConfig()))
    out = export_run(args.run, args.format, args.out, config.correct, config.harvest)
    if not args.quiet:
        print(f"{WRITERS[args.format].words} -> {out}")
    return 0


def add_parsers(sub, common) -> None:
    formats = "; ".join(f"{w.name}: {w.words}" for w in WRITERS.values())
    p = sub.add_parser("export", parents=[common], help="write a counted run's report, CSV, XLSX, GeoJSON or MOT tracks",
                       description="Write one export of RUN at its own counting rules (or the rules given here; the "
                                   f"run folder is not changed) to OUT. Formats: {formats}. The MOT export is a "
                                   "folder with one TREE.txt per tree.")
    p.add_argument("run", type=Path, metavar="RUN")
    p.add_argument("--format", required=True, choices=list(WRITERS), help="what to write")
    p.add_argument("--out", required=True, type=Path, metavar="PATH", help="the file (the folder for mot) to write")
    add_threshold_options(p)
    p.set_defaults(func=cmd_export)
