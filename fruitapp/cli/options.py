"""What the subcommands share: the counting-rule and yield flags (named after the config's fields),
the config they build, progress bars, warnings, exit codes."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from ..core.config import CorrectConfig, HarvestConfig, PipelineConfig, preset
from ..core.printable import printable
from ..core.progress import TqdmProgress
from ..core.rules import RULES, Rule

EXIT_ERROR = 2
EXIT_INTERRUPTED = 130


DEVICE_HELP = ("where the network runs: cpu (the default), cuda (an NVIDIA GPU, with a CUDA build of torch: "
               "README, 'A GPU') or auto (CUDA when torch sees one)")


def add_device_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", choices=("cpu", "cuda", "auto"), help=DEVICE_HELP)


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


def yes_no_arg(text: str) -> bool:
    if text.strip().lower() in ("yes", "true", "on", "1"):
        return True
    if text.strip().lower() in ("no", "false", "off", "0"):
        return False
    raise argparse.ArgumentTypeError(f"expected yes or no, got {text!r}")


def _rule_type(rule: Rule):
    """The flag's parser, from the rule's default (core.rules)."""
    if rule.name == "track_age":
        return {"type": track_age_arg, "metavar": "N|auto"}
    if rule.choices and not isinstance(rule.default, bool):
        return {"choices": list(rule.choices)}
    kind = type(rule.default)
    return {"type": yes_no_arg, "metavar": "yes|no"} if kind is bool else \
        {"type": kind, "metavar": "N" if kind is int else "X"}


def add_threshold_options(p: argparse.ArgumentParser) -> None:
    """The counting rules (one flag each, from core.rules) and the yield settings as flags; each flag's dest
    is its CorrectConfig or HarvestConfig field, so config_from_args needs no list of its own."""
    g = p.add_argument_group("count thresholds (applied from cache, cheap to change)")
    for rule in RULES:
        default = "auto" if rule.default is None else (
            rule.choices[rule.default] if isinstance(rule.default, bool) else rule.default)
        g.add_argument(rule.flag, dest=rule.name, default=argparse.SUPPRESS, **_rule_type(rule),
                       help=f"{rule.words}: {rule.tip} Default {default}.".replace("%", "%%"))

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
        from ..segment.infer import NAMED_MODELS  # lazy: torch is slow to import

        model = str(args.model) if str(args.model) in NAMED_MODELS else str(Path(args.model).resolve())
        config = dataclasses.replace(config, segment=dataclasses.replace(config.segment, model=model))
    if getattr(args, "device", None):
        config = dataclasses.replace(config, segment=dataclasses.replace(config.segment, device=args.device))
    if getattr(args, "tracker", None):
        config = dataclasses.replace(config, track=dataclasses.replace(config.track, method=args.tracker))
    if getattr(args, "frame_step", None) is not None:
        config = dataclasses.replace(config, input=dataclasses.replace(config.input, frame_step=args.frame_step))
    return config


def base_config(args: argparse.Namespace) -> PipelineConfig:
    if getattr(args, "config", None):
        return PipelineConfig.from_json(Path(args.config))
    return preset(getattr(args, "preset", None) or "default")


def progress_bar(args: argparse.Namespace):
    return TqdmProgress(disable=args.quiet)


def print_warnings(results) -> None:
    for r in results:
        if r.warning:
            print(f"{r.tree}: WARNING: {printable(r.warning)}", file=sys.stderr)
