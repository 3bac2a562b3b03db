"""The frame sizes a video's coded stream declares, read packet by packet without decoding a frame.

OpenCV opens a video at the size of its first frames and scales every later frame to it, so a video
whose frames change size would be counted at a size that is not theirs, and a later frame far larger
than the first would be decoded whole. The packets' headers say each size first: the sequence
headers of H.264 and HEVC (SPS), MPEG-1/2 and MPEG-4 Part 2, the key frames of VP8 and VP9, AV1's
sequence header (its largest frame) and each frame of Motion JPEG. Other codecs are not read here.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterator
from pathlib import Path

import cv2

from ..core.codedheaders import BadHeader, BitReader, av1_sequence_size
from ..core.imagesize import UnknownSize, declared_size

log = logging.getLogger(__name__)

Size = tuple[int, int]


def _fourcc(capture: cv2.VideoCapture) -> str:
    code = int(capture.get(cv2.CAP_PROP_FOURCC)) & 0xFFFFFFFF
    return bytes((code >> (8 * i)) & 0xFF for i in range(4)).decode("latin-1").lower()


def coded_sizes(path: Path) -> tuple[str, list[tuple[int, Size]]] | None:
    """The codec and, for each packet whose headers declare a frame size different from the one
    before, (its position, (width, height)); None when the codec is not one read here or the packets
    cannot be read on their own. The first entry is the stream's first declared size."""
    capture = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)
    try:
        if not capture.isOpened():
            return None
        codec = _fourcc(capture)
        parser = _parser(codec)
        if parser is None or not capture.set(cv2.CAP_PROP_FORMAT, -1):  # -1: packets, not frames
            return None
        changes: list[tuple[int, Size]] = []

        def note(position: int, data: bytes) -> None:
            try:
                for size in parser(data):
                    if not changes or changes[-1][1] != size:
                        changes.append((position, size))
            except (UnknownSize, BadHeader) as exc:  # a damaged packet: the decoder says so in its turn
                log.debug("%s: packet %d: %s", path, position, exc)

        extra_index = int(capture.get(cv2.CAP_PROP_CODEC_EXTRADATA_INDEX))
        if extra_index:
            ok, extra = capture.retrieve(flag=extra_index)
            if ok and extra is not None and extra.size:
                note(0, extra.tobytes())
        position = 0
        while capture.grab():
            ok, packet = capture.retrieve()
            if ok and packet is not None and packet.size:
                note(position, packet.tobytes())
            position += 1
        return codec, changes
    except cv2.error as exc:
        log.debug("%s: frame sizes not read from the packets (%s)", path, exc)
        return None
    finally:
        capture.release()


def _parser(codec: str) -> Callable[[bytes], Iterator[Size]] | None:
    if codec in ("h264", "avc1", "avc3", "x264", "davc"):
        return _h264
    if codec in ("hevc", "hvc1", "hev1", "h265", "x265"):
        return _hevc
    if codec in ("mjpg", "avrn", "ljpg", "jpgl", "mjpa", "jpeg", "dmb1"):
        return _mjpeg
    if codec.startswith("mpg") or codec in ("pim1", "mp2v", "mpgv", "mpeg"):
        return _mpeg12
    if codec in ("fmp4", "xvid", "divx", "dx50", "mp4v", "m4s2", "dx40", "3iv2"):
        return _mpeg4
    if codec == "vp80":
        return _vp8
    if codec == "vp90":
        return _vp9
    if codec == "av01":
        return _av1
    return None


# --- start-code streams ---------------------------------------------------------------------------

def _units(data: bytes, first: Callable[[int], bool]) -> Iterator[bytes]:
    """The units after each 00 00 01 start code whose next byte passes ``first`` (up to 4 KB each)."""
    pos = data.find(b"\x00\x00\x01")
    while pos >= 0 and pos + 3 < len(data):
        nxt = data.find(b"\x00\x00\x01", pos + 3)
        if first(data[pos + 3]):
            yield data[pos + 3:(nxt if nxt >= 0 else len(data))][:4096]
        pos = nxt


def _rbsp(unit: bytes) -> bytes:
    return re.sub(b"\x00\x00\x03", b"\x00\x00", unit)


def _h264(data: bytes) -> Iterator[Size]:
    for unit in _units(data, lambda b: b & 0x1F == 7):
        yield _h264_sps(BitReader(_rbsp(unit[1:])))


def _h264_sps(r: BitReader) -> Size:
    profile = r.bits(8)
    r.bits(16)  # constraint flags, level
    r.ue()  # seq_parameter_set_id
    chroma = 1
    if profile in (100, 110, 122, 244, 44, 83, 86, 118, 128, 138, 139, 134, 135):
        chroma = r.ue()
        if chroma == 3:
            r.bits(1)  # separate_colour_plane_flag
        r.ue(), r.ue()  # bit depths
        r.bits(1)
        if r.bits(1):  # seq_scaling_matrix_present_flag
            for i in range(8 if chroma != 3 else 12):
                if r.bits(1):
                    last, following = 8, 8
                    for _ in range(16 if i < 6 else 64):
                        if following:
                            following = (last + r.se()) % 256
                        last = following or last
    r.ue()  # log2_max_frame_num_minus4
    order = r.ue()
    if order == 0:
        r.ue()
    elif order == 1:
        r.bits(1), r.se(), r.se()
        for _ in range(r.ue()):
            r.se()
    r.ue(), r.bits(1)  # max_num_ref_frames, gaps
    width_mbs, height_units = r.ue() + 1, r.ue() + 1
    frames_only = r.bits(1)
    if not frames_only:
        r.bits(1)
    r.bits(1)  # direct_8x8_inference_flag
    width, height = width_mbs * 16, height_units * 16 * (2 - frames_only)
    if r.bits(1):  # frame_cropping_flag
        unit_x = 1 if chroma in (0, 3) else 2
        unit_y = (1 if chroma in (0, 3) or chroma == 2 else 2) * (2 - frames_only)
        left, right, top, bottom = r.ue(), r.ue(), r.ue(), r.ue()
        width, height = width - unit_x * (left + right), height - unit_y * (top + bottom)
    return width, height


def _hevc(data: bytes) -> Iterator[Size]:
    for unit in _units(data, lambda b: (b >> 1) & 0x3F == 33):
        yield _hevc_sps(BitReader(_rbsp(unit[2:])))


def _hevc_sps(r: BitReader) -> Size:
    r.bits(4)  # sps_video_parameter_set_id
    sub_layers = r.bits(3)
    r.bits(1)
    r.bits(96)  # general profile, tier and level
    present = [(r.bits(1), r.bits(1)) for _ in range(sub_layers)]
    if sub_layers:
        r.bits(2 * (8 - sub_layers))
    for profile, level in present:
        r.bits(88 * profile + 8 * level)
    r.ue()  # sps_seq_parameter_set_id
    chroma = r.ue()
    if chroma == 3:
        r.bits(1)
    width, height = r.ue(), r.ue()
    if r.bits(1):  # conformance_window_flag
        unit_x, unit_y = (2, 2) if chroma == 1 else ((2, 1) if chroma == 2 else (1, 1))
        left, right, top, bottom = r.ue(), r.ue(), r.ue(), r.ue()
        width, height = width - unit_x * (left + right), height - unit_y * (top + bottom)
    return width, height


def _mpeg12(data: bytes) -> Iterator[Size]:
    pos = data.find(b"\x00\x00\x01\xb3")
    while pos >= 0:
        head = data[pos + 4:pos + 7]
        if len(head) < 3:
            raise UnknownSize("an MPEG sequence header is cut short")
        width, height = head[0] << 4 | head[1] >> 4, (head[1] & 0xF) << 8 | head[2]
        after = data.find(b"\x00\x00\x01", pos + 4)
        if after >= 0 and data[after + 3:after + 4] == b"\xb5" and len(data) >= after + 8 and data[after + 4] >> 4 == 1:
            r = BitReader(data[after + 4:after + 8])  # MPEG-2's sequence extension: two more bits of each
            r.bits(4 + 8 + 1 + 2)
            width, height = width | r.bits(2) << 12, height | r.bits(2) << 12
        yield width, height
        pos = data.find(b"\x00\x00\x01\xb3", pos + 4)


def _mpeg4(data: bytes) -> Iterator[Size]:
    for unit in _units(data, lambda b: 0x20 <= b <= 0x2F):  # video object layers
        size = _mpeg4_vol(BitReader(unit[1:]))
        if size is not None:
            yield size


def _mpeg4_vol(r: BitReader) -> Size | None:
    r.bits(1 + 8)  # random_accessible_vol, video_object_type_indication
    verid = 1
    if r.bits(1):  # is_object_layer_identifier
        verid = r.bits(4)
        r.bits(3)
    if r.bits(4) == 15:  # aspect_ratio_info: extended
        r.bits(16)
    if r.bits(1):  # vol_control_parameters
        r.bits(3)
        if r.bits(1):  # vbv_parameters
            r.bits(15 + 1 + 15 + 1 + 15 + 1 + 3 + 11 + 1 + 15 + 1)
    shape = r.bits(2)
    if shape == 3 and verid != 1:
        r.bits(4)
    r.bits(1)
    resolution = r.bits(16)
    r.bits(1)
    if r.bits(1):  # fixed_vop_rate
        r.bits(max(1, (resolution - 1).bit_length()))
    if shape != 0:  # not rectangular: no size here
        return None
    r.bits(1)
    width = r.bits(13)
    r.bits(1)
    return width, r.bits(13)


# --- frame headers --------------------------------------------------------------------------------

def _mjpeg(data: bytes) -> Iterator[Size]:
    if data.startswith(b"\xff\xd8"):
        declared = declared_size(data)
        yield declared.width, declared.height


def _vp8(data: bytes) -> Iterator[Size]:
    if len(data) >= 10 and not data[0] & 1 and data[3:6] == b"\x9d\x01\x2a":  # a key frame
        yield int.from_bytes(data[6:8], "little") & 0x3FFF, int.from_bytes(data[8:10], "little") & 0x3FFF


def _vp9(data: bytes) -> Iterator[Size]:
    r = BitReader(data[:64])
    if r.bits(2) != 2:  # frame_marker
        return
    profile = r.bits(1) | r.bits(1) << 1
    if profile == 3:
        r.bits(1)
    if r.bits(1) or r.bits(1):  # show_existing_frame; frame_type 1 is not a key frame
        return
    r.bits(2)  # show_frame, error_resilient_mode
    if r.bits(24) != 0x498342:
        return
    if profile >= 2:
        r.bits(1)
    if r.bits(3) != 7:  # color_space other than RGB
        r.bits(1)
        if profile in (1, 3):
            r.bits(3)
    elif profile in (1, 3):
        r.bits(1)
    yield r.bits(16) + 1, r.bits(16) + 1


def _av1(data: bytes) -> Iterator[Size]:
    size = av1_sequence_size(data)
    if size is not None:
        yield size
