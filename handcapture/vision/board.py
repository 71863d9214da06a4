"""Calibration boards: the ``--pattern`` spec, the board's corner layout, and printable renderings.

Pattern specs (CONTRACT.md):
- ``chessboard:COLSxROWS:SQUARE_MM``: COLS x ROWS *inner* corners (OpenCV's pattern size), so the
  printed board has (COLS + 1) x (ROWS + 1) squares of SQUARE_MM.
- ``charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT``: COLS x ROWS *squares* (OpenCV's CharucoBoard
  size), ArUco markers of MARKER_MM from dictionary DICT (``DICT_4X4_50`` or ``4x4_50``).
  ChArUco boards exist in two layouts: OpenCV >= 4.6 ("new") and before ("legacy"); they differ
  when ROWS is even.  `Pattern.legacy` selects one; calibration tries both (calibrate.py).

Board coordinates: mm, z = 0 on the board, x along COLS, y along ROWS (down the printed image).
Chessboard corner k = j * COLS + i sits at (i, j) * SQUARE_MM, as ``cv2.findChessboardCorners``
orders them.  ChArUco corner ids are OpenCV's (``board.getChessboardCorners()``).

Renderings are at true scale: squares are a whole number of pixels and the stated resolution is
derived from that, so PNG (pHYs chunk) and PDF (page size in points) print at exactly SQUARE_MM.
"""

from __future__ import annotations

import dataclasses
import re
import struct
import zlib
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from ..errors import InputError
from ..io.atomic import atomic_path

KINDS = ("chessboard", "charuco")


@dataclasses.dataclass(frozen=True)
class Pattern:
    """A calibration board.  cols, rows: inner corners (chessboard) or squares (charuco)."""

    kind: str
    cols: int
    rows: int
    square_mm: float
    marker_mm: float | None = None
    dictionary: str | None = None  # OpenCV name, e.g. "DICT_4X4_50"
    legacy: bool = False  # ChArUco layout of OpenCV < 4.6

    @property
    def squares(self) -> tuple[int, int]:
        """(across, down) squares on the printed board."""
        if self.kind == "chessboard":
            return self.cols + 1, self.rows + 1
        return self.cols, self.rows

    @property
    def spec(self) -> str:
        """The ``--pattern`` text of this board."""
        base = f"{self.kind}:{self.cols}x{self.rows}:{self.square_mm:g}"
        if self.kind == "charuco":
            return f"{base}:{self.marker_mm:g}:{self.dictionary}"
        return base

    @property
    def layout(self) -> str:
        """ "legacy" or "new" (ChArUco only; chessboards have one layout)."""
        return "legacy" if self.legacy else "new"

    def with_layout(self, legacy: bool) -> Pattern:
        return dataclasses.replace(self, legacy=legacy)

    def object_points(self) -> np.ndarray:
        """(N, 3) corner positions on the board, mm; index = corner id."""
        if self.kind == "chessboard":
            j, i = np.mgrid[0 : self.rows, 0 : self.cols]
            xy = np.stack([i.ravel(), j.ravel()], 1) * self.square_mm
            return np.c_[xy, np.zeros(len(xy))].astype(float)
        return np.asarray(self.charuco_board().getChessboardCorners(), dtype=float).reshape(-1, 3)

    @property
    def n_corners(self) -> int:
        if self.kind == "chessboard":
            return self.cols * self.rows
        return (self.cols - 1) * (self.rows - 1)

    def aruco_dictionary(self):
        return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))

    def charuco_board(self):
        """The OpenCV ``cv2.aruco.CharucoBoard`` (>= 4.7 API) in this pattern's layout."""
        b = cv2.aruco.CharucoBoard(
            (self.cols, self.rows),
            float(self.square_mm),
            float(self.marker_mm),
            self.aruco_dictionary(),
        )
        b.setLegacyPattern(bool(self.legacy))
        return b


def parse_pattern(text: str, where: str = "--pattern") -> Pattern:
    """``chessboard:9x6:25`` or ``charuco:7x5:30:22:DICT_4X4_50`` -> `Pattern` (InputError if bad)."""
    parts = [p.strip() for p in str(text).split(":")]
    kind = parts[0].lower()
    usage = (
        "expected chessboard:COLSxROWS:SQUARE_MM or "
        "charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT (e.g. charuco:7x5:30:22:DICT_4X4_50)"
    )
    if kind not in KINDS:
        raise InputError(f"unknown pattern {parts[0]!r}; {usage}", where=where)
    n = 3 if kind == "chessboard" else 5
    if len(parts) != n:
        raise InputError(f"{text!r}: {usage}", where=where)
    m = re.fullmatch(r"(\d+)\s*[xX]\s*(\d+)", parts[1])
    if not m:
        raise InputError(f"{parts[1]!r} is not COLSxROWS (e.g. 9x6)", where=where)
    cols, rows = int(m.group(1)), int(m.group(2))
    lo = 2 if kind == "chessboard" else 3
    if cols < lo or rows < lo or cols > 200 or rows > 200:
        what = "inner corners" if kind == "chessboard" else "squares"
        raise InputError(f"COLSxROWS must be {lo}..200 {what} each, got {parts[1]}", where=where)

    def number(s: str, name: str) -> float:
        try:
            v = float(s)
        except ValueError:
            raise InputError(f"{name} must be a number (mm), got {s!r}", where=where) from None
        if not (0 < v < 1e5):
            raise InputError(f"{name} must be positive (mm), got {s}", where=where)
        return v

    square = number(parts[2], "SQUARE_MM")
    if kind == "chessboard":
        return Pattern(kind, cols, rows, square)
    marker = number(parts[3], "MARKER_MM")
    if marker >= square:
        raise InputError(
            f"MARKER_MM ({marker:g}) must be smaller than SQUARE_MM ({square:g})", where=where
        )
    d = parts[4].upper()
    d = d if d.startswith("DICT_") else "DICT_" + d
    if not hasattr(cv2.aruco, d) or not d.startswith("DICT_"):
        names = ", ".join(
            sorted(k for k in dir(cv2.aruco) if k.startswith("DICT_") and k == k.upper())
        )
        raise InputError(f"unknown ArUco dictionary {parts[4]!r} (one of {names})", where=where)
    pat = Pattern(kind, cols, rows, square, marker, d)
    need = (cols * rows) // 2
    have = int(pat.aruco_dictionary().bytesList.shape[0])
    if need > have:
        raise InputError(
            f"a {cols}x{rows} board needs {need} markers but {d} has only {have}", where=where
        )
    return pat


# --------------------------------------------------------------------------------------------------
# Rendering


@dataclasses.dataclass
class Rendering:
    """A board image at true scale: image (H, W) uint8, px_per_mm, board origin in the image."""

    image: np.ndarray
    px_per_mm: float
    margin_px: int
    pattern: Pattern

    @property
    def dpi(self) -> float:
        return self.px_per_mm * 25.4

    @property
    def size_mm(self) -> tuple[float, float]:
        h, w = self.image.shape
        return w / self.px_per_mm, h / self.px_per_mm


def render(pattern: Pattern, dpi: float = 300.0, label: bool = True) -> Rendering:
    """Draw `pattern` on white paper with a one-square quiet zone (which detectors need).

    A square is round(SQUARE_MM * dpi / 25.4) pixels; the true resolution (px_per_mm) follows from
    that, so printing at `Rendering.dpi` gives exactly SQUARE_MM.  The label (pattern spec, layout,
    size) goes in the bottom margin, away from the board.
    """
    if not (30 <= dpi <= 2400):
        raise InputError(f"--dpi must be between 30 and 2400, got {dpi:g}")
    sq = max(int(round(pattern.square_mm * dpi / 25.4)), 8)
    ppm = sq / pattern.square_mm
    sx, sy = pattern.squares
    if sx * sq * sy * sq > 400e6:
        raise InputError(f"the board would be {sx * sq}x{sy * sq} px; lower --dpi")
    if pattern.kind == "chessboard":
        j, i = np.mgrid[0:sy, 0:sx]
        cells = np.where((i + j) % 2 == 0, 0, 255).astype(np.uint8)  # top-left square black
        board = np.kron(cells, np.ones((sq, sq), np.uint8))
    else:
        board = pattern.charuco_board().generateImage(
            (sx * sq, sy * sq), marginSize=0, borderBits=1
        )
    margin = sq
    img = np.full((sy * sq + 2 * margin, sx * sq + 2 * margin), 255, np.uint8)
    img[margin : margin + sy * sq, margin : margin + sx * sq] = board
    if label:
        w_mm, h_mm = sx * pattern.square_mm, sy * pattern.square_mm
        text = f"{pattern.spec}  square {pattern.square_mm:g} mm  board {w_mm:g} x {h_mm:g} mm"
        if pattern.kind == "charuco":
            text += f"  ({pattern.layout} layout)"
        text += "  print at 100%"
        font = cv2.FONT_HERSHEY_SIMPLEX
        scale = 1.0
        (tw, th), _ = cv2.getTextSize(text, font, scale, 1)
        scale = min((img.shape[1] - 2 * margin) / tw, 0.25 * margin / th)
        (tw, th), _ = cv2.getTextSize(text, font, scale, max(1, int(scale)))
        y = img.shape[0] - int(0.35 * margin)
        cv2.putText(img, text, (margin, y), font, scale, 96, max(1, int(scale)), cv2.LINE_AA)
    return Rendering(img, ppm, margin, pattern)


def png_bytes(image: np.ndarray, px_per_mm: float | None = None, text: dict | None = None) -> bytes:
    """An 8-bit greyscale PNG with a pHYs chunk (pixels per metre) so it prints at true scale."""
    h, w = image.shape

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    raw = np.concatenate([np.zeros((h, 1), np.uint8), np.ascontiguousarray(image, np.uint8)], 1)
    out = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0))
    if px_per_mm:
        ppm = int(round(px_per_mm * 1000))
        out += chunk(b"pHYs", struct.pack(">IIB", ppm, ppm, 1))
    for k, v in (text or {}).items():
        out += chunk(b"tEXt", k.encode("latin-1") + b"\0" + str(v).encode("latin-1", "replace"))
    out += chunk(b"IDAT", zlib.compress(raw.tobytes(), 9)) + chunk(b"IEND", b"")
    return out


def pdf_bytes(image: np.ndarray, px_per_mm: float, title: str = "") -> bytes:
    """A one-page PDF whose page is exactly the image's physical size (image via FlateDecode)."""
    h, w = image.shape
    wpt, hpt = w / px_per_mm / 25.4 * 72, h / px_per_mm / 25.4 * 72  # 1 pt = 1/72 in
    data = zlib.compress(np.ascontiguousarray(image, np.uint8).tobytes(), 9)
    content = f"q {wpt:.4f} 0 0 {hpt:.4f} 0 0 cm /Im0 Do Q\n".encode()
    esc = title.replace("\\", "\\\\").replace("(", "\\(").replace(")", "\\)")
    objs = [
        b"<< /Type /Catalog /Pages 2 0 R >>",
        b"<< /Type /Pages /Kids [3 0 R] /Count 1 >>",
        (
            f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {wpt:.4f} {hpt:.4f}] "
            "/Resources << /XObject << /Im0 5 0 R >> >> /Contents 4 0 R >>"
        ).encode(),
        b"<< /Length %d >>\nstream\n" % len(content) + content + b"endstream",
        (
            f"<< /Type /XObject /Subtype /Image /Width {w} /Height {h} /ColorSpace /DeviceGray "
            f"/BitsPerComponent 8 /Filter /FlateDecode /Length {len(data)} >>\nstream\n"
        ).encode()
        + data
        + b"\nendstream",
        f"<< /Title ({esc}) /Producer (handcapture) >>".encode("latin-1", "replace"),
    ]
    out = bytearray(b"%PDF-1.4\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for i, body in enumerate(objs, 1):
        offsets.append(len(out))
        out += b"%d 0 obj\n" % i + body + b"\nendobj\n"
    xref = len(out)
    out += b"xref\n0 %d\n0000000000 65535 f \n" % (len(objs) + 1)
    out += b"".join(b"%010d 00000 n \n" % o for o in offsets)
    out += b"trailer\n<< /Size %d /Root 1 0 R /Info 6 0 R >>\nstartxref\n%d\n%%%%EOF\n" % (
        len(objs) + 1,
        xref,
    )
    return bytes(out)


def write_board(pattern: Pattern, path: str | Path, dpi: float = 300.0) -> Rendering:
    """Render `pattern` and write it atomically as .png (with DPI) or .pdf (true page size)."""
    suffix = Path(path).suffix.lower()
    if suffix not in (".png", ".pdf"):
        raise InputError("board output must end in .png or .pdf", path=str(path))
    r = render(pattern, dpi)
    title = f"handcapture board {pattern.spec}" + (
        f" ({pattern.layout} layout)" if pattern.kind == "charuco" else ""
    )
    if suffix == ".png":
        blob = png_bytes(r.image, r.px_per_mm, {"Title": title, "Software": "handcapture"})
    else:
        blob = pdf_bytes(r.image, r.px_per_mm, title)
    with atomic_path(path) as tmp:
        tmp.write_bytes(blob)
    return r


def png_px_per_mm(blob: bytes) -> float | None:
    """The pHYs resolution of a PNG (pixels per mm), None without one (used by tests and `board`)."""
    i = blob.find(b"pHYs")
    if i < 0:
        return None
    x, _, unit = struct.unpack(">IIB", blob[i + 4 : i + 13])
    return x / 1000 if unit == 1 else None


def describe(r: Rendering) -> dict[str, Any]:
    w, h = r.size_mm
    return {"width_mm": w, "height_mm": h, "dpi": r.dpi, "pixels": list(r.image.shape[::-1])}
