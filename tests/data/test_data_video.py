"""mp4 encoding/decoding and PNG images."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from framework.core.errors import DatasetError
from framework.data.images import decode_image, encode_png
from framework.data.video import VideoDecoder, encode_video, probe_video


def _frames(n: int, size: int = 32) -> np.ndarray:
    """Frame i shows a bright bar at column 2 * i on a dark background, so frames are identifiable."""
    frames = np.full((n, size, size, 3), 30, np.uint8)
    for i in range(n):
        frames[i, :, 2 * i : 2 * i + 4] = 220
    return frames


def _bar_column(frame: np.ndarray) -> float:
    return float(np.nonzero(frame[..., 0].mean(axis=0) > 125)[0].mean() - 1.5)


@pytest.mark.parametrize("codec", ["libsvtav1", "h264"])
def test_encode_then_decode_at_timestamps(tmp_path, codec):
    path = tmp_path / "v.mp4"
    encode_video(path, _frames(12), fps=10, codec=codec)
    info = probe_video(path)
    assert info["video.codec"] == ("av1" if codec == "libsvtav1" else "h264")
    assert (info["video.width"], info["video.height"], info["video.fps"]) == (32, 32, 10)
    assert info["video.pix_fmt"] == "yuv420p"
    decoder = VideoDecoder()
    wanted = [0.9, 0.0, 0.5, 0.5, 0.31]  # 0.31 s is nearest to frame 3 (0.3 s), within half a frame
    got = decoder.decode(path, wanted, tolerance_s=0.05)
    assert got.shape == (5, 32, 32, 3)
    assert [round(_bar_column(f) / 2) for f in got] == [9, 0, 5, 5, 3]
    with pytest.raises(DatasetError, match="no frame within"):
        decoder.decode(path, [5.0], tolerance_s=0.05)


def test_decoder_is_picklable_and_reopens(tmp_path):
    path = tmp_path / "v.mp4"
    encode_video(path, _frames(6), fps=10, codec="h264")
    decoder = VideoDecoder(max_open=1)
    decoder.decode(path, [0.1], 0.05)
    clone = pickle.loads(pickle.dumps(decoder))
    assert round(_bar_column(clone.decode(path, [0.2], 0.05)[0]) / 2) == 2
    decoder.close()


def test_truncated_and_missing_video(tmp_path):
    path = tmp_path / "v.mp4"
    encode_video(path, _frames(12), fps=10, codec="h264")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match=r"v\.mp4") as err:
        VideoDecoder().decode(path, [0.0], 0.05)
    assert "truncated" in str(err.value)
    with pytest.raises(DatasetError, match="does not exist"):
        VideoDecoder().decode(tmp_path / "absent.mp4", [0.0], 0.05)


def test_odd_sizes_are_refused(tmp_path):
    with pytest.raises(ValueError, match="even"):
        encode_video(tmp_path / "v.mp4", np.zeros((2, 31, 32, 3), np.uint8), fps=10)


def test_png_round_trip():
    rng = np.random.default_rng(0)
    image = rng.integers(0, 255, (17, 23, 3), dtype=np.uint8)
    data = encode_png(image)
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    np.testing.assert_array_equal(decode_image(data), image)
    with pytest.raises(DatasetError):
        decode_image(data[:20])
