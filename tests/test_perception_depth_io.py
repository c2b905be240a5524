"""Depth files: PNG / npy / npz round trips, scales, sequences, clear errors."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from hrica.exceptions import DepthFrameError
from hrica.perception import (
    TUM_DEPTH_SCALE,
    DepthSequence,
    load_depth,
    save_depth,
)


@pytest.fixture
def depth():
    rng = np.random.default_rng(3)
    d = rng.uniform(0.8, 4.0, (12, 16))
    d[0, 0] = 0.0
    return d


@pytest.mark.parametrize("scale", [1000.0, TUM_DEPTH_SCALE])
def test_png_round_trip_is_exact_to_the_depth_unit(tmp_path, depth, scale):
    p = save_depth(tmp_path / "d.png", depth, depth_scale=scale)
    back, stamp = load_depth(p, depth_scale=scale)
    assert stamp is None and back.shape == depth.shape
    np.testing.assert_allclose(back, depth, atol=0.5 / scale + 1e-12)
    assert back[0, 0] == 0.0


def test_png_read_with_the_wrong_scale_is_scaled_wrong_by_the_ratio(tmp_path, depth):
    p = save_depth(tmp_path / "d.png", depth, depth_scale=TUM_DEPTH_SCALE)
    back, _ = load_depth(p)  # default 1000 per metre
    np.testing.assert_allclose(back, np.rint(depth * 5000) / 1000)


def test_npy_and_npz_round_trips(tmp_path, depth):
    back, _ = load_depth(save_depth(tmp_path / "d.npy", depth))
    np.testing.assert_array_equal(back, depth)
    back, stamp = load_depth(save_depth(tmp_path / "d.npz", depth, stamp=12.5))
    np.testing.assert_array_equal(back, depth)
    assert stamp == 12.5
    mm = (depth * 1000).astype(np.uint16)
    np.save(tmp_path / "mm.npy", mm)
    back, _ = load_depth(tmp_path / "mm.npy")
    np.testing.assert_allclose(back, mm / 1000.0)


def test_nonfinite_depth_is_saved_as_no_measurement(tmp_path, depth):
    depth[1, 1] = np.nan
    back, _ = load_depth(save_depth(tmp_path / "d.png", depth))
    assert back[1, 1] == 0.0


def test_bad_files_raise_depth_frame_error(tmp_path, depth):
    Image.fromarray(np.zeros((4, 4), np.uint8)).save(tmp_path / "8bit.png")
    with pytest.raises(DepthFrameError, match="16-bit"):
        load_depth(tmp_path / "8bit.png")
    Image.fromarray(np.zeros((4, 4, 3), np.uint8)).save(tmp_path / "rgb.png")
    with pytest.raises(DepthFrameError, match="16-bit"):
        load_depth(tmp_path / "rgb.png")
    np.save(tmp_path / "cube.npy", np.zeros((2, 3, 4)))
    with pytest.raises(DepthFrameError, match="2-D"):
        load_depth(tmp_path / "cube.npy")
    np.savez(tmp_path / "nodepth.npz", other=np.zeros((2, 2)))
    with pytest.raises(DepthFrameError, match="'depth'"):
        load_depth(tmp_path / "nodepth.npz")
    with pytest.raises(DepthFrameError, match="unknown depth file type"):
        load_depth(tmp_path / "d.jpg")
    with pytest.raises(DepthFrameError, match="no such file"):
        load_depth(tmp_path / "missing.png")
    with pytest.raises(DepthFrameError, match="overflows"):
        save_depth(tmp_path / "far.png", depth * 10, depth_scale=TUM_DEPTH_SCALE)
    with pytest.raises(DepthFrameError, match="depth_scale"):
        load_depth(save_depth(tmp_path / "ok.png", depth), depth_scale=-1)


def test_sequence_with_numeric_names_is_in_time_order(tmp_path, depth):
    for stamp in (10.2, 10.0, 10.1):
        save_depth(tmp_path / f"{stamp:.6f}.png", depth + stamp / 100)
    seq = DepthSequence(tmp_path)
    assert [f.stamp for f in seq] == [10.0, 10.1, 10.2]
    np.testing.assert_allclose(seq[2].depth[3, 3], depth[3, 3] + 0.102, atol=1e-3)


def test_sequence_with_a_tum_list_and_with_a_rate(tmp_path, depth):
    (tmp_path / "depth").mkdir()
    save_depth(tmp_path / "depth" / "a.png", depth, TUM_DEPTH_SCALE)
    save_depth(tmp_path / "depth" / "b.png", depth, TUM_DEPTH_SCALE)
    (tmp_path / "depth.txt").write_text("# TUM style\n5.5 depth/a.png\n5.6 depth/b.png\n")
    seq = DepthSequence(tmp_path, depth_scale=TUM_DEPTH_SCALE)
    assert len(seq) == 2 and [f.stamp for f in seq] == [5.5, 5.6]
    np.testing.assert_allclose(seq[0].depth, depth, atol=1e-4)
    plain = tmp_path / "plain"
    plain.mkdir()
    for name in ("x.npy", "y.npy", "z.npy"):
        save_depth(plain / name, depth)
    assert [f.stamp for f in DepthSequence(plain, rate=10.0)] == [0.0, 0.1, 0.2]


def test_sequence_errors(tmp_path):
    with pytest.raises(DepthFrameError, match="no such folder"):
        DepthSequence(tmp_path / "nope")
    with pytest.raises(DepthFrameError, match="no depth files"):
        DepthSequence(tmp_path)
    (tmp_path / "depth.txt").write_text("1.0 missing.png\n")
    with pytest.raises(DepthFrameError, match="does not exist"):
        DepthSequence(tmp_path)


def test_every_single_byte_corruption_of_a_constant_png_is_refused(tmp_path):
    # issue 14 case 6: Pillow loaded such files with tens of thousands of pixels at 0
    p = save_depth(tmp_path / "c.png", np.full((240, 320), 1.5))
    good = p.read_bytes()
    bad = tmp_path / "bad.png"
    loaded = []
    for pos in range(8, len(good)):  # every byte after the signature
        b = bytearray(good)
        b[pos] ^= 0xFF
        bad.write_bytes(bytes(b))
        try:
            d, _ = load_depth(bad)
        except DepthFrameError as exc:
            assert "bad.png" in str(exc)
        else:
            loaded.append((pos, int((d != 1.5).sum())))
    assert loaded == []
    np.testing.assert_array_equal(load_depth(p)[0], 1.5)


def test_a_png_whose_image_data_has_the_wrong_size_is_refused(tmp_path):
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = struct.pack(">I", zlib.crc32(kind + body))
        return struct.pack(">I", len(body)) + kind + body + crc

    ihdr = struct.pack(">IIBBBBB", 4, 3, 16, 0, 0, 0, 0)
    rows = b"".join(b"\x00" + np.full(4, 1500, ">u2").tobytes() for _ in range(2))  # 2 of 3
    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(rows))
    (tmp_path / "short.png").write_bytes(png + chunk(b"IEND", b""))
    with pytest.raises(DepthFrameError, match="needs 27"):
        load_depth(tmp_path / "short.png")
    (tmp_path / "noend.png").write_bytes(png)
    with pytest.raises(DepthFrameError, match="truncated"):
        load_depth(tmp_path / "noend.png")


def test_a_truncated_npz_names_the_file(tmp_path):
    p = save_depth(tmp_path / "frame.npz", np.full((4, 5), 1.5), stamp=1.0)
    (tmp_path / "cut.npz").write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2])
    with pytest.raises(DepthFrameError, match=r"cut\.npz.*truncated or corrupt"):
        load_depth(tmp_path / "cut.npz")


def test_a_nan_stamp_in_a_file_or_a_list_is_refused(tmp_path):
    save_depth(tmp_path / "a.npz", np.full((4, 5), 1.5), stamp=float("nan"))
    with pytest.raises(DepthFrameError, match="finite"):
        load_depth(tmp_path / "a.npz")
    seq = tmp_path / "seq"
    seq.mkdir()
    save_depth(seq / "f.npy", np.full((4, 5), 1.5))
    (seq / "depth.txt").write_text("nan f.npy\n")
    with pytest.raises(DepthFrameError, match=r"depth\.txt:1"):
        DepthSequence(seq)
