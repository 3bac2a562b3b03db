"""`fruitapp synth`: rendered orchards with exact truth."""

from __future__ import annotations

import argparse
import ast
import dataclasses as dc
from pathlib import Path

from ..core.errors import ConfigError, FruitappError
from ..core.schema import load_fields
from ..synth import preset as synth_preset
from ..synth.scene import SynthPreset, fruit_textures
from .options import progress_bar


def synth_overrides(args: argparse.Namespace) -> dict:
    """``--size WxH``, ``--fruit``, ``--visible-min`` and ``--set NAME=VALUE`` as SynthPreset fields."""
    fields = {f.name: f for f in dc.fields(SynthPreset) if f.name != "name"}
    changes: dict = {}
    if args.size:
        try:
            width, height = (int(x) for x in args.size.lower().split("x"))
        except ValueError:
            raise ConfigError(f"--size must look like 1280x960, got {args.size!r}") from None
        if width < 64 or height < 48:
            raise ConfigError(f"--size {args.size} is too small (at least 64x48)")
        changes.update(width=width, height=height)
    if args.fruit:
        changes["fruit_texture"] = args.fruit
    if args.visible_min is not None:
        if not 0 < args.visible_min <= 1:
            raise ConfigError(f"--visible-min must lie in (0, 1], got {args.visible_min}")
        changes["visible_min"] = args.visible_min
    given: dict = {}
    for item in args.set or []:
        key, sep, text = item.partition("=")
        if not sep or key not in fields:
            raise ConfigError(f"--set {item!r}: expected NAME=VALUE with NAME one of {', '.join(fields)}")
        try:
            given[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError, MemoryError, RecursionError):
            given[key] = text
    for key, value in load_fields(SynthPreset, given, name=lambda key: f"--set {key}").items():
        for number in value if isinstance(value, tuple) else (value,):
            if isinstance(number, (int, float)) and not isinstance(number, bool) and abs(number) > 10 ** 6:
                raise ConfigError(f"--set {key}: {str(number)[:20]!r} is not a number of at most a million")
            if isinstance(number, int) and not isinstance(number, bool) and number < 0:
                raise ConfigError(f"--set {key}: must not be negative, got {number}")
        changes[key] = value
    width, height = changes.get("width", 64), changes.get("height", 48)
    if not (64 <= width <= 8192 and 48 <= height <= 8192):
        raise ConfigError(f"the frame size {width}x{height} must lie between 64x48 and 8192x8192")
    return changes


def cmd_synth(args: argparse.Namespace) -> int:
    from ..synth import render_dataset  # lazy: scipy is slow to import

    p = synth_preset(args.preset, **synth_overrides(args))
    try:
        fruit_textures(p.fruit_texture)
    except KeyError as exc:
        raise ConfigError(str(exc.args[0])) from None
    if args.calipers < 0:
        raise FruitappError(f"--calipers must be >= 0, got {args.calipers}")
    progress = progress_bar(args)
    try:
        if args.row:
            from ..synth import render_row_dataset  # lazy: scipy is slow to import

            row = render_row_dataset(args.out, p, trees=args.trees, frames=args.frames, seed=args.seed,
                                     masks=args.masks, calipers=args.calipers, progress=progress)
            counts = row.own
        else:
            counts = render_dataset(args.out, p, trees=args.trees, frames=args.frames, seed=args.seed,
                                    masks=args.masks, calipers=args.calipers, progress=progress)
    finally:
        progress.close()
    if not args.quiet:
        if args.row:
            frames = row.spans[-1][2] + 1
            print(f"rendered one row past {len(counts)} trees, {frames} frames ({p.width}x{p.height}, preset {p.name}) "
                  f"into {args.out}")
            print("own fruit per tree: " + ", ".join(f"{t} {c}" for t, c in counts.items()))
            print("fruit seen in each tree's frames: " + ", ".join(f"{t} {c}" for t, c in row.per_sequence.items()))
        else:
            print(f"rendered {len(counts)} trees x {args.frames} frames ({p.width}x{p.height}, preset {p.name}) "
                  f"into {args.out}")
            print("true counts: " + ", ".join(f"{t} {c}" for t, c in counts.items()))
    return 0


def add_parsers(sub, common) -> None:
    p = sub.add_parser("synth", parents=[common], help="render a synthetic orchard dataset with exact truth",
                       description="Render orchard sequences (one per tree) with ground-truth counts, 3D fruit "
                                   "positions and per-frame boxes.")
    p.add_argument("--preset", choices=["day", "night"], default="day",
                   help="day: dense round crowns, many fruit of the row behind visible; "
                        "night: flash-lit thin trellis, dark background (default day)")
    p.add_argument("--trees", type=int, default=6, help="sequences to render, one per tree (default 6)")
    p.add_argument("--frames", type=int, default=80,
                   help="frames per tree at 10 Hz (default 80); with --row, per tree's pass (the row's pass is longer)")
    p.add_argument("--row", action="store_true",
                   help="one continuous pass past --trees trees of one row (row_01/ with trees.csv); ground_truth.csv "
                        "holds each tree's own fruit, ground_truth_per_sequence.csv what each tree's frames show")
    p.add_argument("--seed", type=int, default=0, help="same seed, same bytes (default 0)")
    p.add_argument("--size", metavar="WxH", help="frame size (default 1280x960)")
    p.add_argument("--fruit", help="fruit texture: apple (default) or pear")
    p.add_argument("--visible-min", type=float, metavar="F",
                   help="a fruit counts in the truth when this fraction of it shows in some frame (default 0.3)")
    p.add_argument("--masks", action="store_true", help="also write per-frame 16-bit object-id masks to gt/masks/")
    p.add_argument("--calipers", type=int, default=0, metavar="N",
                   help="also write calipers.csv: N random fruit of each tree measured to the mm (default 0: none)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="override any preset field, e.g. --set background_fruit_factor=2 --set canopy=(1.2,1.1,0.8)")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="dataset folder to write (resumes if present)")
    p.set_defaults(func=cmd_synth)
