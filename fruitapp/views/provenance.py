"""What made the numbers on the page: the model, the speed, the rules and when, in one line over the
Counts tab, with the change since the count before ("237 -> 205")."""

from __future__ import annotations

import html
import time
from pathlib import Path
from typing import Any

from .. import __version__
from ..core.config import CorrectConfig
from ..core.rules import rules_phrase


def model_words(model: str | None) -> str:
    """A ``segment.model`` as a person names it."""
    if model in (None, "fast", "shipped"):
        return "the shipped fast model"
    if model in ("accurate", "apples"):
        return f"the shipped {model} model"
    return f"the model {Path(str(model)).name}"


def rules_words(rules: CorrectConfig, ages_used: tuple[int, ...] = ()) -> str:
    """The counting rules in one short phrase (core.rules; the report and the rules panel give them
    whole); ``ages_used``: the track ages the automatic rule chose for the trees."""
    return rules_phrase(rules, ages_used)


def _when(entry: dict[str, Any]) -> str:
    text = str(entry.get("finished", ""))
    return text[:16].replace("T", " ") if len(text) >= 16 else "at an unknown time"


def _model_of(entry: dict[str, Any]) -> str:
    segment = (entry.get("config") or {}).get("segment") or {}
    return model_words(segment.get("model") if isinstance(segment, dict) else None)


def _what_changed(before: dict[str, Any], after: dict[str, Any]) -> str:
    """"the model", "the rules", "the model and the rules", or "" between two counts of history.json."""
    def part(entry: dict[str, Any], section: str) -> Any:
        config = entry.get("config") if isinstance(entry.get("config"), dict) else {}
        return config.get(section)

    model = (part(before, "segment") or {}, before.get("model_sha256")) != (part(after, "segment") or {},
                                                                           after.get("model_sha256"))
    rules = part(before, "correct") != part(after, "correct")
    return " and ".join(word for word, changed in (("the model", model), ("the rules", rules)) if changed)


def _change(before: dict[str, Any], after: dict[str, Any]) -> str:
    """The change since the count before, like with like: at this count's rules where the page knew the
    count before's total at them (``before_at_these_rules``), and what changed between the two."""
    now = int(after.get("corrected", 0))
    same_rules = after.get("before_at_these_rules")
    changed = _what_changed(before, after)
    if isinstance(same_rules, int) and not isinstance(same_rules, bool):
        then, at = same_rules, " at this count's rules"
        changed = changed.replace(" and the rules", "").replace("the rules", "")  # the same rules on both sides
    else:
        then, at = int(before.get("corrected", 0)), ""
    change = f"{now - then:+d}" if now != then else "no change"
    cause = f", from {changed}" if changed and now != then else ""
    return (f"The count before ({_when(before)}, {_model_of(before)}): {then} fruit{at} -> this count {now} "
            f"({change}{cause}).")


def provenance_html(history: list[dict[str, Any]], model: str | None, speed: str | None, rules: CorrectConfig,
                    total_now: int, ages_used: tuple[int, ...] = ()) -> str:
    """The line over the Counts tab. ``history``: the run's counts, oldest first (the last is the one
    shown); ``model``, ``speed`` (its label, None for a config of its own) and ``rules``: what the
    numbers on the page come from now; ``total_now``: their total at these rules; ``ages_used``: the
    track ages in use, one per tree."""
    latest = history[-1] if history else None
    made = f"Counted {_when(latest)}" if latest else "Counted"
    speed_text = f", speed {speed}" if speed else ", a speed set in its config"
    parts = [f"{made} with {model_words(model)}{speed_text}; rules: {rules_words(rules, ages_used)}."]
    if len(history) >= 2:
        parts.append(_change(history[-2], history[-1]))
    if latest is not None and int(latest.get("corrected", total_now)) != total_now:
        parts.append(f"At the rules set now: {total_now} fruit.")
    return f"<p class='provenance muted'>{html.escape(' '.join(parts))}</p>"


def made_with(history: list[dict[str, Any]], model: str | None, rules: CorrectConfig, dataset: str,
              ages_used: tuple[int, ...] = ()) -> dict[str, str]:
    """What made an export's numbers, carried in the file itself (CSV columns, an XLSX sheet, the
    GeoJSON's ``made_with``, the report's line): the model by name and checksum, the rules, the
    fruitapp version, when the fruit were counted and exported, and the dataset."""
    latest = history[-1] if history else {}
    return {"model": model_words(model).removeprefix("the "), "model_sha256": str(latest.get("model_sha256", "")),
            "rules": rules_words(rules, ages_used), "fruitapp": __version__,
            "counted": str(latest.get("finished", "")), "exported": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "dataset": dataset}


def made_with_line(made: dict[str, str]) -> str:
    """:func:`made_with` as one line of words."""
    checksum = f" (sha256 {made['model_sha256'][:12]})" if made.get("model_sha256") else ""
    counted = f"counted {made['counted'][:16].replace('T', ' ')}" if made.get("counted") else "counted"
    return (f"{counted} with {made['model']}{checksum}, fruitapp {made['fruitapp']}, exported "
            f"{made['exported'][:16].replace('T', ' ')}; dataset {made['dataset']}; rules: {made['rules']}.")
