"""Readers of the headers that are not plain binary fields: bits (the Exp-Golomb numbers of H.264 and
HEVC parameter sets, AV1's sequence header, whose largest frame bounds what a decoder allocates) and
text (netpbm, PAM, PFM and Radiance HDR headers, read byte for byte as OpenCV's decoders read them,
so that the size read here is the size OpenCV would decode)."""

from __future__ import annotations

import re


class BadHeader(ValueError):
    """A header that ends, or holds something, where it cannot: its size is not known."""


class BitReader:
    """Bits of a byte string, most significant first (what video headers are written in)."""

    def __init__(self, data: bytes):
        self.data, self.pos = data, 0

    def bits(self, n: int) -> int:
        value = 0
        for _ in range(n):
            byte = self.pos >> 3
            if byte >= len(self.data):
                raise BadHeader("a coded header is cut short")
            value = value << 1 | (self.data[byte] >> (7 - (self.pos & 7))) & 1
            self.pos += 1
        return value

    def ue(self) -> int:
        """An unsigned Exp-Golomb number (H.264, HEVC)."""
        zeros = 0
        while self.bits(1) == 0:
            zeros += 1
            if zeros > 31:
                raise BadHeader("a coded header has a number past 32 bits")
        return (1 << zeros) - 1 + self.bits(zeros)

    def se(self) -> int:
        value = self.ue()
        return (value + 1) // 2 if value & 1 else -(value // 2)


def _leb128(data: bytes, pos: int) -> tuple[int, int]:
    value = 0
    for i in range(8):
        if pos + i >= len(data):
            raise BadHeader("an AV1 size field is cut short")
        value |= (data[pos + i] & 0x7F) << (7 * i)
        if not data[pos + i] & 0x80:
            return value, pos + i + 1
    raise BadHeader("an AV1 size field is too long")


def av1_sequence_size(data: bytes) -> tuple[int, int] | None:
    """The largest frame (width, height) an AV1 sequence header OBU among ``data``'s OBUs allows, or
    None when there is none."""
    pos = 0
    while pos < len(data):
        header = data[pos]
        kind, extension, has_size = (header >> 3) & 0xF, header >> 2 & 1, header >> 1 & 1
        pos += 1 + extension
        if has_size:
            size, pos = _leb128(data, pos)
        else:
            size = len(data) - pos
        if kind == 1:
            return _av1_sequence(BitReader(data[pos:pos + size]))
        pos += size
    return None


def _av1_sequence(r: BitReader) -> tuple[int, int]:
    r.bits(3)  # seq_profile
    r.bits(1)  # still_picture
    if r.bits(1):  # reduced_still_picture_header
        r.bits(5)
    else:
        delay_length = 0
        decoder_model = False
        if r.bits(1):  # timing_info_present_flag
            r.bits(32), r.bits(32)
            if r.bits(1):  # equal_picture_interval: num_ticks_per_picture_minus_1 as uvlc
                zeros = 0
                while not r.bits(1):
                    zeros += 1
                    if zeros >= 32:
                        raise BadHeader("an AV1 header has a bad number")
                r.bits(zeros)
            decoder_model = bool(r.bits(1))
            if decoder_model:
                delay_length = r.bits(5) + 1
                r.bits(32), r.bits(5), r.bits(5)
        display_delay = r.bits(1)
        for _ in range(r.bits(5) + 1):
            r.bits(12)
            if r.bits(5) > 7:
                r.bits(1)
            if decoder_model and r.bits(1):
                r.bits(delay_length), r.bits(delay_length), r.bits(1)
            if display_delay and r.bits(1):
                r.bits(4)
    width_bits, height_bits = r.bits(4) + 1, r.bits(4) + 1
    return r.bits(width_bits) + 1, r.bits(height_bits) + 1


# --- text headers, read as OpenCV's decoders read them ----------------------------------------------

_INT_MAX = (1 << 31) - 1


def _is_space(code: int) -> bool:
    return code in b" \t\n\r\v\f"


def pnm_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a PBM, PGM or PPM header (``P1`` to ``P6``): OpenCV's ReadNumber, twice."""
    pos, numbers = 2, []
    for _ in range(2):
        code, pos = _byte(data, pos)
        while not 48 <= code <= 57:
            if code == ord("#"):  # a comment, to the end of its line
                while code not in (10, 13):
                    code, pos = _byte(data, pos)
                code, pos = _byte(data, pos)
            elif _is_space(code):
                while _is_space(code):
                    code, pos = _byte(data, pos)
            else:
                raise BadHeader(f"its netpbm header holds an unexpected byte ({code:#x})")
        value = 0
        while 48 <= code <= 57:  # the byte after the digits is read too, as OpenCV reads it
            value = value * 10 + code - 48
            if value > _INT_MAX:
                raise BadHeader("its netpbm header holds a number past 2^31")
            code, pos = _byte(data, pos)
        numbers.append(value)
    return numbers[0], numbers[1]


def _byte(data: bytes, pos: int) -> tuple[int, int]:
    if pos >= len(data):
        raise BadHeader("its header is cut short (or longer than fruitapp reads)")
    return data[pos], pos + 1


def pfm_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a PFM header: two words after ``PF``, each up to the next white space."""
    words = re.match(rb"P[Ff]\s([^\s]*)\s([^\s]*)\s", data)
    if words is None or not all(w.isdigit() and len(w) <= 9 for w in words.groups()):
        raise BadHeader("its PFM header does not give a width and a height")
    return int(words.group(1)), int(words.group(2))


def pam_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a PAM header: fields once each, as OpenCV takes them, to ENDHDR."""
    fields: dict[bytes, bytes] = {}
    for line in re.split(rb"[\r\n]", data[3:]):
        words = line.split(None, 1)
        if not words or words[0].startswith(b"#"):
            continue
        if words[0] == b"ENDHDR":
            break
        if words[0] in fields:
            raise BadHeader(f"its PAM header gives {words[0].decode('latin-1')} twice")
        fields[words[0]] = words[1].strip() if len(words) > 1 else b""
    else:
        raise BadHeader("its PAM header has no ENDHDR within the bytes fruitapp reads")
    numbers = {}
    for key in (b"WIDTH", b"HEIGHT", b"DEPTH"):
        value = fields.get(key, b"")
        if not value.isdigit() or len(value) > 9:
            raise BadHeader(f"its PAM header has no number for {key.decode()}")
        numbers[key] = int(value)
    if not 1 <= numbers[b"DEPTH"] <= 4:
        raise BadHeader(f"its PAM header declares {numbers[b'DEPTH']} channels")
    return numbers[b"WIDTH"], numbers[b"HEIGHT"]


def radiance_size(text: bytes) -> tuple[int, int]:
    """(width, height) of a Radiance HDR header: OpenCV's RGBE_ReadHeader, line by line as its fgets
    into 128 bytes reads them."""
    pos = 0

    def line() -> bytes:
        nonlocal pos
        if pos >= len(text):
            raise BadHeader("its Radiance header is cut short (or longer than fruitapp reads)")
        end = text.find(b"\n", pos, pos + 127)
        end = pos + 127 if end < 0 else end + 1
        out, pos = text[pos:end], min(end, len(text))
        return out.split(b"\0", 1)[0]  # C compares strings up to a NUL

    line()
    has_format = False
    while (current := line())[:1] != b"\n":
        has_format = has_format or current == b"FORMAT=32-bit_rle_rgbe\n"
    if not has_format:
        raise BadHeader("its Radiance header has no FORMAT=32-bit_rle_rgbe line")
    match = re.match(rb"-Y\s*([+-]?\d+)\s*\+X\s*([+-]?\d+)", line())
    if match is None:
        raise BadHeader("its Radiance header has no -Y height +X width line")
    height, width = (int(v) for v in match.groups())
    # A number past 2^31 wraps in OpenCV's sscanf: it is too large here either way.
    return min(width, _INT_MAX + 1), min(height, _INT_MAX + 1)
