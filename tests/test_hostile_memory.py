"""A small file must not cost gigabytes (issue 53, items 5-8 and a video's frame sizes of 11).

Each crafted file (tests/hostile_files.py, shared with the robustness bench) goes through the command
that reads it, in a child process whose peak memory is measured: exit 2, one line naming the file,
and under a gigabyte. The header readers behind the one size rule are checked format by format.
"""

from __future__ import annotations

import struct
import zipfile
import zlib
from pathlib import Path

import cv2
import hostile_files
import numpy as np
import pytest

from fruitapp.core.errors import InputError
from fruitapp.core.imagesize import UnknownSize, declared_size, declared_size_of_file
from fruitapp.inputs.frames import MAX_FRAME_PIXELS, FrameTooLarge, image_size, read_image


@pytest.fixture(scope="module")
def crafted(tmp_path_factory) -> dict[str, hostile_files.Case]:
    run = hostile_files.counted_run(tmp_path_factory.mktemp("counted"))
    cases = hostile_files.write_cases(tmp_path_factory.mktemp("crafted"), run)
    assert [c.id for c in cases] == [*hostile_files.CASE_IDS, *hostile_files.RUN_CASE_IDS]
    return {c.id: c for c in cases}


@pytest.mark.parametrize("case_id", [*hostile_files.CASE_IDS, *hostile_files.RUN_CASE_IDS])
def test_a_small_file_declaring_gigabytes_is_refused_in_one_line(crafted, case_id):
    case = crafted[case_id]
    assert case.culprit.stat().st_size < 20 << 20  # small on disk
    outcome = hostile_files.run_case(case)
    assert outcome.exit == hostile_files.EXIT_ERROR, outcome.stderr
    assert hostile_files.one_line(outcome) and "Traceback" not in outcome.stderr, outcome.stderr
    assert str(case.culprit) in outcome.stderr and case.message in outcome.stderr, outcome.stderr
    assert outcome.peak_mb < hostile_files.MAX_PEAK_MB, f"{case.name}: {outcome.peak_mb:.0f} MB"


# --- the header readers, format by format ---------------------------------------------------------

def _encoded(ext: str, image: np.ndarray, params: tuple = ()) -> bytes:
    ok, data = cv2.imencode(ext, image, list(params))
    assert ok, ext
    return data.tobytes()


RGB = (np.random.default_rng(0).random((37, 53, 3)) * 255).astype(np.uint8)
WRITTEN = [(".jpg", RGB, ()), (".jpg", RGB, (cv2.IMWRITE_JPEG_PROGRESSIVE, 1)), (".png", RGB, ()),
           (".png", RGB.astype(np.uint16), ()), (".tif", RGB, ()), (".tif", RGB.astype(np.uint16), ()),
           (".webp", RGB, ()), (".webp", RGB, (cv2.IMWRITE_WEBP_QUALITY, 101)), (".bmp", RGB, ()), (".ppm", RGB, ()),
           (".pgm", RGB[..., 0], ()), (".pbm", RGB[..., 0], ()), (".pam", RGB, ()),
           (".pfm", RGB.astype(np.float32), ()),
           (".hdr", RGB.astype(np.float32) / 255, ()), (".jp2", RGB, ()), (".ras", RGB, ()), (".gif", RGB, ()),
           (".avif", RGB, ())]


@pytest.mark.parametrize("ext, image, params", WRITTEN, ids=[f"{w[0]}-{i}" for i, w in enumerate(WRITTEN)])
def test_every_format_opencv_writes_has_its_size_read_from_its_header(tmp_path, ext, image, params):
    data = _encoded(ext, image, params)
    decoded = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    declared = declared_size(data)
    assert (declared.width, declared.height) == (decoded.shape[1], decoded.shape[0]) == (53, 37)
    named = tmp_path / "not-what-it-says.jpg"  # the bytes tell the format, not the suffix
    named.write_bytes(data)
    assert declared_size_of_file(named) == declared
    assert image_size(named) == (53, 37)


def _bmp(width: int, height: int) -> bytes:
    return b"BM" + bytes(12) + struct.pack("<Iii", 40, width, -height) + bytes(64)


def _jpeg(width: int, height: int) -> bytes:
    app = b"\xff\xe1" + struct.pack(">H", 2 + 300) + bytes(300)  # a large EXIF segment before the frame
    return b"\xff\xd8" + app + b"\xff\xc2" + struct.pack(">HBHHB", 11, 8, height, width, 1) + b"\x01\x11\x00"


def _j2k(width: int, height: int) -> bytes:
    siz = struct.pack(">HHIIIIIIIIH", 41, 0, width, height, 0, 0, width, height, 0, 0, 3)
    return b"\xff\x4f\xff\x51" + siz + bytes(9)


def _jp2(width: int, height: int) -> bytes:
    ihdr = struct.pack(">I4sIIHBBBB", 22, b"ihdr", 10, 10, 3, 7, 7, 0, 0)  # the JP2 header lies: 10x10
    return (b"\x00\x00\x00\x0cjP  \r\n\x87\n" + struct.pack(">I4s", 20, b"ftyp") + b"jp2 " + bytes(4) + b"jp2 "
            + struct.pack(">I4s", 8 + len(ihdr), b"jp2h") + ihdr
            + struct.pack(">I4s", 0, b"jp2c") + _j2k(width, height))


def _avif(width: int, height: int) -> bytes:
    def box(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", 8 + len(body)) + kind + body

    ispe = box(b"ispe", bytes(4) + struct.pack(">II", width, height))
    meta = box(b"meta", bytes(4) + box(b"hdlr", bytes(24)) + box(b"iprp", box(b"ipco", ispe)))
    return box(b"ftyp", b"avif" + bytes(4) + b"mif1avif") + meta + box(b"mdat", bytes(16))


def _exr(width: int, height: int) -> bytes:
    def attribute(name: bytes, kind: bytes, value: bytes) -> bytes:
        return name + b"\0" + kind + b"\0" + struct.pack("<i", len(value)) + value

    window = struct.pack("<iiii", 0, 0, width - 1, height - 1)
    return (b"\x76\x2f\x31\x01" + struct.pack("<I", 2) + attribute(b"channels", b"chlist", b"R\0" + bytes(17))
            + attribute(b"dataWindow", b"box2i", window) + attribute(b"displayWindow", b"box2i", window) + b"\0")


def _big_tiff(width: int, height: int) -> bytes:
    entries = [(256, 16, width), (257, 16, height), (258, 3, 8), (277, 3, 1)]
    ifd = struct.pack("<Q", len(entries)) + b"".join(struct.pack("<HHQQ", t, k, 1, v) for t, k, v in entries)
    return b"II+\0" + struct.pack("<HHQ", 8, 0, 16) + ifd + bytes(8)


def _hdr_long_header(width: int, height: int) -> bytes:
    # Lines past 127 bytes are read in pieces, as OpenCV's fgets reads them.
    return (b"#?RADIANCE\n# " + b"x" * 300 + b"\nFORMAT=32-bit_rle_rgbe\nEXPOSURE=1.0\n\n"
            + f"-Y {height} +X {width}\n".encode() + bytes(64))


CRAFTED = {
    "JPEG (SOF after an EXIF segment)": _jpeg,
    "PNG": hostile_files.png_header,
    "BMP (top-down)": _bmp,
    "GIF": lambda w, h: b"GIF89a" + struct.pack("<HH", w, h) + bytes(8),
    "WebP VP8X": lambda w, h: b"RIFF" + bytes(4) + b"WEBPVP8X" + bytes(8) + (w - 1).to_bytes(3, "little")
    + (h - 1).to_bytes(3, "little") + bytes(8),
    "WebP VP8L": lambda w, h: b"RIFF" + bytes(4) + b"WEBPVP8L" + bytes(4) + b"\x2f"
    + ((w - 1) | (h - 1) << 14).to_bytes(4, "little") + bytes(8),
    "PGM with a comment": lambda w, h: f"P5\n# made by hand\n{w} {h}\n255\n".encode() + bytes(16),
    # OpenCV ends a comment at a carriage return: "1 1" on the next line is not the size
    "PGM whose comment ends at a carriage return": lambda w, h: f"P5 #c\r{w} {h}\n1 1\n255\n".encode() + bytes(16),
    # libjpeg skips stray bytes before a marker, so the frame header after them is the one it decodes
    "JPEG with stray bytes before its frame header": lambda w, h: _jpeg(w, h).replace(b"\xff\xc2", b"\0\0junk\xff\xc2"),
    "PAM": lambda w, h: f"P7\nWIDTH {w}\nHEIGHT {h}\nDEPTH 3\nMAXVAL 255\nTUPLTYPE RGB\nENDHDR\n".encode() + bytes(16),
    "PFM": lambda w, h: f"PF\n{w} {h}\n-1.0\n".encode() + bytes(16),
    "Radiance HDR with long lines": _hdr_long_header,
    "Sun raster": lambda w, h: b"\x59\xa6\x6a\x95" + struct.pack(">IIIIIII", w, h, 24, 0, 1, 0, 0) + bytes(16),
    "JPEG 2000 codestream": _j2k,
    "JP2 whose header says less than its codestream": _jp2,
    "AVIF": _avif,
    "OpenEXR": _exr,
    "BigTIFF": _big_tiff,
}


@pytest.mark.parametrize("kind", CRAFTED)
def test_a_frame_of_any_format_declaring_too_many_pixels_is_refused_before_decoding(tmp_path, monkeypatch, kind):
    data = CRAFTED[kind](16000, 12000)  # within every format's fields (VP8L: 14 bits a side)
    declared = declared_size(data)
    assert (declared.width, declared.height) == (16000, 12000)
    path = tmp_path / "frame.png"
    path.write_bytes(data)
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("decoded a file it should have refused"))
    with pytest.raises(FrameTooLarge, match=r"16000x12000 \(192 MP\), above the 40 MP"):
        read_image(path)
    with pytest.raises(FrameTooLarge, match="16000x12000"):
        image_size(path)
    assert declared_size(CRAFTED[kind](640, 480)).pixels == 640 * 480  # and a frame of a usual size passes


@pytest.mark.parametrize("data, why", [
    (b"", "no image format"), (b"GIF87a\x01", "cut short"), (b"\x89PNG\r\n\x1a\n" + bytes(4), "cut short"),
    (b"\xff\xd8\xff\xe0\x00\x10JFIF\x00" + bytes(9) + b"\xff\xda\x00\x02", "image data starts before any frame"),
    (b"\xff\xd8\xff\xc0\x00\x0b\x08\x00\x00\x00\x10\x01", "height is given after the image data"),
    (b"#?RADIANCE\n\n-Y 10 +X 10\n", "no FORMAT"), (b"P7\nWIDTH 4\nHEIGHT 4\nDEPTH 300\nENDHDR\n", "300 channels"),
    (b"II*\0" + struct.pack("<IH", 8, 1) + struct.pack("<HHII", 256, 2, 1, 9) + bytes(4), "unexpected type"),
    (b"plain text named .jpg", "no image format"),
])
def test_a_frame_whose_size_cannot_be_known_is_not_decoded_but_named(tmp_path, monkeypatch, data, why):
    with pytest.raises(UnknownSize, match=why):
        declared_size(data)
    path = tmp_path / "frame.jpg"
    path.write_bytes(data)
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("decoded an image of unknown size"))
    with pytest.raises(InputError, match=f"frame.jpg: not a readable image .*{why}") as error:
        read_image(path)
    assert not isinstance(error.value, FrameTooLarge)  # a sequence skips it and says so, as a corrupt frame


def test_frames_at_the_pixel_limit_are_still_read(tmp_path):
    width = 8000
    height = MAX_FRAME_PIXELS // width
    path = tmp_path / "big.png"
    cv2.imwrite(str(path), np.zeros((height, width), np.uint8))
    assert read_image(path, cv2.IMREAD_GRAYSCALE).shape == (height, width)


# --- labels, caches and models --------------------------------------------------------------------

def test_a_coco_rle_mask_beyond_any_image_is_refused_before_it_is_decoded(tmp_path, monkeypatch):
    from pycocotools import mask as coco_mask

    from fruitapp.segment.labels import read_coco

    path = tmp_path / "coco.json"
    path.write_text('{"images": [{"id": 1, "file_name": "a.png", "width": 40000, "height": 40000}], "annotations": '
                    '[{"image_id": 1, "segmentation": {"size": [40000, 40000], "counts": [1600000000]}}]}')
    monkeypatch.setattr(coco_mask, "decode", lambda *a: pytest.fail("decoded a 1.6 GB mask"))
    with pytest.raises(InputError, match=r"annotations\[0\]: RLE mask is 40000x40000 \(1600 MP\), above the 40 MP"):
        read_coco(path)
    # Given the folder's images, only their annotations are read, each image checked against its size first.
    assert len(read_coco(path, {"b": (400, 300)})["a"]) == 0
    with pytest.raises(InputError, match=r"images\[0\]: labels are for a 40000x40000 image, the image a is 400x300"):
        read_coco(path, {"a": (400, 300)})


def test_a_mask_of_another_size_is_refused_from_its_header(tmp_path, monkeypatch):
    from fruitapp.segment.labels import read_mask

    path = tmp_path / "m.png"
    path.write_bytes(hostile_files.png_header(3000, 2000))
    monkeypatch.setattr(cv2, "imdecode", lambda *a: pytest.fail("decoded a mask of the wrong size"))
    with pytest.raises(InputError, match="mask is 3000x2000 but its image is 400x300"):
        read_mask(path, 400, 300)


def _npz_with(tmp_path: Path, member: tuple) -> Path:
    path = tmp_path / "tracks.npz"
    np.savez_compressed(path, ids=np.arange(5), boxes=np.zeros((5, 4)))
    members = hostile_files.zip_members(path)
    path.write_bytes(hostile_files.zip_bytes([(members[0][0], *member)] + members[1:]))
    return path


DEEP = hostile_files.npy_header((1 << 40,)) + bytes(8)
GIB = hostile_files.npy_header((1 << 30,), "|u1")


@pytest.mark.parametrize("member, why", [
    ((zipfile.ZIP_DEFLATED, hostile_files.deflated_zeros(GIB, 1 << 30), 0, len(GIB) + (1 << 30)),
     r"its arrays unpack to 1,07\d,\d{3},\d{3} bytes, more than the 536,870,912"),
    ((zipfile.ZIP_STORED, DEEP, zlib.crc32(DEEP), len(DEEP)), r"declares \(1099511627776,\) float64 .* but holds 8"),
    ((zipfile.ZIP_STORED, b"not an array", zlib.crc32(b"not an array"), 12), "magic string is not correct"),
    ((zipfile.ZIP_BZIP2, bytes(10), 0, 10), "compressed in a way numpy does not write"),
], ids=["unpacks-to-1gib", "shape-2-40", "not-npy", "bzip2"])
def test_a_damaged_npz_cache_is_refused_from_its_declared_sizes(tmp_path, member, why):
    from fruitapp.core.atomic import load_npz, npz_damage

    path = _npz_with(tmp_path, member)
    assert path.stat().st_size < 2 << 20
    with pytest.raises(ValueError, match=why):
        load_npz(path)
    assert npz_damage(path) is not None and "ValueError" in npz_damage(path)


def test_an_npz_cache_as_numpy_writes_it_reads_back(tmp_path):
    from fruitapp.core.atomic import load_npz, npz_damage

    path = tmp_path / "ok.npz"
    arrays = {"a": np.arange(1000.0).reshape(10, 100), "b": np.array("sfm"), "c": np.zeros((0, 3), np.int32),
              "d": np.asfortranarray(np.ones((3, 4)))}
    np.savez_compressed(path, **arrays)
    assert npz_damage(path) is None
    back = load_npz(path)
    assert all(np.array_equal(back[k], v) for k, v in arrays.items())


def test_a_model_file_with_a_compressed_record_is_refused_before_torch_reads_it(tmp_path, monkeypatch):
    import torch

    from fruitapp.segment.infer import SHIPPED_MODEL, load_model

    members = hostile_files.zip_members(SHIPPED_MODEL)
    name, _, data, crc, size = members[1]
    packed = zlib.compressobj(9, zlib.DEFLATED, -15)
    path = tmp_path / "model.pt"
    path.write_bytes(hostile_files.zip_bytes([members[0], (name, zipfile.ZIP_DEFLATED,
                                                            packed.compress(data) + packed.flush(), crc, size),
                                              *members[2:]]))
    monkeypatch.setattr(torch, "load", lambda *a, **k: pytest.fail("torch read a compressed record"))
    with pytest.raises(InputError, match=f"model.pt: not a fruitapp model file: its record {name} is compressed"):
        load_model(path)


# --- videos ---------------------------------------------------------------------------------------

SPS = {  # real parameter sets, with their frames' sizes
    "h264 1920x1080 (cropped from 1088)": ("h264", "67 64 00 28 ac d9 40 78 02 27 e5 c0 44 00 00 03 00 04 00 00 03 00 "
                                                   "c8 3c 60 c6 58", (1920, 1080)),
    "h264 1440x1080 interlaced": ("h264", "67 64 00 28 AC D9 40 5A 04 4F DE 1C 20 00 00 03 00 20 00 00 06 43 E2 C5 "
                                          "B2 C0", (1440, 1080)),
    "h264 1280x720": ("h264", "67 64 00 28 ac d9 40 50 05 bb 01 10 00 00 03 00 10 00 00 03 03 c0 f1 83 19 60",
                      (1280, 720)),
    "hevc 1920x1080": ("hevc", "42 01 01 01 60 00 00 03 00 b0 00 00 03 00 00 03 00 7b a0 03 c0 80 10 e5 96 6e 49 32 b8 "
                               "04 00 00 03 00 04 00 00 03 00 50 20", (1920, 1080)),
    "hevc 320x240": ("hevc", "42 01 01 01 60 00 00 03 00 90 00 00 03 00 00 03 00 3c a0 0a 08 0f 16 59 59 a4 93 2b c0 "
                             "5a 02 00 00 03 00 02 00 00 03 00 32 10", (320, 240)),
}


@pytest.mark.parametrize("name", SPS)
def test_video_sequence_headers_give_their_frame_size(name):
    from fruitapp.inputs.videosize import _parser

    codec, text, size = SPS[name]
    assert list(_parser(codec)(b"\x00\x00\x00\x01" + bytes.fromhex(text) + b"\x00\x00\x01\x68\xee")) == [size]


def test_a_video_whose_frames_change_size_is_refused_by_its_packet_scan(tmp_path):
    from conftest import write_video

    from fruitapp.inputs.frames import VideoSource
    from fruitapp.inputs.videosize import coded_sizes

    video = write_video(tmp_path / "t1.avi", frames=8)
    assert coded_sizes(video) == ("mjpg", [(0, (64, 48))])
    assert len(VideoSource(video)) == 8
    mpeg = hostile_files.size_changing_video(tmp_path / "joined.mpg")
    assert coded_sizes(mpeg)[1] == [(0, (64, 48)), (12, (128, 96))]
    with pytest.raises(InputError, match="joined.mpg: the video's frames change size: 64x48 at first, 128x96 "
                                         "from frame_000012 on"):
        VideoSource(mpeg)


def test_a_first_frame_declaring_gigapixels_is_read_for_gps_without_an_error(tmp_path):
    from fruitapp.views.blockmap import exif_latlon

    path = tmp_path / "0000.png"
    path.write_bytes(hostile_files.png_header(60000, 60000))  # Pillow's DecompressionBombError, uncaught before
    assert exif_latlon(path) is None
