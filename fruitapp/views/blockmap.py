"""The block on a map: where each tree stands, in local metres, coloured by its count or its yield.

Positions come from the dataset folder, first found wins:
1. ``positions.csv``: ``tree,lat,lon`` (degrees, WGS84) or ``tree,row,position_m`` (the row's number
   and the distance along it);
2. the EXIF GPS position of each tree's first frame (phones and many cameras write it).

Latitude and longitude become metres east and north of the block's centre (an equirectangular
projection: exact to a few centimetres over an orchard block; longitudes across the 180th meridian
are unwrapped first, so a block in Fiji is one block). A tree with no position is left off the map,
and the map, its caption and the GeoJSON's note name it. No map tiles are drawn: they would need
the internet, and the page and the report work offline.
"""

from __future__ import annotations

import html
import math
from dataclasses import dataclass
from pathlib import Path

import plotly.graph_objects as go

from ..core.errors import InputError
from ..core.files import inside, present, read_text
from ..count.counting import TreeView
from ..inputs.datasets import POSITIONS_FILE, Dataset, table_number, table_rows

ROW_SPACING_M = 4.0
"""Distance drawn between rows given by number only (``tree,row,position_m``): a typical orchard's."""
EARTH_RADIUS_M = 6_371_000.0
MAX_BLOCK_M = 20_000.0
"""A block's trees stand within 20 km of each other: a tree farther from the others is a wrong line
(a ``row,position_m`` pair in a ``lat,lon`` file, a swapped sign), not a tree of the block."""


@dataclass(frozen=True)
class TreePositions:
    """Each tree's position in metres (x east or along the row, y north or across the rows)."""

    metres: dict[str, tuple[float, float]]
    source: str
    """Where they came from, in words (for the caption)."""
    latlon: dict[str, tuple[float, float]] | None = None
    """The same trees in WGS84 degrees (latitude, longitude), where the source gives them (a
    ``tree,lat,lon`` positions.csv or EXIF GPS; not row numbers and metres)."""

    def left_off(self, trees) -> list[str]:
        """The ``trees`` that have no position here, so the map leaves them off."""
        return [tree for tree in trees if tree not in self.metres]

    def left_off_note(self, trees) -> str:
        """The sentence naming the trees the map leaves off; empty when every tree is on it."""
        missing = self.left_off(trees)
        if not missing:
            return ""
        shown = ", ".join(missing[:10]) + (f" and {len(missing) - 10} more" if len(missing) > 10 else "")
        return f"{len(missing)} of {len(list(trees))} trees are not on the map, with no position in {self.source}: {shown}"


def read_positions(path: Path, trees: list[str]) -> dict[str, tuple[float, float]]:
    """``positions.csv`` in metres; errors name the file and line."""
    return read_positions_table(path, trees).metres


def read_positions_table(path: Path, trees: list[str]) -> TreePositions:
    """``positions.csv``: the trees in metres, and in degrees where it gives latitude and longitude."""
    path = Path(path)
    text = read_text(path, lambda why: InputError(f"cannot read tree positions ({why})", path), encoding="utf-8-sig")
    header = text.splitlines()[:1]
    columns = [c.strip().lower() for c in header[0].split(",")] if header else []
    if columns[:3] == ["tree", "lat", "lon"]:
        kind = "latlon"
    elif columns[:3] == ["tree", "row", "position_m"]:
        kind = "row"
    else:
        raise InputError("the first line must be the header 'tree,lat,lon' or 'tree,row,position_m'", path, 1)
    found: dict[str, tuple[float, float]] = {}
    lines: dict[str, int] = {}
    for line_no, tree, row in table_rows(path, tuple(columns[:3]), "tree positions", trees):
        a, b = table_number(row[1]), table_number(row[2])
        if a is None or b is None:
            raise InputError(f"position of tree {tree!r} must be two numbers, got {row[1][:30]!r}, {row[2][:30]!r}",
                             path, line_no)
        limits = ((-90, 90), (-180, 180)) if kind == "latlon" else ((-1e4, 1e4), (-1e6, 1e6))
        if not all(lo <= v <= hi for v, (lo, hi) in zip((a, b), limits)):
            raise InputError(f"position of tree {tree!r} is out of range: {row[1]}, {row[2]}", path, line_no)
        if tree in found:
            raise InputError(f"tree {tree!r} is listed twice (first on line {lines[tree]})", path, line_no)
        found[tree], lines[tree] = (a, b), line_no
    metres = (_local_metres(found) if kind == "latlon"
              else {tree: (position, row * ROW_SPACING_M) for tree, (row, position) in found.items()})
    _check_one_block(metres, lines, path, kind)
    return TreePositions(metres, POSITIONS_FILE, found if kind == "latlon" else None)


def _check_one_block(metres: dict[str, tuple[float, float]], lines: dict[str, int], path: Path, kind: str) -> None:
    """Every tree within :data:`MAX_BLOCK_M` of the block's median position; else an error naming the
    farthest tree's line."""
    if len(metres) < 2:
        return
    xs, ys = sorted(x for x, _ in metres.values()), sorted(y for _, y in metres.values())
    centre = (xs[len(xs) // 2], ys[len(ys) // 2])
    tree, distance = max(((t, math.dist(p, centre)) for t, p in metres.items()), key=lambda item: item[1])
    if distance > MAX_BLOCK_M:
        hint = " (a row,position_m line in a lat,lon file?)" if kind == "latlon" else ""
        raise InputError(f"tree {tree!r} lies {distance / 1000:,.0f} km from the block's other trees{hint}; "
                         f"a block's trees stand within {MAX_BLOCK_M / 1000:.0f} km", path, lines[tree])


def _local_metres(latlon: dict[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    if not latlon:
        return {}
    longitudes = [lon for _, lon in latlon.values()]
    if max(longitudes) - min(longitudes) > 180:
        # across the 180th meridian: 179.9999 and -179.9999 are 0.0002 degrees apart, not 359.9998
        latlon = {t: (lat, lon + 360 if lon < 0 else lon) for t, (lat, lon) in latlon.items()}
    lat0 = sum(a for a, _ in latlon.values()) / len(latlon)
    lon0 = sum(b for _, b in latlon.values()) / len(latlon)
    k = math.pi / 180 * EARTH_RADIUS_M
    return {t: ((lon - lon0) * k * math.cos(math.radians(lat0)), (lat - lat0) * k) for t, (lat, lon) in latlon.items()}


def exif_latlon(image: Path) -> tuple[float, float] | None:
    """An image's EXIF GPS position in degrees, or None when it has none (or cannot be read)."""
    from PIL import Image  # lazy: PIL is slow to import

    try:
        with Image.open(image) as opened:
            gps = opened.getexif().get_ifd(0x8825)
    except (OSError, ValueError, SyntaxError, Image.DecompressionBombError):  # a header declaring gigapixels
        return None
    try:
        lat = _degrees(gps[2]) * (-1 if str(gps.get(1, "N")).upper().startswith("S") else 1)
        lon = _degrees(gps[4]) * (-1 if str(gps.get(3, "E")).upper().startswith("W") else 1)
    except (KeyError, TypeError, ValueError, ZeroDivisionError, IndexError):
        return None
    return (lat, lon) if -90 <= lat <= 90 and -180 <= lon <= 180 else None


def _degrees(value) -> float:
    d, m, s = (float(x) for x in value)
    return d + m / 60 + s / 3600


def tree_positions(dataset: Dataset) -> TreePositions | None:
    """The trees' positions (positions.csv, else EXIF GPS), or None when neither gives any."""
    path = dataset.root / POSITIONS_FILE
    if present(path):
        inside(dataset.root, path, lambda why: InputError(why, path))
        return read_positions_table(path, dataset.trees)
    found = {}
    for sequence in dataset.sequences:
        if sequence.is_video:
            continue
        try:
            first = next(iter(sequence.open().files))
        except (StopIteration, AttributeError, InputError):
            continue
        position = exif_latlon(first)
        if position is not None:
            found[sequence.name] = position
    if len(found) < 1:
        return None
    return TreePositions(_local_metres(found), f"the EXIF GPS of the first frames ({len(found)} of {len(dataset.trees)} trees)",
                         found)


class PositionsCache:
    """:func:`tree_positions`, read again only when the dataset or its positions.csv changes: the
    Yield tab redraws on every slider change, and reading every tree's EXIF each time would slow it."""

    def __init__(self):
        self._key, self._positions = None, None

    def read(self, dataset: Dataset) -> TreePositions | None:
        path = dataset.root / POSITIONS_FILE
        key = (dataset, path.stat().st_mtime_ns if path.exists() else None)
        if key != self._key:
            self._key, self._positions = key, tree_positions(dataset)
        return self._positions


def block_figure(views: dict[str, TreeView], positions: TreePositions, colour_by: str = "corrected") -> go.Figure:
    """The trees as dots in metres, coloured by ``corrected`` (fruit) or ``kg``; hover gives the details."""
    trees = [t for t in views if t in positions.metres]
    label = {"corrected": "fruit", "kg": "kg"}[colour_by]
    values = [getattr(views[t].result, colour_by) for t in trees]
    text = []
    for t in trees:
        r = views[t].result
        parts = [f"<b>{t}</b>", f"{r.corrected} fruit" + (f" ({r.ground_truth} counted by hand)" if r.ground_truth is not None else "")]
        if r.kg is not None:
            parts.append(f"{r.kg:.1f} kg, mean diameter {r.mean_diameter_mm or float('nan'):.0f} mm")
        text.append("<br>".join(parts))
    left_off = positions.left_off_note(views)
    fig = go.Figure(layout=dict(title=dict(text=f"The block: {label} per tree", x=0.01), template="plotly_white",
                                height=420, margin=dict(l=50, r=10, t=40, b=60 if left_off else 40),
                                xaxis=dict(title="metres", scaleanchor="y", scaleratio=1), yaxis=dict(title="metres")))
    if left_off:
        fig.add_annotation(text=html.escape(left_off), xref="paper", yref="paper", x=0, y=-0.2, xanchor="left",
                           yanchor="top", showarrow=False, font=dict(color="#b00"))
    fig.add_scatter(x=[positions.metres[t][0] for t in trees], y=[positions.metres[t][1] for t in trees],
                    mode="markers+text", text=trees, textposition="top center", hovertext=text, hoverinfo="text",
                    marker=dict(size=18, color=[v if v is not None else 0 for v in values], colorscale="YlOrRd",
                                showscale=True, colorbar=dict(title=label), line=dict(color="#555", width=1)))
    return fig


def report_block(views: dict[str, TreeView], positions: TreePositions | None) -> go.Figure | None:
    """The report's block map: coloured by kg where sizes are known, else by fruit; None without positions."""
    if positions is None or not positions.metres:
        return None
    return block_figure(views, positions, "kg" if any(v.result.kg is not None for v in views.values()) else "corrected")


def trees_geojson(views: dict[str, TreeView], positions: TreePositions) -> dict:
    """The trees as a GeoJSON FeatureCollection (RFC 7946: WGS84 longitude, latitude), one Point per
    tree with its count, yield, size and warnings as properties, for the farm's map (QGIS, farm
    software). Only trees with a position in degrees (``positions.latlon`` must be known); the others
    are named in the collection's ``note``."""
    if positions.latlon is None:
        raise InputError("the trees' positions are row numbers and metres, not latitude and longitude: a map "
                         "export needs positions.csv as tree,lat,lon (or GPS in the frames' EXIF)")
    features = []
    for tree, view in views.items():
        if tree not in positions.latlon:
            continue
        lat, lon = positions.latlon[tree]
        r = view.result
        features.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": [round(lon, 8), round(lat, 8)]},
                         "properties": {"tree": tree, "corrected": r.corrected, "uncorrected": r.uncorrected,
                                        "ground_truth": r.ground_truth, "kg": r.kg,
                                        "mean_diameter_mm": r.mean_diameter_mm, "warnings": r.note or ""}})
    note = positions.left_off_note(views)
    return {"type": "FeatureCollection", "features": features, **({"note": note} if note else {})}
