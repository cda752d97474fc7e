"""Reading an MCAP file: its topics and their messages as plain Python values.

JSON-encoded messages (``json``, the Foxglove JSON-schema path) are parsed with :mod:`json` (``bytes``
fields stay base64 strings, as Foxglove's JSON schemas define them); ROS 2 messages (``cdr``) are decoded
with ``mcap_ros2`` (no ROS installation needed) and turned into dicts and lists (``bytes`` stay bytes).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from framework.core.errors import DatasetError, InvalidInputError


def _require_mcap() -> None:
    try:
        import mcap  # noqa: F401
        import mcap_ros2  # noqa: F401
    except ImportError as exc:
        raise InvalidInputError(
            f"MCAP support needs the `mcap` extra: pip install 'dcvla[mcap]' ({exc})"
        ) from exc


@dataclass(frozen=True)
class Topic:
    """One channel of a file."""

    topic: str  # e.g. "/camera/front/image"
    schema: str  # schema name, e.g. "sensor_msgs/msg/Image" or "foxglove.CompressedImage"
    encoding: str  # message encoding: "json", "cdr", ...
    count: int | None  # messages (None: the file has no statistics)


def to_plain(value: Any) -> Any:
    """Decoded ROS 2 objects (``__slots__`` classes) -> dicts / lists, recursively; other values unchanged."""
    slots = getattr(type(value), "__slots__", None)
    if slots and not isinstance(value, (str, bytes)):
        return {name: to_plain(getattr(value, name)) for name in slots}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    return value


def list_topics(path: Path) -> dict[str, Topic]:
    """The topics of ``path`` with schema, encoding and message count.

    Raises:
        DatasetError: The file cannot be read as MCAP.
    """
    _require_mcap()
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as handle:
            reader = make_reader(handle)
            summary = reader.get_summary()
            if summary is not None:
                counts = summary.statistics.channel_message_counts if summary.statistics else {}
                return {
                    ch.topic: Topic(
                        ch.topic,
                        summary.schemas[ch.schema_id].name if ch.schema_id in summary.schemas else "",
                        ch.message_encoding,
                        counts.get(ch.id),
                    )
                    for ch in summary.channels.values()
                }
            found: dict[str, Topic] = {}  # no summary section (e.g. a recording cut short): scan it
            for schema, channel, _ in reader.iter_messages():
                found.setdefault(
                    channel.topic,
                    Topic(channel.topic, schema.name if schema else "", channel.message_encoding, None),
                )
            return found
    except FileNotFoundError as exc:
        raise DatasetError(path, "MCAP file is missing") from exc
    except DatasetError:
        raise
    except Exception as exc:  # mcap raises its own error types (bad magic, bad record, CRC)
        raise DatasetError(path, f"not a readable MCAP file: {type(exc).__name__}: {exc}") from exc


def describe_topics(topics: dict[str, Topic]) -> str:
    """``"/a (schema, N msgs), /b (...)"`` for error messages."""
    if not topics:
        return "none"
    parts = []
    for t in sorted(topics.values(), key=lambda t: t.topic):
        count = "" if t.count is None else f", {t.count} msgs"
        parts.append(f"{t.topic} ({t.schema or 'no schema'}, {t.encoding}{count})")
    return ", ".join(parts)


def iter_messages(path: Path, topics: Iterable[str]) -> Iterator[tuple[str, str, int, Any]]:
    """Decoded messages of ``topics`` in log-time order.

    Yields:
        ``(topic, schema name, log_time ns, message)``; the message is plain (dicts, lists, numbers,
        strings, bytes).

    Raises:
        DatasetError: A message cannot be decoded (names the file and topic).
    """
    _require_mcap()
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    factory = DecoderFactory()
    decoders: dict[int, Any] = {}
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        for schema, channel, message in reader.iter_messages(topics=list(topics), log_time_order=True):
            name = schema.name if schema else ""
            try:
                if channel.message_encoding == "json":
                    decoded = json.loads(message.data)
                elif channel.message_encoding == "cdr" and schema is not None:
                    if schema.id not in decoders:
                        decoders[schema.id] = factory.decoder_for("cdr", schema)
                    decoded = to_plain(decoders[schema.id](message.data))
                else:
                    raise ValueError(
                        f"message encoding {channel.message_encoding!r} is not supported "
                        "(expected json or ROS 2 cdr)"
                    )
            except Exception as exc:
                raise DatasetError(
                    path, f"topic {channel.topic!r} ({name}): cannot decode a message: {exc}"
                ) from exc
            yield channel.topic, name, int(message.log_time), decoded
