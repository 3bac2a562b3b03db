"""The pixel size an encoded image declares, read from its header alone: no pixel is decoded.

The format is told by the first bytes, as OpenCV's decoders tell it, never by the file's suffix: a
Radiance HDR named ``.jpg`` is measured as the HDR that OpenCV would decode. Every format OpenCV
reads has its header read here: JPEG, PNG (and APNG), TIFF (and BigTIFF), WebP, BMP, GIF, PBM, PGM,
PPM, PAM, PFM, Radiance HDR, OpenEXR, JPEG 2000 (JP2 files and bare codestreams), Sun raster and
AVIF. Bytes that begin none of them, or a header that cannot be read to its size, raise
:class:`UnknownSize`: an image whose size cannot be known is not decoded.

Where a decoder holds more than the image at once (a TIFF or EXR tile larger than the image, a
JPEG 2000 or AV1 stream coded larger than its container says), ``pixels`` counts the larger.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from .codedheaders import BadHeader, av1_sequence_size, pam_size, pfm_size, pnm_size, radiance_size


class UnknownSize(ValueError):
    """The image's size cannot be told from its header; the message says why."""


@dataclass(frozen=True)
class Declared:
    """What a header declares: the format's name and the image's width and height."""

    format: str
    width: int
    height: int
    coded_pixels: int = 0
    """Pixels a decoder holds at once where that exceeds the image (a tile, a coded frame), else 0."""

    @property
    def pixels(self) -> int:
        return max(self.width * self.height, self.coded_pixels)


class _Source:
    """Bytes by offset, from memory or from a file (only the header's bytes are read)."""

    def __init__(self, data=None, file: BinaryIO | None = None):
        self._data = memoryview(data).cast("B") if data is not None else None
        self._file = file

    def upto(self, offset: int, n: int) -> bytes:
        if offset < 0 or n < 0:
            raise UnknownSize("its header points outside the file")
        if self._file is not None:
            self._file.seek(offset)
            return self._file.read(n)
        return bytes(self._data[offset:offset + n])

    def take(self, offset: int, n: int) -> bytes:
        data = self.upto(offset, n)
        if len(data) < n:
            raise UnknownSize("its header is cut short")
        return data

    def u(self, offset: int, n: int, order: str = "big") -> int:
        return int.from_bytes(self.take(offset, n), order)  # type: ignore[arg-type]


def declared_size(data) -> Declared:
    """The size the image in ``data`` (bytes, or a uint8 array of a whole file) declares."""
    return _declared(_Source(data=data))


def declared_size_of_file(path: Path) -> Declared:
    """:func:`declared_size` of a file, reading only its header; OSError when it cannot be read."""
    with open(path, "rb") as file:
        return _declared(_Source(file=file))


def _declared(source: _Source) -> Declared:
    head = source.upto(0, 64)  # an AVIF's brands may come after a few others
    for test, reader in _FORMATS:
        if test(head):
            try:
                declared = reader(source)
            except BadHeader as exc:
                raise UnknownSize(str(exc)) from None
            if declared.width <= 0 or declared.height <= 0:
                raise UnknownSize(f"its {declared.format} header declares {declared.width}x{declared.height} pixels")
            return declared
    raise UnknownSize("no image format fruitapp reads begins with these bytes")


# --- JPEG -------------------------------------------------------------------------------------------

_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg(s: _Source) -> Declared:
    # The segments are followed by their lengths to the first frame header, as libjpeg does.
    pos = 2
    for _ in range(65536):
        marker, pos = _jpeg_marker(s, pos)
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:
            continue
        if marker in (0xD9, 0xDA):
            raise UnknownSize("its JPEG image data starts before any frame header")
        length = s.u(pos, 2)
        if length < 2:
            raise UnknownSize("a JPEG segment has a bad length")
        if marker in _SOF:
            height, width = s.u(pos + 3, 2), s.u(pos + 5, 2)
            if height == 0:
                raise UnknownSize("its JPEG height is given after the image data (DNL), which is not read")
            return Declared("JPEG", width, height)
        pos += length
    raise UnknownSize("no JPEG frame header among its first 65536 segments")


def _jpeg_marker(s: _Source, pos: int) -> tuple[int, int]:
    """The next marker at or after ``pos`` and the offset after it: libjpeg's next_marker, which skips
    stray bytes before an 0xFF, fill bytes, and FF 00 (no marker)."""
    while True:
        block = s.upto(pos, 65536)
        at = block.find(b"\xff")
        if at < 0:
            if len(block) < 65536:
                raise UnknownSize("no JPEG frame header before the file ends")
            pos += len(block)
            continue
        pos += at
        while s.take(pos, 1) == b"\xff":
            pos += 1
        marker = s.take(pos, 1)[0]
        pos += 1
        if marker:
            return marker, pos


# --- PNG, GIF, BMP, Sun raster, WebP ----------------------------------------------------------------

def _png(s: _Source) -> Declared:
    if s.take(12, 4) != b"IHDR":
        raise UnknownSize("its first PNG chunk is not IHDR")
    return Declared("PNG", s.u(16, 4), s.u(20, 4))


def _gif(s: _Source) -> Declared:
    return Declared("GIF", s.u(6, 2, "little"), s.u(8, 2, "little"))


def _bmp(s: _Source) -> Declared:
    header = s.u(14, 4, "little")
    if header == 12:  # OS/2 1.x
        return Declared("BMP", s.u(18, 2, "little"), s.u(20, 2, "little"))
    if header < 40:
        raise UnknownSize(f"its BMP header has an unknown size ({header})")
    width = int.from_bytes(s.take(18, 4), "little", signed=True)
    height = int.from_bytes(s.take(22, 4), "little", signed=True)
    return Declared("BMP", width, abs(height))  # a negative height is a top-down image


def _sun_raster(s: _Source) -> Declared:
    return Declared("Sun raster", s.u(4, 4), s.u(8, 4))


def _webp(s: _Source) -> Declared:
    chunk = s.take(12, 4)
    if chunk == b"VP8 ":
        if s.take(23, 3) != b"\x9d\x01\x2a":
            raise UnknownSize("its WebP (VP8) frame has no start code")
        return Declared("WebP", s.u(26, 2, "little") & 0x3FFF, s.u(28, 2, "little") & 0x3FFF)
    if chunk == b"VP8L":
        if s.take(20, 1) != b"\x2f":
            raise UnknownSize("its WebP (lossless) stream has no signature")
        bits = s.u(21, 4, "little")
        return Declared("WebP", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1)
    if chunk == b"VP8X":  # the canvas, which every frame of an animation lies within
        return Declared("WebP", s.u(24, 3, "little") + 1, s.u(27, 3, "little") + 1)
    raise UnknownSize(f"its first WebP chunk is {chunk!r}, not VP8, VP8L or VP8X")


# --- TIFF -------------------------------------------------------------------------------------------

_TIFF_SIZE_TAGS = {256: "width", 257: "height", 322: "tile_width", 323: "tile_height"}


def _tiff(s: _Source) -> Declared:
    order = "little" if s.take(0, 2) == b"II" else "big"
    version = s.u(2, 2, order)
    if version == 42:
        ifd, count_size, entry_size, value_size = s.u(4, 4, order), 2, 12, 4
    else:  # BigTIFF
        if s.u(4, 2, order) != 8:
            raise UnknownSize("its BigTIFF header has a bad offset size")
        ifd, count_size, entry_size, value_size = s.u(8, 8, order), 8, 20, 8
    entries = s.u(ifd, count_size, order)
    if entries > 4096:
        raise UnknownSize(f"its first TIFF directory claims {entries} entries")
    table = s.take(ifd + count_size, entries * entry_size)
    values: dict[str, int] = {}
    for i in range(entries):
        entry = table[i * entry_size:(i + 1) * entry_size]
        tag, kind = int.from_bytes(entry[:2], order), int.from_bytes(entry[2:4], order)  # type: ignore[arg-type]
        if tag not in _TIFF_SIZE_TAGS:
            continue
        width = {3: 2, 4: 4, 16: 8}.get(kind)  # SHORT, LONG, LONG8: the value lies in the entry
        if width is None or width > value_size:
            raise UnknownSize(f"its TIFF tag {tag} has an unexpected type ({kind})")
        # A value that fits lies in the entry's last field, from its first byte.
        values[_TIFF_SIZE_TAGS[tag]] = int.from_bytes(entry[-value_size:][:width], order)  # type: ignore[arg-type]
    if "width" not in values or "height" not in values:
        raise UnknownSize("its first TIFF directory has no image width or height")
    tile = values.get("tile_width", 0) * values.get("tile_height", 0)  # OpenCV decodes a tile at a time
    return Declared("TIFF", values["width"], values["height"], tile)


# --- PBM, PGM, PPM, PAM, PFM, Radiance HDR (codedheaders) ----------------------------------------

def _text(reader, name: str, limit: int = 4096):
    return lambda s: Declared(name, *reader(s.upto(0, limit)))


# --- OpenEXR ----------------------------------------------------------------------------------------

def _exr(s: _Source) -> Declared:
    multipart = bool(s.u(4, 4, "little") & 0x1000)
    pos, windows, tile = 8, [], 0
    for _ in range(1024):  # one header, or one per part
        for _ in range(1024):
            name = _cstring(s, pos)
            if not name:
                pos += 1
                break
            kind = _cstring(s, pos + len(name) + 1)
            pos += len(name) + len(kind) + 2
            size = s.u(pos, 4, "little")
            pos += 4
            if name == b"dataWindow" and kind == b"box2i":
                x0, y0, x1, y1 = (int.from_bytes(s.take(pos + 4 * i, 4), "little", signed=True) for i in range(4))
                windows.append((x1 - x0 + 1, y1 - y0 + 1))
            elif name == b"tiles" and kind == b"tiledesc":
                tile = max(tile, s.u(pos, 4, "little") * s.u(pos + 4, 4, "little"))
            pos += size
        else:
            raise UnknownSize("its EXR header does not end")
        if not multipart or s.upto(pos, 1) in (b"\0", b""):
            break
    if not windows:
        raise UnknownSize("its EXR header has no dataWindow")
    if any(w <= 0 or h <= 0 for w, h in windows):
        raise UnknownSize("its EXR header has an empty dataWindow")
    width, height = max(windows, key=lambda wh: wh[0] * wh[1])
    return Declared("OpenEXR", width, height, tile)


def _cstring(s: _Source, pos: int) -> bytes:
    data = s.upto(pos, 256)
    end = data.find(b"\0")
    if end < 0:
        raise UnknownSize("its EXR header has a name without an end")
    return data[:end]


# --- JPEG 2000 --------------------------------------------------------------------------------------

def _siz(s: _Source, pos: int) -> tuple[int, int, int]:
    """(width, height, components) from a codestream's SIZ segment at ``pos`` (after SOC)."""
    if s.take(pos, 2) != b"\xff\x51":
        raise UnknownSize("its JPEG 2000 codestream has no SIZ segment")
    x, y, x0, y0 = (s.u(pos + 6 + 4 * i, 4) for i in range(4))
    return x - x0, y - y0, s.u(pos + 38, 2)


def _j2k(s: _Source) -> Declared:
    width, height, components = _siz(s, 2)
    return _jpeg2000(width, height, components, 0)


def _jp2(s: _Source) -> Declared:
    header, stream = None, None
    for kind, start, end in _boxes(s, 0, None):
        if kind == b"jp2h":
            for inner, at, _ in _boxes(s, start, end):
                if inner == b"ihdr":
                    header = (s.u(at + 4, 4), s.u(at, 4))
        elif kind == b"jp2c":
            if s.take(start, 2) != b"\xff\x4f":
                raise UnknownSize("its JPEG 2000 codestream has no start marker")
            stream = _siz(s, start + 2)
            break
    if stream is None:
        raise UnknownSize("its JP2 file has no codestream")
    # OpenJPEG decodes the codestream's size; the JP2 header's, if larger, is counted too.
    return _jpeg2000(*stream, header[0] * header[1] if header else 0)


def _jpeg2000(width: int, height: int, components: int, other: int) -> Declared:
    if components > 4:
        raise UnknownSize(f"its JPEG 2000 codestream declares {components} components")
    return Declared("JPEG 2000", width, height, other)


def _boxes(s: _Source, pos: int, end: int | None, limit: int = 256):
    """(type, data start, data end) of the ISO boxes from ``pos`` to ``end`` (None: the file's end)."""
    for _ in range(limit):
        if end is not None and pos + 8 > end:
            return
        head = s.upto(pos, 16)
        if len(head) < 8:
            return
        size, kind, start = int.from_bytes(head[:4], "big"), head[4:8], pos + 8
        if size == 1:
            if len(head) < 16:
                raise UnknownSize("a box of its header is cut short")
            size, start = int.from_bytes(head[8:16], "big"), pos + 16
        stop = (end if end is not None else 1 << 62) if size == 0 else pos + size
        if stop < start or (end is not None and stop > end):
            raise UnknownSize(f"its {kind!r} box has a bad size")
        yield kind, start, stop
        if size == 0:
            return
        pos = stop
    raise UnknownSize(f"more than {limit} boxes in one place of its header")


# --- AVIF (ISO base media file format with AV1) -----------------------------------------------------

_CONTAINERS = {b"meta": 4, b"iprp": 0, b"ipco": 0, b"moov": 0, b"trak": 0, b"mdia": 0, b"minf": 0, b"stbl": 0,
               b"stsd": 8}
"""Boxes whose children are walked, with the bytes before the first child (a full box's version)."""


def _is_avif(head: bytes) -> bool:
    if head[4:8] != b"ftyp":
        return False
    size = int.from_bytes(head[:4], "big")
    brands = [head[8:12]] + [head[i:i + 4] for i in range(16, min(size, len(head)) - 3, 4)]
    return b"avif" in brands or b"avis" in brands


def _avif(s: _Source) -> Declared:
    sizes: list[tuple[int, int]] = []
    coded = 0

    def walk(start: int, end: int | None, depth: int) -> None:
        nonlocal coded
        for kind, at, stop in _boxes(s, start, end, limit=4096):
            if kind == b"ispe":  # an item's size: the largest is the grid, or the image
                sizes.append((s.u(at + 4, 4), s.u(at + 8, 4)))
            elif kind == b"tkhd":  # a sequence's track: 16.16 fixed point
                offset = at + (88 if s.take(at, 1) == b"\x01" else 76)
                sizes.append((s.u(offset, 4) >> 16, s.u(offset + 4, 4) >> 16))
            elif kind == b"av01":  # a sample entry: a visual sample entry's width and height
                sizes.append((s.u(at + 24, 2), s.u(at + 26, 2)))
                walk(at + 78, stop, depth + 1)
            elif kind == b"av1C":  # the AV1 sequence header a decoder will follow
                size = av1_sequence_size(s.upto(at + 4, min(stop - at - 4, 1024)))
                if size is not None:
                    coded = max(coded, size[0] * size[1])
            elif kind in _CONTAINERS and depth < 8:
                walk(at + _CONTAINERS[kind], stop, depth + 1)

    walk(0, None, 0)
    if not sizes:
        raise UnknownSize("its AVIF header declares no image size (no ispe)")
    width, height = max(sizes, key=lambda wh: wh[0] * wh[1])
    return Declared("AVIF", width, height, coded)


# --- the signatures, as OpenCV's decoders check them ------------------------------------------------

def _space(byte: bytes) -> bool:
    return byte in (b" ", b"\t", b"\n", b"\r", b"\v", b"\f")


_FORMATS = [
    (lambda h: h.startswith(b"\xff\xd8\xff"), _jpeg),
    (lambda h: h.startswith(b"\x89PNG\r\n\x1a\n"), _png),
    (lambda h: h[:4] in (b"II*\0", b"MM\0*", b"II+\0", b"MM\0+"), _tiff),
    (lambda h: h[:4] == b"RIFF" and h[8:12] == b"WEBP", _webp),
    (lambda h: h.startswith(b"BM"), _bmp),
    (lambda h: h.startswith((b"GIF87a", b"GIF89a")), _gif),
    (lambda h: h[:1] == b"P" and h[1:2] in b"123456" and len(h) > 2 and _space(h[2:3]), _text(pnm_size, "PNM")),
    (lambda h: h[:2] == b"P7" and h[2:3] in (b"\n", b"\r"), _text(pam_size, "PAM")),
    (lambda h: h[:2] in (b"PF", b"Pf") and _space(h[2:3]), _text(pfm_size, "PFM")),
    (lambda h: h.startswith((b"#?RGBE", b"#?RADIANCE")), _text(radiance_size, "Radiance HDR", 65536)),
    (lambda h: h.startswith(b"\x76\x2f\x31\x01"), _exr),
    (lambda h: h.startswith(b"\x00\x00\x00\x0cjP  \r\n\x87\n"), _jp2),
    (lambda h: h.startswith(b"\xff\x4f\xff\x51"), _j2k),
    (lambda h: h.startswith(b"\x59\xa6\x6a\x95"), _sun_raster),
    (_is_avif, _avif),
]
