"""What binds a run to its dataset: a fingerprint of each counted sequence (its frame files' names and
sizes, camera.json, a row's spans; nothing decoded) and of the side tables, and the sequence of a
given name found again in a dataset folder (``run.session.check_dataset`` compares them)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from ..core.errors import InputError
from ..core.files import present, read_bytes
from .datasets import (
    CALIPERS_FILE,
    CAMERA_FILE,
    GROUND_TRUTH_FILE,
    POSITIONS_FILE,
    TREES_FILE,
    Sequence,
    check_inside,
    check_tree_name,
    is_sequence,
    open_sequence,
)
from .frames import VIDEO_SUFFIXES, image_files


@dataclass(frozen=True)
class SequenceFingerprint:
    """What identifies a sequence's input without reading its pixels (run.json keeps one per counted
    sequence, so a recount knows it looks at the frames it counted): its frame files' names and sizes
    (not their times: a copied dataset is the same dataset), its camera and a row's spans."""

    files: int
    """Frame files (1 for a video)."""
    listing: str
    """Digest of the files' names and sizes."""
    camera: str = ""
    """Digest of camera.json's values; empty without one."""
    spans: str = ""
    """Digest of a row's trees.csv spans; empty for a tree filmed alone."""

    def differences(self, now: SequenceFingerprint) -> list[str]:
        """What changed from this (the count's) to ``now``, in words."""
        found = []
        if self.files != now.files:
            found.append(f"{self.files} frame file(s) at the count, {now.files} now")
        elif self.listing != now.listing:
            found.append("its frame files' names or sizes changed")
        if self.camera != now.camera:
            found.append(f"{CAMERA_FILE} " + ("added" if not self.camera else "removed" if not now.camera else "changed"))
        if self.spans != now.spans:
            found.append(f"{TREES_FILE} " + ("added" if not self.spans else "removed" if not now.spans else "changed"))
        return found


def _digest(value) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True).encode()).hexdigest()[:20]


def sequence_fingerprint(sequence: Sequence) -> SequenceFingerprint:
    """The sequence's :class:`SequenceFingerprint` (a stat of each frame file; nothing decoded)."""
    files = [sequence.frames_path] if sequence.is_video else image_files(sequence.frames_path)
    try:
        listing = [[p.name, p.stat().st_size] for p in files]
    except OSError as exc:  # a frame gone while listed
        raise InputError(f"cannot read the frames ({exc.strerror or exc})", sequence.frames_path) from None
    return SequenceFingerprint(
        files=len(files), listing=_digest(listing),
        camera=_digest(sequence.camera.to_dict()) if sequence.camera is not None else "",
        spans=_digest([[s.tree, s.start_frame, s.end_frame] for s in sequence.spans]) if sequence.spans else "")


SIDE_TABLES = (GROUND_TRUTH_FILE, CALIPERS_FILE, POSITIONS_FILE)
"""The dataset's tables beside its trees; they may be added or edited after a count (a recount
reads calipers.csv and positions.csv as they are then), so a change is said, not refused."""


def table_fingerprints(root: Path) -> dict[str, str]:
    """Each of :data:`SIDE_TABLES` in ``root``: a digest of its bytes, empty where it is absent."""
    found = {}
    for name in SIDE_TABLES:
        path = Path(root) / name
        if not present(path):
            found[name] = ""
            continue
        try:
            data = read_bytes(path, lambda why, path=path: InputError(why, path))
        except InputError as exc:  # unreadable, a pipe, too large: what is there, not its bytes
            found[name] = _digest(str(exc))
            continue
        found[name] = hashlib.sha256(data).hexdigest()[:20]
    return found


def find_sequence(root: Path, name: str) -> Sequence | None:
    """The sequence ``name`` of the dataset at ``root`` as :func:`open_dataset` found it (its subfolder,
    ``root`` itself for a lone sequence folder, a video in ``root`` for a lone video), checked as
    ``open_dataset`` checks it; None when ``root`` holds no sequence of that name."""
    root = Path(root)
    check_tree_name(name, root)
    folder = root / name
    if folder.is_dir() and is_sequence(folder):
        sequence = open_sequence(folder)
    elif root.name == name and is_sequence(root):
        sequence = open_sequence(root)
    else:
        try:
            videos = [p for p in root.iterdir() if p.stem == name and p.suffix.lower() in VIDEO_SUFFIXES]
        except OSError:
            videos = []
        if not videos:
            return None
        sequence = open_sequence(videos[0])
    check_inside(root, sequence)
    return sequence
