"""What the subcommands share: the counting-rule and yield flags (named after the config's fields),
the config they build, progress bars, warnings, exit codes."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from ..core.config import PAPER_TRACK_AGE_FRACTION, CorrectConfig, HarvestConfig, PipelineConfig, preset

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130


def track_age_arg(text: str) -> int | None:
    if text.strip().lower() == "auto":
        return None
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number or 'auto', got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_threshold_options(p: argparse.ArgumentParser) -> None:
    """The counting rules and yield settings as flags; each flag's dest is its CorrectConfig or HarvestConfig
    field, so config_from_args needs no list of its own."""
    d = CorrectConfig()  # the help quotes the one source of the defaults
    g = p.add_argument_group("count thresholds (applied from cache, cheap to change)")
    g.add_argument("--track-age", type=track_age_arg, metavar="N|auto", default=argparse.SUPPRESS,
                   help="count a lost track if it was seen in at least N frames; auto (default) = "
                        "--track-age-fraction of the frames a fruit stays in view")
    g.add_argument("--track-age-fraction", type=float, metavar="F", default=argparse.SUPPRESS,
                   help=f"the auto threshold's share of the frames in view (default {d.track_age_fraction:g}; "
                        f"the paper's is {PAPER_TRACK_AGE_FRACTION:.3f})")
    g.add_argument("--size-min", type=float, metavar="X", default=argparse.SUPPRESS,
                   help=f"reject fruit smaller than X times the mean relative size (default {d.size_min:g})")
    g.add_argument("--size-max", type=float, metavar="X", default=argparse.SUPPRESS,
                   help=f"reject fruit larger than X times the mean relative size (default {d.size_max:g})")
    g.add_argument("--depth-factor", type=float, metavar="X", default=argparse.SUPPRESS,
                   help=f"reject fruit deeper than X times the reference depth: the row behind (default {d.depth_factor:g})")
    g.add_argument("--depth-rule", choices=["paper", "near_cluster"], default=argparse.SUPPRESS,
                   help=f"reference depth: the near row's (near_cluster: robust to a wide gap) or "
                        f"the mean of all fruit (paper); default {d.depth_rule}")
    g.add_argument("--duplicate-distance", type=float, metavar="X", default=argparse.SUPPRESS,
                   help=f"two tracks closer in 3D than X times their radius are one fruit (default {d.duplicate_distance:g})")

    h = HarvestConfig()
    g = p.add_argument_group("fruit size and yield (applied from cache; calipers.csv in the dataset folder "
                             "gives a mean diameter per tree and wins over --fruit-diameter-mm)")
    g.add_argument("--fruit-diameter-mm", type=float, metavar="MM", default=argparse.SUPPRESS,
                   help="the mean diameter of a caliper sample of the fruit: sizes in mm and yield in kg follow")
    g.add_argument("--camera-distance-m", type=float, metavar="M", default=argparse.SUPPRESS,
                   help="the camera's distance to the canopy, when no caliper mean is known (less exact)")
    g.add_argument("--density", type=float, metavar="G_CM3", default=argparse.SUPPRESS, dest="density_g_cm3",
                   help=f"fruit density for the mass of a fruit of a given diameter (default {h.density_g_cm3:g})")
    g.add_argument("--calibre-width", type=float, metavar="MM", default=argparse.SUPPRESS, dest="class_width_mm",
                   help=f"width of the calibre classes (default {h.class_width_mm:g} mm)")


def config_from_args(args: argparse.Namespace, base: PipelineConfig) -> PipelineConfig:
    """``base`` with the rule and yield flags given on the command line (a flag's dest is its config field)."""
    given = vars(args)
    correct = dataclasses.replace(base.correct, **{f.name: given[f.name] for f in dataclasses.fields(CorrectConfig)
                                                   if f.name in given})
    harvest = dataclasses.replace(base.harvest, **{f.name: given[f.name] for f in dataclasses.fields(HarvestConfig)
                                                   if f.name in given})
    config = dataclasses.replace(base, correct=correct, harvest=harvest)
    if getattr(args, "model", None):
        from ..segment.infer import NAMED_MODELS

        model = str(args.model) if str(args.model) in NAMED_MODELS else str(Path(args.model).resolve())
        config = dataclasses.replace(config, segment=dataclasses.replace(config.segment, model=model))
    if getattr(args, "frame_step", None) is not None:
        config = dataclasses.replace(config, input=dataclasses.replace(config.input, frame_step=args.frame_step))
    return config


def base_config(args: argparse.Namespace) -> PipelineConfig:
    if getattr(args, "config", None):
        return PipelineConfig.from_json(Path(args.config))
    return preset(getattr(args, "preset", None) or "default")


def progress_bar(args: argparse.Namespace):
    from ..core.progress import TqdmProgress

    return TqdmProgress(disable=args.quiet)


def print_warnings(results) -> None:
    for r in results:
        if r.warning:
            print(f"{r.tree}: WARNING: {r.warning}", file=sys.stderr)
