"""Geometry shared by the steps and the measures: boxes and their overlap.

Modules: boxes.
"""

from __future__ import annotations

from ..core.face import public_face

__all__, __getattr__ = public_face(__name__, {
    "boxes": ("box_iou",),
})
