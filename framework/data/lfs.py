"""Git LFS pointer files found where a dataset file should be.

A dataset cloned from a git host (e.g. ``git clone`` of a Hugging Face dataset repository) without Git LFS
holds, in place of each large file, a small text *pointer*: ``version https://git-lfs.github.com/spec/v1``
on its first line, then ``oid sha256:<hash>`` and ``size <bytes>`` (the Git LFS specification,
git-lfs ``docs/spec.md``; pointers are under 1024 bytes). Read as parquet, mp4 or JSON, such a file gives
an unhelpful "truncated or corrupt" or "malformed JSON" error; the readers call :func:`lfs_pointer_error`
when a file fails to parse and raise its error instead.
"""

from __future__ import annotations

from pathlib import Path

from framework.core.errors import DatasetError

LFS_POINTER_VERSION = b"version https://git-lfs.github.com/spec/v1"  # first line of every v1 pointer
MAX_POINTER_BYTES = 1024  # Git LFS pointer files are smaller than this

__all__ = ["LFS_POINTER_VERSION", "MAX_POINTER_BYTES", "lfs_pointer_error"]


def _pointer_size(text: str) -> int | None:
    """The ``size`` value of a pointer's lines (the real file's bytes), or None."""
    for line in text.splitlines():
        key, _, value = line.partition(" ")
        if key == "size" and value.strip().isdigit():
            return int(value)
    return None


def lfs_pointer_error(path: str | Path, expected: str) -> DatasetError | None:
    """A DatasetError for ``path`` when it is a Git LFS pointer file, else None.

    Args:
        path: The file that failed to read.
        expected: What the file should be, for the message (e.g. ``"parquet file"``, ``"mp4 video"``).

    Returns:
        The error naming the file, the real file's size and how to fetch it; None when ``path`` is not a
        pointer (missing, unreadable, too large, or another first line).
    """
    try:
        with open(path, "rb") as handle:
            head = handle.read(MAX_POINTER_BYTES)
    except OSError:
        return None
    if len(head) >= MAX_POINTER_BYTES or not head.startswith(LFS_POINTER_VERSION):
        return None
    size = _pointer_size(head.decode("utf-8", errors="replace"))
    real = f" (the real file is {size} bytes)" if size is not None else ""
    return DatasetError(
        path,
        f"this is a Git LFS pointer file, not the {expected}{real}: the dataset was cloned without its "
        "Git LFS objects; run `git lfs pull` in the dataset's git checkout, or download the dataset with "
        "`huggingface-cli download --repo-type dataset <repo> --local-dir <dir>`",
    )
