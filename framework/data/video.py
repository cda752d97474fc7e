"""mp4 decoding at timestamps and encoding, with PyAV.

A LeRobot v3.0 video file holds several episodes back to back: frame ``f`` of an episode is at
presentation time ``from_timestamp + f / fps`` seconds, where ``from_timestamp`` comes from
``meta/episodes``. :class:`VideoDecoder` seeks to the keyframe at or before the first wanted time,
decodes forward and picks, for each wanted time, the frame whose presentation time is nearest, within a
tolerance (default half a frame period).

Encoding follows lerobot's defaults: AV1 with libsvtav1, yuv420p, CRF 30, GOP 2, preset 10 (lerobot asks
for 12, which SVT-AV1 maps to 10). ``h264`` (libx264, CRF 23) is the faster alternative.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from fractions import Fraction
from pathlib import Path

import av
import av.error
import numpy as np

from framework.core.errors import DatasetError
from framework.data.lfs import lfs_pointer_error

# Encoder names accepted by :class:`VideoEncoder`, mapped to the FFmpeg encoder and its options.
_CODECS: dict[str, tuple[str, dict[str, str]]] = {
    "libsvtav1": ("libsvtav1", {"crf": "30", "g": "2", "preset": "10"}),
    "av1": ("libsvtav1", {"crf": "30", "g": "2", "preset": "10"}),
    # one thread: libx264's frame threads made the same frames encode differently now and then on a loaded
    # machine (1 of 60 encodes of one episode beside two busy processes; 0 of 60 with threads=1)
    "libx264": ("libx264", {"crf": "23", "g": "2", "preset": "veryfast", "threads": "1"}),
    "h264": ("libx264", {"crf": "23", "g": "2", "preset": "veryfast", "threads": "1"}),
}


class VideoDecoder:
    """Decodes frames of mp4 files at given timestamps, keeping a few containers open.

    The open containers belong to the process that opened them: after a fork (DataLoader workers) the
    cache notices the new process id and starts empty, so processes never share a file position.
    Instances are picklable; the cache is not pickled.

    Args:
        max_open: Most containers kept open at once (least recently used ones are closed).
        thread_count: Decoder threads per container (1 suits many small frames and worker processes).
    """

    def __init__(self, max_open: int = 8, thread_count: int = 1) -> None:
        self.max_open = max_open
        self.thread_count = thread_count
        self._open: OrderedDict[str, av.container.InputContainer] = OrderedDict()
        self._pid = os.getpid()

    def __getstate__(self) -> dict:
        return {"max_open": self.max_open, "thread_count": self.thread_count}

    def __setstate__(self, state: dict) -> None:
        self.__init__(**state)

    def close(self) -> None:
        """Close every open container of this process."""
        if self._pid == os.getpid():
            for container in self._open.values():
                container.close()
        self._open.clear()
        self._pid = os.getpid()

    def _container(self, path: str) -> av.container.InputContainer:
        if self._pid != os.getpid():
            self._open = OrderedDict()  # inherited through fork: never touch the parent's file handles
            self._pid = os.getpid()
        container = self._open.get(path)
        if container is not None:
            self._open.move_to_end(path)
            return container
        if not Path(path).is_file():
            raise DatasetError(path, "video file does not exist")
        try:
            container = av.open(path)
        except av.error.FFmpegError as exc:
            problem = f"cannot open video (truncated or not an mp4?): {exc}"
            raise lfs_pointer_error(path, "mp4 video") or DatasetError(path, problem) from exc
        if not container.streams.video:
            container.close()
            raise DatasetError(path, "file has no video stream")
        container.streams.video[0].thread_count = self.thread_count
        self._open[path] = container
        while len(self._open) > self.max_open:
            _, old = self._open.popitem(last=False)
            old.close()
        return container

    def _drop(self, path: str) -> None:
        container = self._open.pop(path, None)
        if container is not None:
            container.close()

    def decode(
        self, path: str | Path, timestamps: np.ndarray | list[float], tolerance_s: float
    ) -> np.ndarray:
        """Decode the frames nearest to the given presentation times.

        Args:
            path: The mp4 file.
            timestamps: Wanted presentation times in seconds, shape (T,), any order, repeats allowed.
            tolerance_s: Largest accepted distance between a wanted time and the frame's time.

        Returns:
            uint8 array (T, H, W, 3), RGB, in the order of ``timestamps``.

        Raises:
            DatasetError: The file is missing, truncated or corrupt, or has no frame near a wanted time.
        """
        path = str(path)
        wanted = np.asarray(timestamps, dtype=np.float64).reshape(-1)
        if wanted.size == 0:
            raise ValueError("no timestamps requested")
        try:
            frames = self._decode(path, wanted, tolerance_s, from_start=False)
            if frames is None:  # the seek landed after a wanted time: decode from the first frame
                frames = self._decode(path, wanted, tolerance_s, from_start=True)
        except av.error.FFmpegError as exc:
            self._drop(path)
            raise DatasetError(path, f"cannot decode video (truncated or corrupt?): {exc}") from exc
        missing = [float(t) for t, f in zip(wanted, frames, strict=True) if f is None]
        if missing:
            self._drop(path)
            raise DatasetError(
                path,
                f"no frame within {tolerance_s:.4f} s of timestamps {missing[:5]} s "
                "(file truncated, or meta/episodes timestamps do not match the video)",
            )
        return np.stack(frames)

    def _decode(
        self, path: str, wanted: np.ndarray, tolerance_s: float, from_start: bool
    ) -> list[np.ndarray | None] | None:
        container = self._container(path)
        stream = container.streams.video[0]
        time_base = float(stream.time_base)
        first, last = float(wanted.min()), float(wanted.max())
        target = 0 if from_start else max(0, int(np.floor((first - tolerance_s) / time_base)))
        container.seek(target, stream=stream, backward=True, any_frame=False)
        best_dist = np.full(wanted.shape, np.inf)
        frames: list[np.ndarray | None] = [None] * len(wanted)
        started = False
        for frame in container.decode(stream):
            if frame.pts is None:
                continue
            t = frame.pts * time_base
            if not started and not from_start and t > first + tolerance_s:
                return None
            started = True
            dist = np.abs(wanted - t)
            better = (dist <= tolerance_s) & (dist < best_dist)
            if better.any():
                rgb = frame.to_ndarray(format="rgb24")
                for i in np.flatnonzero(better):
                    frames[i] = rgb
                best_dist[better] = dist[better]
            if t >= last:  # frames come in presentation order: a later one is farther from every wanted time
                break
        return frames


def video_frame_times(path: str | Path) -> np.ndarray:
    """Presentation times of every frame of an mp4's first video stream, from its packets (none decoded).

    Args:
        path: The mp4 file.

    Returns:
        float64 array (N,), seconds, ascending; N is the stream's frame count.

    Raises:
        DatasetError: The file is missing, a Git LFS pointer, not an mp4, without a video stream, or its
            packets cannot be read (truncated).
    """
    if not Path(path).is_file():
        raise DatasetError(path, "video file does not exist")
    try:
        with av.open(str(path)) as container:
            if not container.streams.video:
                raise DatasetError(path, "file has no video stream")
            stream = container.streams.video[0]
            pts = [p.pts for p in container.demux(stream) if p.pts is not None and p.size > 0]
            return np.sort(np.asarray(pts, np.float64)) * float(stream.time_base)
    except av.error.FFmpegError as exc:
        problem = f"cannot read video packets (truncated or not an mp4?): {exc}"
        raise lfs_pointer_error(path, "mp4 video") or DatasetError(path, problem) from exc


def probe_video(path: str | Path) -> dict:
    """Read the ``info`` block that lerobot stores for a video feature in ``meta/info.json``.

    Args:
        path: The mp4 file.

    Returns:
        ``{"video.height", "video.width", "video.codec", "video.pix_fmt", "video.is_depth_map",
        "video.fps", "video.channels", "has_audio"}``.
    """
    try:
        with av.open(str(path)) as container:
            stream = container.streams.video[0]
            pix_fmt = stream.codec_context.pix_fmt or ""
            channels = 1 if "gray" in pix_fmt else 4 if ("rgba" in pix_fmt or "yuva" in pix_fmt) else 3
            return {
                "video.height": stream.height,
                "video.width": stream.width,
                "video.codec": stream.codec.canonical_name,
                "video.pix_fmt": pix_fmt,
                "video.is_depth_map": False,
                "video.fps": int(stream.base_rate),
                "video.channels": channels,
                "has_audio": bool(container.streams.audio),
            }
    except (av.error.FFmpegError, IndexError) as exc:
        pointer = lfs_pointer_error(path, "mp4 video")
        raise pointer or DatasetError(path, f"cannot read video stream information: {exc}") from exc


SVTAV1_MIN_WIDTH = 26  # narrower frames make SVT-AV1 (PyAV 15 wheel) kill the process with SIGFPE


def check_encodable(width: int, height: int, codec: str) -> None:
    """Raise ValueError unless frames of this size can be encoded with ``codec``.

    Args:
        width: Frame width in pixels.
        height: Frame height in pixels.
        codec: A codec name accepted by :class:`VideoEncoder`.
    """
    if codec not in _CODECS:
        raise ValueError(f"unknown video codec {codec!r}; expected one of {sorted(_CODECS)}")
    if width % 2 or height % 2:
        raise ValueError(
            f"yuv420p video needs even frame sizes, got width {width} and height {height}; "
            "use even image sizes or store images in parquet (use_videos=False)"
        )
    if _CODECS[codec][0] == "libsvtav1" and width < SVTAV1_MIN_WIDTH:
        raise ValueError(
            f"libsvtav1 cannot encode frames narrower than {SVTAV1_MIN_WIDTH} px (got width {width}); "
            "use vcodec 'h264', larger images, or use_videos=False"
        )


class VideoEncoder:
    """Encodes RGB frames into one mp4, one call per episode, frames back to back at ``1 / fps``.

    Args:
        path: The mp4 file to write (its directory must exist).
        fps: Frames per second.
        width: Frame width in pixels (even, as yuv420p needs; at least 26 for libsvtav1).
        height: Frame height in pixels (even).
        codec: ``"libsvtav1"`` (lerobot's default, AV1) or ``"h264"`` (libx264, faster).
    """

    def __init__(self, path: str | Path, fps: int, width: int, height: int, codec: str = "libsvtav1") -> None:
        check_encodable(width, height, codec)
        encoder, options = _CODECS[codec]
        if encoder == "libsvtav1":
            os.environ.setdefault("SVT_LOG", "1")  # SVT-AV1 prints its configuration at info level
        self.path = Path(path)
        self.fps = fps
        self.width, self.height = width, height
        self.num_frames = 0
        self._container = av.open(str(self.path), "w")
        self._stream = self._container.add_stream(encoder, rate=fps, options=dict(options))
        self._stream.width = width
        self._stream.height = height
        self._stream.pix_fmt = "yuv420p"

    def add(self, frames: np.ndarray) -> None:
        """Append frames.

        Args:
            frames: uint8 array (T, H, W, 3), RGB, of this encoder's size.
        """
        frames = np.asarray(frames)
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != (self.height, self.width, 3):
            raise ValueError(
                f"{self.path}: expected uint8 frames (T, {self.height}, {self.width}, 3), "
                f"got {frames.dtype} {frames.shape}"
            )
        time_base = Fraction(1, self.fps)
        for image in frames:
            rgb = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            # Convert here and re-wrap the visible planes: with the conversion left to encode() (or the
            # converted frame's row padding passed on), libx264 output for the same frames differed
            # between runs (4 of 200 encodes of one 32x32 episode); this path gave 1 distinct file in 200.
            yuv = rgb.reformat(format=self._stream.pix_fmt).to_ndarray()
            frame = av.VideoFrame.from_ndarray(yuv, format=self._stream.pix_fmt)
            frame.pts = self.num_frames
            frame.time_base = time_base
            self.num_frames += 1
            for packet in self._stream.encode(frame):
                self._container.mux(packet)

    def close(self) -> None:
        """Flush the encoder and close the file."""
        if self._container is None:
            return
        for packet in self._stream.encode(None):
            self._container.mux(packet)
        self._container.close()
        self._container = None


def encode_video(path: str | Path, frames: np.ndarray, fps: int, codec: str = "libsvtav1") -> None:
    """Write frames to an mp4 file.

    Args:
        path: The mp4 file to write.
        frames: uint8 array (T, H, W, 3), RGB; H and W must be even.
        fps: Frames per second.
        codec: ``"libsvtav1"`` (AV1, lerobot's default) or ``"h264"`` (libx264).
    """
    frames = np.asarray(frames)
    if frames.ndim != 4:
        raise ValueError(f"expected frames (T, H, W, 3), got shape {frames.shape}")
    encoder = VideoEncoder(path, fps, width=frames.shape[2], height=frames.shape[1], codec=codec)
    try:
        encoder.add(frames)
    finally:
        encoder.close()
