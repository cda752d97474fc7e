"""Weights named by a local path or a Hugging Face Hub id, resolved into the local Hugging Face cache.

Every ``*pretrained`` / tokenizer field of the backbones accepts either a local path or a Hub id such as
``nvidia/GR00T-N1.5-3B``. An existing local path wins. Otherwise a value shaped like ``owner/name`` is
looked up in the Hugging Face cache (``$HF_HUB_CACHE``, laid out as ``models--owner--name/snapshots/<rev>``);
when it is not there and the hub is not offline (``HF_HUB_OFFLINE``), ``huggingface_hub`` downloads it.
Offline and uncached is an error naming the id and the command that fetches it.

For fields that name one file (LAPA's LAQ weights, UniSkill's ISD weights), ``owner/name/path/in/repo``
resolves to that file of the repository's snapshot.
"""

from __future__ import annotations

import re
from pathlib import Path

from framework.core.errors import InvalidInputError

_HUB_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*$")


def is_hub_id(value: str) -> bool:
    """True when ``value`` has the ``owner/name`` shape of a Hub repository id."""
    return bool(_HUB_ID.match(value)) and ".." not in value


def _snapshot(repo_id: str, field: str) -> Path:
    import huggingface_hub
    from huggingface_hub import constants, snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError

    try:
        return Path(snapshot_download(repo_id, local_files_only=True))
    except LocalEntryNotFoundError:
        pass
    hint = (
        f"download it first (`huggingface-cli download {repo_id}`, or "
        f"`python -c \"import huggingface_hub; huggingface_hub.snapshot_download('{repo_id}')\"`) "
        f"into the Hugging Face cache {constants.HF_HUB_CACHE}, or give a local directory"
    )
    if constants.HF_HUB_OFFLINE:
        raise InvalidInputError(
            f"{field}: {repo_id!r} is no local path and the Hugging Face id is not in the local cache "
            f"(HF_HUB_OFFLINE is set); {hint}"
        )
    try:
        return Path(snapshot_download(repo_id))
    except (huggingface_hub.errors.HfHubHTTPError, OSError, ValueError) as exc:
        raise InvalidInputError(
            f"{field}: {repo_id!r} is no local path and the Hugging Face id could not be downloaded "
            f"({type(exc).__name__}: {exc}); {hint}"
        ) from exc


def resolve_pretrained(value: str | Path, field: str) -> Path:
    """A local path for ``value``: itself when it exists, else the cached snapshot of the Hub id.

    Args:
        value: A local file or directory, a Hub id ``owner/name``, or ``owner/name/path/in/repo`` (one file
            of that repository).
        field: The config field it came from, for error messages (e.g. ``"backbone.pretrained"``).

    Returns:
        The existing local path (a snapshot directory of the Hugging Face cache for a Hub id).

    Raises:
        InvalidInputError: The path is not found and ``value`` is no Hub id; the id is not cached and
            cannot be downloaded (offline); or the named file is not in the snapshot.
    """
    path = Path(value).expanduser()
    if path.exists():
        return path
    text = str(value)
    parts = text.split("/")
    if len(parts) >= 2 and is_hub_id("/".join(parts[:2])) and not text.startswith(("/", ".", "~")):
        snapshot = _snapshot("/".join(parts[:2]), field)
        inner = "/".join(parts[2:])
        if not inner:
            return snapshot
        target = snapshot / inner
        if not target.exists():
            raise InvalidInputError(
                f"{field}: {text!r}: the Hugging Face snapshot {snapshot} has no {inner!r}"
            )
        return target
    raise InvalidInputError(
        f"{field}: {text!r} not found (expected an existing local path or a Hub id owner/name)"
    )
