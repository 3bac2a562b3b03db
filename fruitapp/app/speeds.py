"""The counting speeds a user picks from (the dashboard's Speed): which preset's segmentation and
SfM settings a count takes.

A speed sets only the fields its preset changes from the defaults, and every speed sets the same
fields (the union of them), so switching back and forth is exact: a run's thresholds, its frame step
and the model chosen for the dataset are kept. Counting again at the same speed reuses the cached
stages, and each stage keeps the outputs of a few earlier settings (``kept/``), so switching back to
a speed counted before is quick too.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ..core.config import PRESETS, PipelineConfig
from ..core.errors import ConfigError


@dataclass(frozen=True)
class Speed:
    name: str
    label: str
    preset: str
    help: str


SPEEDS: dict[str, Speed] = {s.name: s for s in (
    Speed("accurate", "Accurate (3D model from every frame)", "default",
          "every frame goes into the 3D model (structure from motion, SfM): the counts measured in the project's benchmarks"),
    Speed("realtime", "Real time (3D model from keyframes)", "realtime",
          "the 3D model from keyframes, the frames between and beyond them registered to it, a quicker scale "
          "search and the network in native bfloat16 where the CPU has it, else 8-bit integers (fruitapp count "
          "--preset realtime): about twice as fast for trees filmed at 10 Hz (on two cores 5.3-8.0 frames/s "
          "against 2.8-3.1); 60 trees' total 0.6% lower than every frame's, a block of 10 within about 1%, "
          "a tree moved by up to 5 fruit; faster passes gain less and may move more (one tree by 17 fruit)"),
)}
DEFAULT_SPEED = "accurate"


def speed_fields() -> dict[str, tuple[str, ...]]:
    """section -> the fields some speed's preset changes from the defaults."""
    default = PRESETS["default"].to_dict()
    changed: dict[str, set[str]] = {}
    for speed in SPEEDS.values():
        for section, values in PRESETS[speed.preset].to_dict().items():
            changed.setdefault(section, set()).update(k for k, v in values.items() if default[section][k] != v)
    return {section: tuple(sorted(fields)) for section, fields in changed.items() if fields}


def with_speed(config: PipelineConfig, speed: str) -> PipelineConfig:
    """``config`` with the speed's settings; every other field as it was."""
    if speed not in SPEEDS:
        raise ConfigError(f"unknown counting speed {speed!r}; known: {', '.join(SPEEDS)}")
    chosen = PRESETS[SPEEDS[speed].preset]
    for section, fields in speed_fields().items():
        values = {f: getattr(getattr(chosen, section), f) for f in fields}
        config = dataclasses.replace(config, **{section: dataclasses.replace(getattr(config, section), **values)})
    return config


def speed_of(config: PipelineConfig) -> str | None:
    """The speed ``config`` counts at, or None for settings that match none (a config file's own)."""
    for name in SPEEDS:
        if with_speed(config, name) == config:
            return name
    return None
