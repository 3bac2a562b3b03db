"""The counting rules, each defined once: its field of :class:`~fruitapp.core.config.CorrectConfig`,
the words a grower reads, the unit, the range the page offers, the values the fit searches, the
command-line flag and help, the counts.csv column, and how its value is said.

Everything that names a rule reads :data:`RULES`: the rules panel, the report, the XLSX, counts.csv,
the fit, the command line and the provenance line (tests/test_rules.py checks each against the
config's fields, so a new rule cannot be left out of one of them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from .config import PAPER_TRACK_AGE_FRACTION, CorrectConfig


@dataclass(frozen=True)
class Rule:
    name: str
    """Its ``CorrectConfig`` field."""
    words: str
    """What the rule does, in a grower's words (the page's label, the report's and the XLSX's rows)."""
    short: str
    """A few words for it (a fitted change, a note)."""
    tip: str
    """Why it is there: the page's tooltip and the body of the command line's help."""
    unit: str = ""
    low: float | None = None
    high: float | None = None
    step: float | None = None
    """The range and step the page's widget offers (None: not a slider)."""
    fit: tuple = ()
    """The values the fit to ground truth searches (empty: never fitted)."""
    choices: Mapping[Any, str] = field(default_factory=dict)
    """Value -> words, for a rule whose value is a name or a switch."""
    phrase: str | None = None
    """How the provenance line says it, a format string over every rule's value (``{size_min:g}``);
    None: said with another rule's phrase."""
    column: bool = True
    """Has a ``rule_<name>`` column in counts.csv (the automatic track age's share is said in
    ``rule_track_age``'s)."""

    @property
    def flag(self) -> str:
        return "--" + self.name.replace("_", "-")

    @property
    def default(self) -> Any:
        return getattr(CorrectConfig(), self.name)

    def said(self, value: Any) -> str:
        """The value as the report, the XLSX and a fitted change say it."""
        if value in self.choices:
            return self.choices[value]
        if self.name == "track_age" and value is None:
            return "auto (a share of the frames a fruit stays in view)"
        return f"{value:g}" if isinstance(value, float) else str(value)


YES_NO = {True: "yes", False: "no"}

RULES: tuple[Rule, ...] = (
    Rule("track_age", "Frames a fruit must be followed to count", "track age",
         "A fruit seen in fewer frames is not counted (flicker, leaves, passing glints); auto: a share of the "
         "frames a fruit stays in view.", unit="frames", low=1, high=40, step=1),
    Rule("track_age_fraction", "Automatic track age: share of the frames a fruit stays in view",
         "auto track age (share of the frames in view)",
         f"The automatic threshold's share of the frames a fruit stays in view; the paper used "
         f"{PAPER_TRACK_AGE_FRACTION:.3f}, which misses fruit seen only between leaves.",
         low=0.01, high=1.0, step=0.01, fit=(0.05, 0.1, 0.15, 0.2, 0.33), column=False),
    Rule("size_min", "Smallest size kept (x the average fruit)", "smallest size kept",
         "Smaller blobs are not fruit: specks, a fruit seen in a glimpse.", unit="x the average fruit",
         low=0.0, high=5.0, step=0.05, fit=(0.3, 0.4, 0.5, 0.6), phrase="size {size_min:g}-{size_max:g} x the average"),
    Rule("size_max", "Largest size kept (x the average fruit)", "largest size kept",
         "Larger blobs are not one fruit: tags, clusters of leaves.", unit="x the average fruit",
         low=0.0, high=5.0, step=0.05, fit=(2.5, 4.0)),
    Rule("depth_factor", "Fruit of the row behind: farther than this many times the row you film", "row-behind depth",
         "Fruit this much farther than the row you film belong to the next row.", unit="x the row's distance",
         low=1.0, high=3.0, step=0.05, fit=(1.3, 1.5, 1.8, 2.2),
         phrase="row behind past {depth_factor:g} x {depth_rule_said}"),
    Rule("depth_rule", "Row distance measured as", "row distance",
         "'the nearest row' keeps working when the row behind shows as many fruit as yours.",
         choices={"near_cluster": "the nearest row's distance", "paper": "the mean distance of all fruit (paper)"}),
    Rule("duplicate_distance", "One fruit seen twice: its tracks closer than this x its radius (in 3D)",
         "seen-twice distance",
         "A fruit lost behind a leaf and found again is counted once: its two tracks' 3D centres lie this close.",
         unit="x the fruit's radius", low=0.0, high=4.0, step=0.1, fit=(0.5, 1.0, 1.5),
         phrase="duplicates within {duplicate_distance:g} x a fruit's radius"),
    Rule("duplicate_reprojection", "One fruit found again: its tracks meet within this x its radius in the images",
         "found-again distance in the images",
         "The same, judged in the images: the two tracks' blobs, placed in 3D as one point, fall within this many "
         "times the fruit's radius of where they were seen; 0 = off. Either rule makes a duplicate.",
         unit="x the fruit's radius", low=0.0, high=1.0, step=0.05,
         phrase="found again within {duplicate_reprojection:g} x its radius in the images"),
    Rule("merge_tracks", "Count each fruit once, however often it was lost and found", "each fruit once",
         "Join the tracks of one fruit (pieces cut by a leaf, the fruit lost and found again) and count the fruit "
         "once; no: every track counts (paper).",
         choices={True: "yes", False: "no: tracks counted, as in the paper"}, phrase="{merge_tracks_said}"),
    Rule("refind_gap", "A fruit lost and found again within this many frames is one fruit", "found-again gap",
         "A track that starts at most this many frames after another ended, where that one's fruit would be by "
         "then, is the fruit found again (with fruit counted, not tracks); 0 = off.", unit="frames",
         low=0, high=20, step=1,
         phrase="found again within {refind_gap} frames"),
    Rule("refind_reach", "A fruit found again starts within this x its radius of where it was going",
         "found-again reach",
         "How near (x the fruit's radius in the image) the new track must start to where the lost one's fruit "
         "would be.", unit="x the fruit's radius", low=0.0, high=4.0, step=0.1, phrase="and {refind_reach:g} x its radius"),
    Rule("together_extent", "Pieces of one fruit: two tracks seen together that both fit in this x its size",
         "pieces of one fruit",
         "Two tracks seen at once are one fruit cut by a leaf when a box this many times the fruit's size holds "
         "both in every frame; 0 = never.", unit="x the fruit's size", low=0.0, high=2.0, step=0.05,
         phrase="pieces within {together_extent:g} x a fruit's size"),
    Rule("separate_distance", "Two fruit, never one: tracks farther apart than this x their radii (in 3D)",
         "apart in 3D",
         "Tracks whose 3D centres lie farther apart than this many times their two radii are two fruit, even where "
         "the image says one; 0 = never.", unit="x the fruits' radii", low=0.0, high=6.0, step=0.25,
         phrase="never one fruit beyond {separate_distance:g} x two radii in 3D"),
)
BY_NAME: dict[str, Rule] = {rule.name: rule for rule in RULES}
COLUMNS: tuple[str, ...] = tuple(f"rule_{rule.name}" for rule in RULES if rule.column)
"""counts.csv's rule columns, repeated on every row so that a row pasted elsewhere keeps them."""
FIT_GRID: dict[str, tuple] = {rule.name: rule.fit for rule in RULES if rule.fit}
"""The rules the fit searches (around the defaults, within the ranges the page offers); the track age
is searched as the automatic share of the frames in view, which adapts to each tree's pass."""


def column_values(correct: CorrectConfig | None) -> list:
    """The values of :data:`COLUMNS` (empty without rules)."""
    if correct is None:
        return [""] * len(COLUMNS)
    out = []
    for rule in RULES:
        if not rule.column:
            continue
        value = getattr(correct, rule.name)
        if rule.name == "track_age":
            out.append(f"auto {correct.track_age_fraction:g}" if value is None else value)
        elif isinstance(value, bool):
            out.append(YES_NO[value])
        else:
            out.append(value)
    return out


def rules_phrase(correct: CorrectConfig, ages_used: tuple[int, ...] = ()) -> str:
    """Every rule in one phrase, for the provenance line; ``ages_used``: the track ages the automatic rule
    chose for the trees."""
    if correct.track_age is not None:
        frames = f"{correct.track_age} frames"
    elif ages_used:
        low, high = min(ages_used), max(ages_used)
        frames = f"{low} frames (chosen automatically)" if low == high else f"{low}-{high} frames (chosen for each tree)"
    else:
        frames = "an automatic number of frames"
    values = dataclasses.asdict(correct)
    values["merge_tracks_said"] = ("tracks of one fruit joined" if correct.merge_tracks
                                   else "tracks counted as in the paper")
    values["depth_rule_said"] = BY_NAME["depth_rule"].said(correct.depth_rule)
    parts = [f"seen in at least {frames}"]
    for rule in RULES:
        if rule.phrase is None:
            continue
        if rule.name in ("refind_gap", "refind_reach") and (not correct.merge_tracks or not correct.refind_gap):
            continue  # said only where it acts
        if rule.name == "together_extent" and not correct.merge_tracks:
            continue
        if rule.name == "separate_distance" and (not correct.merge_tracks or not correct.separate_distance):
            continue  # off (0): said only where it acts
        parts.append(rule.phrase.format(**values))
    return ", ".join(parts).replace(", and ", " and ")

