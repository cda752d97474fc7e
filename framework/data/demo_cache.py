"""Disk cache of frozen demo-encoder features: each demonstration is encoded once, for training and eval.

Layout::

    root/<dataset fingerprint[:16]>/<encoder key[:16]>/episode_000123.safetensors

A file holds one tensor ``features`` (stored as float16, or float32 when a value does not fit float16) and
metadata with the full dataset fingerprint, the full encoder key and the episode, so that a prefix
collision, or a file copied into the wrong place, is read as a miss. Features always come back as float32.
Files are written to a temporary file in the same folder and renamed into place (``os.replace``), so a
reader never sees a partial file and concurrent writers of the same episode are harmless.

The dataset fingerprint changes when ``meta/info.json`` or any ``meta/episodes`` parquet changes (content
hash), or when a file under ``data/`` or ``videos/`` changes size or modification time. The encoder key
(:meth:`backbones.video.encoders.DemoVideoEncoder.cache_key`) changes with the encoder's config,
preprocessing and weights. Anything else that selects the features (the demo camera) is folded into the
key with :func:`feature_key`.

The same files also hold per-frame label tables of robot episodes (``(T, ...)`` float32, written with
``half=False``; :class:`~framework.core.method.FramePairLabels`), under a key that folds the labeller's key
with the camera, the frame offset and the resize (:func:`frame_label_key`).
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from framework.core.atomic import replace_into
from framework.core.errors import DatasetError

log = logging.getLogger(__name__)

FORMAT = "dcvla-demo-features-1"  # metadata "format" of the cache files
FP16_MAX = 65504.0  # largest finite float16
_TENSOR = "features"


def default_cache_dir() -> Path:
    """``$DCVLA_CACHE_DIR`` if set, else ``~/.cache/dcvla/demo_features``."""
    env = os.environ.get("DCVLA_CACHE_DIR")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "dcvla" / "demo_features"


def feature_key(encoder_key: str, **parts: str | int | None) -> str:
    """Fold further selectors (e.g. ``camera="observation.images.front"``) into an encoder key.

    Args:
        encoder_key: The encoder's ``cache_key()``.
        **parts: Named values that also determine the cached features.

    Returns:
        sha256 hex digest (``encoder_key`` itself when no part is given).
    """
    if not parts:
        return encoder_key
    text = encoder_key + "".join(f"|{name}={parts[name]!r}" for name in sorted(parts))
    return hashlib.sha256(text.encode()).hexdigest()


def demo_feature_key(encoder_key: str, camera: str, image_size: int | None) -> str:
    """The cache key of a demo's features: the encoder's key, the demo camera and the loader's resize.

    Training (:mod:`framework.training.data`) and rollouts (:class:`framework.inference.PolicyRunner`)
    both use it, so a demo encoded for one is found by the other.
    """
    return feature_key(encoder_key, camera=camera, image_size=image_size)


def frame_label_key(labeller_key: str, camera: str, offset: int, image_size: int | None) -> str:
    """The cache key of a robot episode's per-frame label table (``FramePairLabels``).

    A ``table="frame_pair"`` marker keeps it apart from the demo and robot-video features of the same
    dataset and episode.

    Args:
        labeller_key: The labeller's ``cache_key()`` (e.g. the frozen LAQ's dims and weights digest).
        camera: Robot camera of the frame pairs.
        offset: Frames between the pair's two frames (e.g. the action horizon H).
        image_size: The resize before the labeller (None: the dataset's resolution).
    """
    return feature_key(
        labeller_key, camera=camera, offset=int(offset), image_size=image_size, table="frame_pair"
    )


def _stamp(root: Path, path: Path) -> tuple[str, int, int]:
    stat = path.stat()
    return str(path.relative_to(root)), stat.st_size, stat.st_mtime_ns


def read_feature_file(path: str | Path) -> torch.Tensor:
    """float32 features of a file written by :meth:`DemoFeatureCache.save`.

    No key checks: the caller resolved ``path`` through the cache.
    """
    with safe_open(str(path), framework="pt") as handle:
        return handle.get_tensor(_TENSOR).float()


class DemoFeatureCache:
    """Per-episode feature files keyed by dataset fingerprint, episode and encoder key.

    Args:
        root: Cache root (created on the first save).
    """

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root).expanduser()
        self._fingerprints: dict[Path, tuple[tuple, str]] = {}

    # -- keys ----------------------------------------------------------------------------------------------
    def dataset_fingerprint(self, dataset_root: Path) -> str:
        """sha256 of a LeRobot v3 dataset's identity (memoized while no file's size or mtime changes).

        Content of ``meta/info.json`` and ``meta/episodes/**/*.parquet``; relative path, size and mtime of
        every file under ``data/`` and ``videos/``. Moving the dataset keeps it; rewriting a file changes it.

        Args:
            dataset_root: The dataset folder.

        Returns:
            64-character hex digest.

        Raises:
            DatasetError: ``meta/info.json`` is missing.
        """
        root = Path(dataset_root).expanduser().resolve()
        info = root / "meta" / "info.json"
        if not info.is_file():
            raise DatasetError(info, "missing: not a LeRobot v3 dataset (demo feature cache)")
        content = [info, *sorted((root / "meta" / "episodes").rglob("*.parquet"))]
        stamped = sorted(p for sub in ("data", "videos") for p in (root / sub).rglob("*") if p.is_file())
        signature = tuple(_stamp(root, path) for path in (*content, *stamped))
        cached = self._fingerprints.get(root)
        if cached is not None and cached[0] == signature:
            return cached[1]
        digest = hashlib.sha256()
        for path in content:
            digest.update(f"{path.relative_to(root)}\0".encode())
            digest.update(hashlib.sha256(path.read_bytes()).digest())
        for rel, size, mtime in signature[len(content) :]:
            digest.update(f"{rel}\0{size}\0{mtime}\0".encode())
        value = digest.hexdigest()
        self._fingerprints[root] = (signature, value)
        return value

    def path(self, dataset_root: Path, episode: int, encoder_key: str) -> Path:
        """``root/<fingerprint[:16]>/<encoder_key[:16]>/episode_000123.safetensors``."""
        fingerprint = self.dataset_fingerprint(dataset_root)
        return self._path(fingerprint, episode, encoder_key)

    def _path(self, fingerprint: str, episode: int, encoder_key: str) -> Path:
        if len(encoder_key) < 16:
            raise ValueError(f"encoder_key must be a hex digest (>= 16 chars), got {encoder_key!r}")
        return self.root / fingerprint[:16] / encoder_key[:16] / f"episode_{int(episode):06d}.safetensors"

    # -- read / write --------------------------------------------------------------------------------------
    def load(self, dataset_root: Path, episode: int, encoder_key: str) -> torch.Tensor | None:
        """The cached features, or None on a miss (no file, other keys in it, unreadable file).

        Returns:
            float32 features (CPU) as saved, or None.
        """
        fingerprint = self.dataset_fingerprint(dataset_root)
        path = self._path(fingerprint, episode, encoder_key)
        if not path.is_file():
            return None
        try:
            with safe_open(str(path), framework="pt") as handle:
                meta = handle.metadata() or {}
                expected = {
                    "format": FORMAT,
                    "dataset_fingerprint": fingerprint,
                    "encoder_key": encoder_key,
                    "episode": str(int(episode)),
                }
                if any(meta.get(name) != value for name, value in expected.items()):
                    log.warning("demo feature cache: %s belongs to other keys; ignored", path)
                    return None
                return handle.get_tensor(_TENSOR).float()
        except Exception as error:  # a truncated or foreign file is a miss, never a crash
            log.warning("demo feature cache: cannot read %s (%s); ignored", path, error)
            return None

    def save(
        self, dataset_root: Path, episode: int, encoder_key: str, features: torch.Tensor, half: bool = True
    ) -> Path:
        """Write one episode's features atomically (float16 unless a value does not fit, or ``half`` off).

        Args:
            dataset_root: The demo dataset folder.
            episode: Episode index.
            encoder_key: The encoder's ``cache_key()`` (or a :func:`feature_key` of it).
            features: Any-shape floating tensor, e.g. ``(N, C)``; must be finite.
            half: Store float16 where every value fits; False: always float32 (exact, e.g. label tables).

        Returns:
            The file written.
        """
        if not features.is_floating_point():
            raise ValueError(f"features must be a floating tensor, got {features.dtype}")
        data = features.detach().to("cpu", torch.float32).contiguous()
        if not torch.isfinite(data).all():
            raise ValueError(f"features of episode {episode} are not finite; not cached")
        fits = data.numel() == 0 or data.abs().max().item() <= FP16_MAX
        stored = data.half() if half and fits else data
        fingerprint = self.dataset_fingerprint(dataset_root)
        path = self._path(fingerprint, episode, encoder_key)
        metadata = {
            "format": FORMAT,
            "dataset_fingerprint": fingerprint,
            "encoder_key": encoder_key,
            "episode": str(int(episode)),
            "dataset_root": str(Path(dataset_root).expanduser().resolve()),
            "stored_dtype": str(stored.dtype),
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".tmp")
        os.close(fd)
        try:
            save_file({_TENSOR: stored}, tmp, metadata=metadata)
            with open(tmp, "rb") as handle:
                os.fsync(handle.fileno())
            replace_into(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path

    def load_or_compute(
        self, dataset_root: Path, episode: int, encoder_key: str, compute: Callable[[], torch.Tensor]
    ) -> torch.Tensor:
        """The cached features, computing and saving them on a miss.

        The result always has the stored precision (a fresh computation is round-tripped through it), so
        a demo gives the same features whether or not it was cached.

        Args:
            dataset_root: The demo dataset folder.
            episode: Episode index.
            encoder_key: The encoder's ``cache_key()`` (or a :func:`feature_key` of it).
            compute: Returns the episode's features, e.g. ``(N, C)``.

        Returns:
            float32 features (CPU).
        """
        cached = self.load(dataset_root, episode, encoder_key)
        if cached is not None:
            return cached
        features = compute()
        self.save(dataset_root, episode, encoder_key, features)
        loaded = self.load(dataset_root, episode, encoder_key)
        if loaded is None:  # the dataset changed between the two calls
            data = features.detach().to("cpu", torch.float32)
            return data.half().float() if data.abs().max().item() <= FP16_MAX else data
        return loaded
