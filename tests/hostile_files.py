"""Files a few megabytes on disk that declare gigabytes, and the fruitapp commands that read them.

Shared by tests/test_hostile_memory.py and the robustness bench (bench/bench_robustness.py): each case
runs its command in a subprocess, which must exit 2 with one line naming the file, its peak memory
(the child's ru_maxrss) under ``MAX_PEAK_MB``. Needs only numpy and OpenCV, so the bench loads it as
a file (tests/ is not a package; hence named tuples, which need no entry in sys.modules).
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]
MAX_PEAK_MB = 1000
EXIT_ERROR = 2


class Case(NamedTuple):
    id: str
    """A short name, for a test's id."""
    name: str
    """What the file is, for a table row."""
    argv: list[str]
    """The fruitapp command (without ``fruitapp``)."""
    culprit: Path
    """The file the one-line message must name."""
    message: str
    """A phrase the message must hold."""

    @property
    def command(self) -> str:
        return self.argv[0]


class Outcome(NamedTuple):
    exit: int
    stderr: str
    peak_mb: float


SPAWN_AND_MEASURE = """
import json, os, sys
devnull = os.open(os.devnull, os.O_WRONLY)
pid = os.posix_spawn(sys.argv[1], sys.argv[1:], os.environ, file_actions=[(os.POSIX_SPAWN_DUP2, devnull, 1)])
_, status, usage = os.wait4(pid, 0)
print(json.dumps([os.waitstatus_to_exitcode(status), usage.ru_maxrss]))
"""
"""A small Python that starts the command and reports its exit and peak. A child forked straight from
the test process would count the test process's own memory (hundreds of MB once a long test run has
grown) in its ru_maxrss until it execs; started from this small one, the command's peak is its own."""


def run_case(case: Case, timeout: float = 600) -> Outcome:
    """Run the case's command in a child process: its exit code, its stderr, and its own peak resident
    memory (ru_maxrss, KiB on Linux, measured by :data:`SPAWN_AND_MEASURE`)."""
    import json
    import tempfile

    with tempfile.TemporaryFile("w+") as err:
        done = subprocess.run([sys.executable, "-c", SPAWN_AND_MEASURE, sys.executable, "-m", "fruitapp.cli",
                               *case.argv, "-q"], cwd=REPO, stdout=subprocess.PIPE, stderr=err, text=True,
                              timeout=timeout, check=True)
        exit_code, peak_kib = json.loads(done.stdout)
        err.seek(0)
        return Outcome(exit_code, err.read(), peak_kib / 1024)


def one_line(outcome: Outcome) -> bool:
    return len([line for line in outcome.stderr.splitlines() if line.strip()]) == 1


# --- crafted files --------------------------------------------------------------------------------

def radiance(width: int, height: int) -> bytes:
    """A Radiance HDR that decodes to ``width`` x ``height`` (run-length coded: about a kilobyte a row)."""
    runs = b"\xff\x80" * (width // 127) + (bytes([128 + width % 127, 0x80]) if width % 127 else b"")
    row = b"\x02\x02" + width.to_bytes(2, "big") + runs * 4
    return b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n" + f"-Y {height} +X {width}\n".encode() + row * height


def png_header(width: int, height: int) -> bytes:
    """A PNG whose IHDR declares ``width`` x ``height`` (8-bit grey) with a few rows of data."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(bytes(4 * (width + 1)))) + chunk(b"IEND", b""))


def tiled_tiff(width: int, height: int, tile: int) -> bytes:
    """A grey TIFF of ``width`` x ``height`` in one ``tile`` x ``tile`` tile (OpenCV allocates the tile)."""
    data_at = 8 + 2 + 10 * 12 + 4
    tags = [(256, 4, width), (257, 4, height), (258, 3, 8), (259, 3, 1), (262, 3, 1), (277, 3, 1),
            (322, 4, tile), (323, 4, tile), (324, 4, data_at), (325, 4, 64)]
    ifd = struct.pack("<H", len(tags)) + b"".join(struct.pack("<HHII", t, k, 1, v) for t, k, v in tags) + b"\0" * 4
    return b"II*\0" + struct.pack("<I", 8) + ifd + bytes(64)


def npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    text = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape!r}, }}"
    text += " " * (63 - (10 + len(text)) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text.encode()


def deflated_zeros(head: bytes, zeros: int) -> bytes:
    """A raw deflate stream of ``head`` then ``zeros`` zero bytes (a multiple of 16 MiB), made in
    well under a second: compressed zeros repeat after a full flush."""
    piece_size = 16 << 20
    assert zeros % piece_size == 0
    first = zlib.compressobj(9, zlib.DEFLATED, -15)
    start = first.compress(head) + first.flush(zlib.Z_FULL_FLUSH)
    fresh = zlib.compressobj(9, zlib.DEFLATED, -15)
    piece = fresh.compress(bytes(piece_size)) + fresh.flush(zlib.Z_FULL_FLUSH)
    return start + piece * (zeros // piece_size) + zlib.compressobj(9, zlib.DEFLATED, -15).flush()


def zip_bytes(members: list[tuple[str, int, bytes, int, int]]) -> bytes:
    """A zip of (name, method, stored or deflated bytes, CRC-32, declared size) members, as given."""
    out, central = bytearray(), bytearray()
    for name, method, data, crc, size in members:
        encoded, offset = name.encode(), len(out)
        out += struct.pack("<IHHHHHIIIHH", 0x04034B50, 20, 0, method, 0, 0x21, crc, len(data), size,
                           len(encoded), 0) + encoded + data
        central += struct.pack("<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, method, 0, 0x21, crc, len(data), size,
                               len(encoded), 0, 0, 0, 0, 0, offset) + encoded
    return bytes(out + central + struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members),
                                             len(central), len(out), 0))


def zip_members(path: Path) -> list[tuple[str, int, bytes, int, int]]:
    """The members of a zip as :func:`zip_bytes` takes them (their bytes as stored)."""
    raw = path.read_bytes()
    out = []
    for info in zipfile.ZipFile(path).infolist():
        names, extra = struct.unpack("<HH", raw[info.header_offset + 26:info.header_offset + 30])
        start = info.header_offset + 30 + names + extra
        out.append((info.filename, info.compress_type, raw[start:start + info.compress_size], info.CRC,
                    info.file_size))
    return out


def frame(index: int, width: int = 64, height: int = 48) -> np.ndarray:
    image = np.full((height, width, 3), 40, np.uint8)
    cv2.circle(image, (8 + 3 * index, height // 2), 5, (0, 0, 220), -1)
    return image


def write_frames(folder: Path, count: int = 6) -> Path:
    (folder / "frames").mkdir(parents=True, exist_ok=True)
    for i in range(count):
        cv2.imwrite(str(folder / "frames" / f"{i:04d}.png"), frame(i))
    return folder


def size_changing_video(path: Path) -> Path:
    """An MPEG-1 program stream at 64x48 then 128x96 (two streams one after the other, as a cut
    and joined recording may be); OpenCV scales the second part to the first size, unsaid."""
    path.parent.mkdir(parents=True, exist_ok=True)
    parts = []
    for size in ((64, 48), (128, 96)):
        part = path.with_name(f"{path.stem}-{size[0]}.mpg")
        writer = cv2.VideoWriter(str(part), cv2.VideoWriter_fourcc(*"PIM1"), 25.0, size)
        for i in range(12):
            writer.write(cv2.resize(frame(i), size))
        writer.release()
        parts.append(part.read_bytes())
        part.unlink()
    path.write_bytes(b"".join(parts))
    return path


def counted_run(root: Path) -> Path:
    """A small dataset counted once (``fruitapp count`` in a child process): its tracks.npz is what
    the recount cases replace."""
    run = root / "run"
    if not (run / "counts.csv").is_file():
        dataset = root / "orchard"
        write_frames(dataset / "t1")
        subprocess.run([sys.executable, "-m", "fruitapp.cli", "count", str(dataset), "--out", str(run), "-q"],
                       cwd=REPO, check=True, stdout=subprocess.DEVNULL)
    return run


CASE_IDS = ("hdr_16000_named_jpg", "hdr_48mp_named_jpg", "png_60000", "tiff_tiles", "png_60000_frame",
            "hdr_16000_frame", "coco_rle_40000", "mask_png_60000", "pt_deflated_record", "video_size_change")
RUN_CASE_IDS = ("npz_unpacking_to_2gib", "npz_shape_2_40")
"""The cases :func:`write_cases` returns, in order (the last two only given a counted run)."""


def write_cases(root: Path, run: Path | None = None) -> list[Case]:
    """Write every hostile file under ``root`` and return the cases; the recount cases need ``run``
    (a counted run folder, copied before its cache is replaced)."""
    root.mkdir(parents=True, exist_ok=True)
    cases = []

    def case(path: Path, data: bytes | None, name: str, argv: list[str], message: str) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        if data is not None:
            path.write_bytes(data)
        cases.append(Case(CASE_IDS[len(cases)], name, argv, path, message))

    def out() -> str:
        return str(root / "out" / str(len(cases)))

    photo = root / "photo.png"
    cv2.imwrite(str(photo), cv2.resize(frame(0), (400, 300)))
    hdr = root / "hdr-16000" / "orchard.jpg"  # 16 MB of run-length rows: 3 GB of floats decoded
    case(hdr, radiance(16000, 16000), "Radiance HDR named .jpg, 16000x16000 (16 MB)",
         ["detect", str(hdr), "--out", out()], "16000x16000 (256 MP), above the 40 MP")
    hdr48 = root / "hdr-48mp" / "orchard.jpg"
    case(hdr48, radiance(8000, 6000), "Radiance HDR named .jpg, 8000x6000 (48 MP)",
         ["detect", str(hdr48), "--out", out()], "8000x6000 (48 MP), above the 40 MP")
    png = root / "png" / "bomb.png"
    case(png, png_header(60000, 60000), "PNG declaring 60000x60000", ["detect", str(png), "--out", out()],
         "60000x60000 (3600 MP), above the 40 MP")
    tiff = root / "tiff" / "tiles.tif"
    case(tiff, tiled_tiff(512, 512, 16384), "TIFF of 512x512 in one 16384x16384 tile",
         ["detect", str(tiff), "--out", out()], "decodes as 268 MP at once")
    for name, data, suffix in (("PNG declaring 60000x60000, a frame", png_header(60000, 60000), ".png"),
                               ("Radiance HDR named .jpg, 16000x16000, a frame", hdr.read_bytes(), ".jpg")):
        dataset = root / f"dataset-{len(cases)}"
        bad = write_frames(dataset / "t1", 3) / "frames" / f"0001{suffix}"
        (bad.parent / "0001.png").unlink()
        case(bad, data, name, ["count", str(dataset), "--out", out()], "above the 40 MP")

    images = root / "coco" / "images"
    images.mkdir(parents=True)
    cv2.imwrite(str(images / "a.png"), cv2.resize(frame(0), (400, 300)))
    coco = root / "coco" / "coco.json"  # one run of 1.6 billion background pixels: 1.6 GB decoded
    case(coco, b'{"images": [{"id": 1, "file_name": "a.png", "width": 40000, "height": 40000}], "annotations": '
               b'[{"image_id": 1, "bbox": [1, 1, 5, 5], '
               b'"segmentation": {"size": [40000, 40000], "counts": [1600000000]}}]}',
         "COCO RLE mask of 40000x40000 for a 400x300 image",
         ["train", "--images", str(images), "--labels", str(coco), "--out", str(root / "m1.pt"), "--epochs", "1"],
         "labels are for a 40000x40000 image")
    images = root / "masks" / "images"
    images.mkdir(parents=True)
    cv2.imwrite(str(images / "a.png"), cv2.resize(frame(0), (400, 300)))
    mask = root / "masks" / "labels" / "a.png"
    case(mask, png_header(60000, 60000), "mask PNG declaring 60000x60000",
         ["train", "--images", str(images), "--labels", str(mask.parent), "--out", str(root / "m2.pt"),
          "--epochs", "1"],
         "60000x60000 (3600 MP)")
    shipped = REPO / "fruitapp" / "segment" / "weights" / "apple_fcn8s.pt"
    model = root / "bomb.pt"  # the shipped model with one record deflated: 1 MB that inflates to 1 GiB
    case(model, zip_bytes([(name, zipfile.ZIP_DEFLATED, deflated_zeros(b"", 1 << 30), 0, 1 << 30)
                           if name.endswith("/data/0") else (name, *rest) for name, *rest in zip_members(shipped)]),
         ".pt model with a record that inflates to 1 GiB",
         ["detect", str(photo), "--model", str(model), "--out", out()],
         "is compressed")
    video = size_changing_video(root / "video" / "t1.mpg")
    case(video, None, "video whose frames change size (64x48, then 128x96)", ["count", str(video), "--out", out()],
         "frames change size")

    if run is not None:
        tracks = next((run / "trees").glob("*/fruit.npz"))  # the tracks a re-count reads
        original = zip_members(tracks)
        huge, deep = npy_header((1 << 31,), "|u1"), npy_header((1 << 40,))
        for id_, name, member, message in (
                ("npz_unpacking_to_2gib", "fruit.npz (the counted tracks) of 2 MB unpacking to 2 GiB",
                 (zipfile.ZIP_DEFLATED, deflated_zeros(huge, 1 << 31), 0, len(huge) + (1 << 31)), "unpack to"),
                ("npz_shape_2_40", "fruit.npz (the counted tracks) member declaring shape (2^40,)",
                 (zipfile.ZIP_STORED, deep + bytes(8), zlib.crc32(deep + bytes(8)), len(deep) + 8),
                 "(1099511627776,)")):
            copy = root / f"run-{id_}"
            shutil.copytree(run, copy)
            bad = copy / tracks.relative_to(run)
            bad.write_bytes(zip_bytes([(original[0][0], *member)] + original[1:]))
            cases.append(Case(id_, name, ["recount", str(copy)], bad, message))
    return cases
