"""One MCAP file being written: chunked, zstd-compressed, `json` messages with `jsonschema`
schemas. No threads and no queue here: `McapLogger`'s writer thread is its only user after the
header is written.

Times: the MCAP log/publish time of a message is `start_ns + t * 1e9` with `start_ns` the wall
clock when the file was started (recorded in the `run` metadata), so Foxglove shows real dates
and simulated runs keep their own time scale.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import IO, Any, cast

from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from smactl.mcaplog.encoding import encode_message
from smactl.mcaplog.private import create_file, make_dirs
from smactl.mcaplog.run import LogAttachment, smactl_version
from smactl.mcaplog.schemas import schema_for


class _Telling:
    """A write-only stream wrapper that knows its position, for pipes and sockets."""

    def __init__(self, raw: IO[bytes]) -> None:
        self._raw = raw
        self._pos = 0

    def write(self, data: bytes) -> int:
        self._raw.write(data)
        self._pos += len(data)
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        self._raw.flush()

    def fileno(self) -> int:
        return self._raw.fileno()

    def close(self) -> None:
        self._raw.close()


class McapSink:
    """The file (a new one at a path, refused if it exists, or a binary stream), its header, the
    `run` metadata and first attachments written at once; then messages, attachments, chunk
    flushes and, at the end, the summary and footer. `extra_topics`: topic -> JSON schema for
    topics beyond the SPEC's."""

    def __init__(
        self,
        output: str | os.PathLike[str] | IO[bytes],
        *,
        run: Mapping[str, str] | None,
        attachments: Sequence[LogAttachment],
        chunk_size: int,
        extra_topics: Mapping[str, dict[str, Any]] | None,
        fsync: bool,
    ) -> None:
        if isinstance(output, str | os.PathLike):
            self.path: Path | None = Path(output)
            make_dirs(self.path.parent)
            self._stream: IO[bytes] = create_file(self.path)  # closed by `close`
            self._own_stream = True
        else:
            self.path = None
            seekable = getattr(output, "seekable", lambda: False)()
            # mcap's Writer calls tell(); _Telling has the part of IO[bytes] it uses.
            self._stream = output if seekable else cast(IO[bytes], _Telling(output))
            self._own_stream = False
        if not callable(getattr(Writer, "flush", None)):
            raise RuntimeError("smactl needs mcap >= 1.6 (Writer.flush)")
        self.start_ns = time.time_ns()
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=f"smactl {smactl_version()}; {LIBRARY_IDENTIFIER}")
        meta = dict(run or {})
        meta.setdefault("start_time_ns", str(self.start_ns))
        meta.setdefault("start_time", datetime.fromtimestamp(self.start_ns / 1e9, UTC).isoformat())
        self._writer.add_metadata("run", meta)
        for a in attachments:
            self.attach(a, self.start_ns)
        self._writer.flush()
        self._extra = dict(extra_topics or {})
        self._fsync = fsync
        self._channels: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        #: Messages written, messages that could not be encoded, chunk flushes.
        self.written = 0
        self.unencodable = 0
        self.flushes = 0
        #: The latest finite `t` written (for messages the logger adds itself).
        self.last_t = 0.0

    @classmethod
    def offline(
        cls,
        path: str | os.PathLike[str],
        run: Mapping[str, str],
        attachments: Sequence[LogAttachment],
        topic: str,
        schema: dict[str, Any],
    ) -> McapSink:
        """A log written at once by a command, not by a running loop (an import, a prediction):
        `topic` with its own `schema`, 1 MiB chunks, no fsync per chunk (a file cut short is
        written again by running the command again)."""
        return cls(
            path,
            run=run,
            attachments=attachments,
            chunk_size=1 << 20,
            extra_topics={topic: schema},
            fsync=False,
        )

    def has_schema(self, topic: str) -> bool:
        """Whether `topic` is a standard one or one of the extra topics."""
        return topic in self._extra or schema_for(topic) is not None

    def attach(self, a: LogAttachment, ns: int) -> None:
        """Embed a file, stamped `ns`."""
        self._writer.add_attachment(
            create_time=ns, log_time=ns, name=a.name, media_type=a.media_type, data=a.data
        )

    def _channel(self, topic: str) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            schema = self._extra.get(topic) or schema_for(topic)
            assert schema is not None  # checked by the logger's log()
            name = str(schema.get("title") or topic)
            sid = self._schema_ids.get(name)
            if sid is None:
                data = json.dumps(schema, separators=(",", ":")).encode()
                sid = self._schema_ids[name] = self._writer.register_schema(
                    name=name, encoding="jsonschema", data=data
                )
            cid = self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding="json", schema_id=sid
            )
        return cid

    def write(self, topic: str, msg: Mapping[str, Any]) -> None:
        """One message (a dict with `t`); one JSON has no form for is counted, not written."""
        try:
            data = encode_message(msg)
        except (TypeError, ValueError):
            self.unencodable += 1
            return
        t = float(msg["t"])
        if math.isfinite(t):
            self.last_t = max(self.last_t, t)
        ns = self.start_ns + (max(0, round(t * 1e9)) if math.isfinite(t) else 0)
        self._writer.add_message(
            channel_id=self._channel(topic), log_time=ns, publish_time=ns, data=data
        )
        self.written += 1

    def flush(self) -> None:
        """Close the chunk in progress and write it out (mcap >= 1.6 `Writer.flush`: "finishes
        the chunk in progress, if any, writes everything buffered so far to the output stream,
        and flushes the stream"); fsync too if asked."""
        self._writer.flush()
        if self._fsync and hasattr(self._stream, "fileno"):
            os.fsync(self._stream.fileno())
        self.flushes += 1

    def finish(self) -> None:
        """The summary (statistics, chunk/attachment/metadata indexes) and the footer."""
        self._writer.finish()
        self._stream.flush()

    def close(self) -> None:
        """Close the file if it was opened here (a stream given stays open)."""
        if self._own_stream:
            try:
                self._stream.close()
            except OSError:
                pass
