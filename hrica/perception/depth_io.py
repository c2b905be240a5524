"""Depth frames from files: 16-bit PNG, ``.npy``/``.npz``, and folder sequences.

Conventions:

* 16-bit PNG holds depth in integer units with a *depth scale* in units per metre: 1000 for
  Kinect / OpenNI (millimetres), 5000 for the TUM RGB-D benchmark. 0 means "no measurement".
* ``.npy`` holds one array: float (metres) or integer (scaled like a PNG).
* ``.npz`` holds a ``depth`` array and optionally a scalar ``stamp`` [s] and ``depth_scale``.
* A folder sequence is the sorted depth files of a folder. Timestamps come from a
  ``depth.txt`` / ``timestamps.txt`` list (TUM style: ``<stamp> <relative path>`` per line,
  ``#`` comments), else from file names that are numbers (``1305031102.160407.png``), else
  from the frame index and a rate.

Every reader returns float64 metres, so the result feeds
:meth:`hrica.perception.DepthCamera.back_project` directly.
"""

from __future__ import annotations

import math
import struct
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import positive
from ..exceptions import DepthFrameError, InvalidParameterError

__all__ = [
    "KINECT_DEPTH_SCALE",
    "TUM_DEPTH_SCALE",
    "DepthFrame",
    "DepthSequence",
    "load_depth",
    "save_depth",
]

#: Kinect / OpenNI depth PNGs: millimetres.
KINECT_DEPTH_SCALE = 1000.0
#: TUM RGB-D benchmark depth PNGs: 5000 per metre.
TUM_DEPTH_SCALE = 5000.0

_SUFFIXES = (".png", ".npy", ".npz")


class DepthFrame(NamedTuple):
    """One depth frame read from a file.

    Attributes:
        depth: Depth z_p, shape (H, W) [m], float64; 0 where there is no measurement.
        stamp: Capture time [s].
        path: The file it was read from.
    """

    depth: NDArray[np.float64]
    stamp: float
    path: Path


def _scale(depth_scale: float | None, default: float) -> float:
    s = default if depth_scale is None else depth_scale
    try:
        return positive(s, "depth_scale")
    except InvalidParameterError as exc:
        raise DepthFrameError(str(exc)) from exc


def _to_metres(arr: np.ndarray, depth_scale: float | None, path: Path) -> NDArray[np.float64]:
    if arr.ndim != 2:
        raise DepthFrameError(f"{path}: a depth frame must be 2-D (H, W), got shape {arr.shape}")
    if np.issubdtype(arr.dtype, np.integer) and arr.dtype != np.bool_:
        if arr.min(initial=0) < 0:
            raise DepthFrameError(f"{path}: integer depth must be ≥ 0, found negative values")
        return arr.astype(np.float64) / _scale(depth_scale, KINECT_DEPTH_SCALE)
    if np.issubdtype(arr.dtype, np.floating):
        return arr.astype(np.float64) / _scale(depth_scale, 1.0)
    raise DepthFrameError(
        f"{path}: depth dtype {arr.dtype} is not supported; use uint16 (scaled) or float metres"
    )


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Samples per pixel of the PNG colour types (grey, RGB, palette, grey + alpha, RGBA).
_PNG_SAMPLES = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


def _verify_png(p: Path) -> None:
    """Check a PNG's structure before its pixels are trusted: every chunk's CRC-32, the
    image data's zlib stream (Adler-32) and its size, height · (1 + ⌈width · samples ·
    bit depth / 8⌉) bytes for a non-interlaced image. (Pillow does not check the CRC of the
    image data: a corrupted frame loaded with tens of thousands of pixels silently 0.)

    Raises:
        DepthFrameError: what is wrong, naming the file.
    """
    data = p.read_bytes()
    if not data.startswith(_PNG_SIGNATURE):
        raise DepthFrameError(f"{p}: not a PNG file (bad signature)")
    pos, idat, header, ended = len(_PNG_SIGNATURE), [], None, False
    while pos + 12 <= len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if len(body) != length or pos + 12 + length > len(data):
            raise DepthFrameError(f"{p}: PNG truncated in a {kind!r} chunk")
        (crc,) = struct.unpack(">I", data[pos + 8 + length : pos + 12 + length])
        if zlib.crc32(kind + body) != crc:
            raise DepthFrameError(f"{p}: PNG {kind.decode('latin-1')} chunk fails its CRC check")
        if kind == b"IHDR" and length == 13:
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            ended = True
            break
        pos += 12 + length
    if header is None or not idat or not ended:
        raise DepthFrameError(f"{p}: PNG truncated or incomplete (no IHDR, IDAT or IEND)")
    width, height, bits, colour, _, _, interlace = header
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as exc:
        raise DepthFrameError(f"{p}: PNG image data is corrupt ({exc})") from exc
    if interlace == 0 and colour in _PNG_SAMPLES:
        row = -(-width * _PNG_SAMPLES[colour] * bits // 8)
        if len(raw) != height * (1 + row):
            raise DepthFrameError(
                f"{p}: PNG image data holds {len(raw)} bytes, a {width}×{height} image of "
                f"{bits}-bit samples needs {height * (1 + row)}"
            )


def _finite_stamp(value: object, p: Path) -> float:
    try:
        stamp = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError) as exc:
        raise DepthFrameError(f"{p}: stamp must be a number [s], got {value!r}") from exc
    if not math.isfinite(stamp):
        raise DepthFrameError(f"{p}: stamp must be a finite time [s], got {stamp!r}")
    return stamp


def load_depth(
    path: str | Path, depth_scale: float | None = None
) -> tuple[NDArray[np.float64], float | None]:
    """Read one depth frame; return ``(depth [m] (H, W), stamp [s] or None)``.

    Args:
        path: A 16-bit ``.png``, ``.npy`` or ``.npz`` file.
        depth_scale: Units per metre for integer data: default 1000 (Kinect / OpenNI),
            use :data:`TUM_DEPTH_SCALE` for TUM RGB-D PNGs. For ``.npz`` a stored
            ``depth_scale`` is used when none is given.

    Raises:
        DepthFrameError: unknown suffix, a PNG that is not 16-bit single channel, wrong
            dimensions or dtype, an unreadable file.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in _SUFFIXES:
        raise DepthFrameError(f"{p}: unknown depth file type {suffix!r}; use {_SUFFIXES}")
    if not p.is_file():
        raise DepthFrameError(f"{p}: no such file")
    stamp: float | None = None
    if suffix == ".png":
        from PIL import Image

        _verify_png(p)
        try:
            with Image.open(p) as im:
                mode = im.mode
                arr = np.array(im)
        except OSError as exc:
            raise DepthFrameError(f"{p}: not a readable PNG ({exc})") from exc
        if mode not in ("I;16", "I;16B", "I;16L", "I"):
            raise DepthFrameError(
                f"{p}: PNG mode {mode!r} is not a 16-bit single-channel depth image "
                "(an 8-bit or colour PNG is not depth)"
            )
        if arr.dtype != np.uint16:
            if arr.min(initial=0) < 0 or arr.max(initial=0) > 65535:
                raise DepthFrameError(f"{p}: PNG values outside the 16-bit range")
            arr = arr.astype(np.uint16)
        return _to_metres(arr, depth_scale, p), None
    try:
        if suffix == ".npy":
            arr = np.load(p, allow_pickle=False)
        else:
            with np.load(p, allow_pickle=False) as z:
                if "depth" not in z:
                    raise DepthFrameError(
                        f"{p}: .npz has no 'depth' array (keys: {sorted(z.keys())})"
                    )
                arr = z["depth"]
                if "stamp" in z:
                    stamp = _finite_stamp(z["stamp"], p)
                if depth_scale is None and "depth_scale" in z:
                    depth_scale = float(z["depth_scale"])
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise DepthFrameError(
            f"{p}: not a readable numpy file, truncated or corrupt? ({type(exc).__name__}: {exc})"
        ) from exc
    return _to_metres(arr, depth_scale, p), stamp


def save_depth(
    path: str | Path,
    depth: ArrayLike,
    depth_scale: float = KINECT_DEPTH_SCALE,
    stamp: float | None = None,
) -> Path:
    """Write a depth frame in metres: 16-bit PNG (scaled, rounded) or ``.npy``/``.npz`` (float).

    Non-finite and negative pixels are written as 0 ("no measurement").

    Raises:
        DepthFrameError: unknown suffix, not 2-D, or a depth that overflows 16 bits at this
            scale (``65535 / depth_scale`` m).
    """
    p = Path(path)
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise DepthFrameError(f"a depth frame must be 2-D (H, W), got shape {d.shape}")
    scale = _scale(depth_scale, KINECT_DEPTH_SCALE)
    good = np.isfinite(d) & (d > 0)
    clean = np.where(good, d, 0.0)
    suffix = p.suffix.lower()
    if suffix == ".png":
        from PIL import Image

        units = np.rint(clean * scale)
        if units.max(initial=0) > 65535:
            raise DepthFrameError(
                f"depth up to {clean.max():.3f} m overflows 16 bits at {scale} per metre "
                f"(max {65535 / scale:.3f} m)"
            )
        Image.fromarray(units.astype(np.uint16)).save(p)
    elif suffix == ".npy":
        np.save(p, clean)
    elif suffix == ".npz":
        extra = {} if stamp is None else {"stamp": np.float64(stamp)}
        np.savez_compressed(p, depth=clean, **extra)
    else:
        raise DepthFrameError(f"{p}: unknown depth file type {suffix!r}; use {_SUFFIXES}")
    return p


class DepthSequence:
    """The depth frames of a folder, in time order, with their timestamps.

    Args:
        folder: Folder with depth files (``.png``, ``.npy``, ``.npz``).
        depth_scale: Units per metre for integer data (see :func:`load_depth`).
        rate: Frame rate [Hz] used for the timestamps when neither a list file nor numeric
            file names give them (stamp = index / rate).

    Raises:
        DepthFrameError: the folder is missing or holds no depth file; a timestamp list that
            names missing files or has unparsable lines.
    """

    def __init__(
        self, folder: str | Path, depth_scale: float | None = None, rate: float = 30.0
    ) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise DepthFrameError(f"{self.folder}: no such folder")
        self.depth_scale = depth_scale
        rate = positive(rate, "rate")
        listing = next(
            (self.folder / n for n in ("depth.txt", "timestamps.txt")
             if (self.folder / n).is_file()),
            None,
        )  # fmt: skip
        self._listed = listing is not None
        if listing is not None:
            self.files, self.stamps = self._read_list(listing)
        else:
            files = sorted(
                f for f in self.folder.iterdir() if f.suffix.lower() in _SUFFIXES and f.is_file()
            )
            if not files:
                raise DepthFrameError(f"{self.folder}: no depth files ({', '.join(_SUFFIXES)})")
            try:
                stamps = [float(f.stem) for f in files]
                order = np.argsort(stamps, kind="stable")
                files = [files[i] for i in order]
                stamps = [stamps[i] for i in order]
            except ValueError:
                stamps = [i / rate for i in range(len(files))]
            self.files, self.stamps = files, stamps

    def _read_list(self, listing: Path) -> tuple[list[Path], list[float]]:
        files, stamps = [], []
        for n, line in enumerate(listing.read_text().splitlines(), 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            parts = line.split()
            try:
                stamp = float(parts[0])
                if not math.isfinite(stamp):
                    raise ValueError(stamp)
            except ValueError as exc:
                raise DepthFrameError(
                    f"{listing}:{n}: expected '<stamp> <file>', got {line!r}"
                ) from exc
            if len(parts) < 2:
                raise DepthFrameError(f"{listing}:{n}: expected '<stamp> <file>', got {line!r}")
            f = self.folder / parts[1]
            if not f.is_file():
                raise DepthFrameError(f"{listing}:{n}: file {f} does not exist")
            files.append(f)
            stamps.append(stamp)
        if not files:
            raise DepthFrameError(f"{listing}: lists no frames")
        return files, stamps

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i: int) -> DepthFrame:
        f = self.files[i]
        depth, stamp = load_depth(f, self.depth_scale)
        if stamp is None or self._listed:  # a list file wins over stamps stored in .npz
            stamp = float(self.stamps[i])
        return DepthFrame(depth, stamp, f)

    def __iter__(self) -> Iterator[DepthFrame]:
        for i in range(len(self)):
            yield self[i]
