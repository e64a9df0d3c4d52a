"""`McapLogger`: the non-blocking logger of one run.

The hot path calls `McapLogger.log(topic, msg)`: it appends to a bounded in-memory queue and
returns at once (no lock, no I/O, no serialisation on the caller's thread); when the queue is
full the message is dropped and counted, and the count appears in `stats()` and as a
`log_dropped` event on `/events`. A writer thread serialises, writes (`sink.McapSink`), and
closes the open chunk every `flush_s` seconds, so the file on disk always ends with complete
chunks at most `flush_s` old: a run killed with SIGKILL loses at most that much (<= 1 s), and
what survived reads with a linear scan (`reader.read_log`). `close()` writes the summary and
the footer.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from smactl.mcaplog.run import LogAttachment
from smactl.mcaplog.sink import McapSink

#: The writer thread releases the GIL after this many messages (some tens of microseconds of
#: work), so a waiting control loop gets it back without waiting for the interpreter's forced
#: switch (`sys.getswitchinterval()`, 5 ms by default). 4 rather than 32: in alternating runs
#: of the daemon at 1 kHz it halved the overruns (docs/daemon.md, "Measured").
_YIELD_EVERY = 4
#: Messages written in one batch before the writer checks its flush timer again.
_BATCH = 4096


class McapLogger:
    """Non-blocking MCAP logger for one run (see the module doc).

    `output`: a path (a new file; refused if it exists) or a binary stream. `run`: the `run`
    metadata (see `run_metadata`); `attachments`: written at once (config, model files);
    `queue_size`: messages held before dropping; `flush_s` (<= 1): the chunk-closing interval;
    `chunk_size`: chunks also close when this large (bytes, uncompressed; small enough that
    closing one holds the GIL only briefly); `extra_topics`:
    topic -> JSON schema for topics beyond the SPEC's; `fsync`: also fsync on each flush (power
    loss; SIGKILL does not need it).
    """

    def __init__(
        self,
        output: str | os.PathLike[str] | IO[bytes],
        *,
        run: Mapping[str, str] | None = None,
        attachments: Sequence[LogAttachment] = (),
        queue_size: int = 8192,
        flush_s: float = 0.5,
        chunk_size: int = 256 << 10,
        extra_topics: Mapping[str, dict[str, Any]] | None = None,
        fsync: bool = False,
        observers: Sequence[Callable[[str, Mapping[str, Any]], object]] = (),
    ) -> None:
        if not 0.0 < flush_s <= 1.0:
            raise ValueError(f"flush_s must be in (0, 1], got {flush_s}")
        if queue_size < 1:
            raise ValueError(f"queue_size must be positive, got {queue_size}")
        self._sink = McapSink(
            output,
            run=run,
            attachments=attachments,
            chunk_size=chunk_size,
            extra_topics=extra_topics,
            fsync=fsync,
        )
        self.path: Path | None = self._sink.path
        self.start_ns = self._sink.start_ns
        self._queue: deque[tuple[str, Mapping[str, Any]]] = deque()
        self._queue_size = queue_size
        self._control: deque[tuple[LogAttachment, int]] = deque()
        self._flush_s = flush_s
        self._topic_ok: dict[str, bool] = {}
        #: Called with every message logged, on the caller's thread, before it is queued (the
        #: daemon's journal and live view): they must be quick and must not change it; one
        #: that raises is counted in `observer_errors`, never the caller's problem.
        self.observers = list(observers)
        self.observer_errors = 0
        self._dropped = 0
        self._dropped_reported = 0
        self._drop_lock = threading.Lock()
        self._error: str | None = None
        self._closing = threading.Event()
        self._wake = threading.Event()
        self._flushed = threading.Condition()
        self._flush_requests = 0
        self._flush_done = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # -- the caller's side (never blocks) --------------------------------------------------

    def log(self, topic: str, msg: Mapping[str, Any]) -> bool:
        """Queue `msg` (a dict with `t`, owned by the logger from now on) for `topic`.
        Returns False if it was dropped (queue full, logger closed or failed). Raises
        ValueError for a topic without a schema or a message without a numeric `t` (a caller
        bug, found in tests)."""
        ok = self._topic_ok.get(topic)
        if ok is None:
            ok = self._topic_ok[topic] = self._sink.has_schema(topic)
        if not ok:
            raise ValueError(f"no schema for topic {topic!r} (see smactl.mcaplog.TOPICS)")
        t = msg.get("t")
        if not isinstance(t, int | float) or isinstance(t, bool):
            raise ValueError(f"message on {topic} needs a numeric 't', got {t!r}")
        for observe in self.observers:
            try:
                observe(topic, msg)
            except Exception:  # a journal line or a live client must not cost a log message
                self.observer_errors += 1
        if self._closed or self._error is not None or len(self._queue) >= self._queue_size:
            with self._drop_lock:
                self._dropped += 1
            return False
        self._queue.append((topic, msg))
        return True

    def event(
        self, t: float, level: str, code: str, message: str, actuator: str | None = None
    ) -> bool:
        """Log one `/events` message."""
        return self.log(
            "/events",
            {"t": t, "level": level, "code": code, "message": message, "actuator": actuator},
        )

    def attach(self, attachment: LogAttachment, t: float | None = None) -> None:
        """Embed a file later in the run (e.g. the new config after a reload); never dropped."""
        ns = self.start_ns + (round(t * 1e9) if t is not None and math.isfinite(t) else 0)
        self._control.append((attachment, max(ns, self.start_ns)))
        self._wake.set()

    @property
    def dropped(self) -> int:
        """Messages dropped so far."""
        return self._dropped

    @property
    def error(self) -> str | None:
        """Why the writer stopped (an I/O error), or None while it is healthy."""
        return self._error

    def stats(self) -> dict[str, Any]:
        """Counters for `status`: written, dropped, queued, unencodable, flushes, error."""
        return {
            "path": str(self.path) if self.path else None,
            "written": self._sink.written,
            "dropped": self._dropped,
            "queued": len(self._queue),
            "unencodable": self._sink.unencodable,
            "flushes": self._sink.flushes,
            "error": self._error,
        }

    def flush(self, timeout: float = 5.0) -> bool:
        """Write everything queued so far and close the chunk; wait up to `timeout` s. For
        tests and checkpoints, not for the control loop."""
        with self._flushed:
            self._flush_requests += 1
            target = self._flush_requests
            self._wake.set()
            return (
                self._flushed.wait_for(
                    lambda: self._flush_done >= target or not self._thread.is_alive(), timeout
                )
                and self._flush_done >= target
            )

    def close(self, timeout: float = 10.0) -> dict[str, Any]:
        """Write what is queued, the summary and the footer; close the file. Idempotent.
        Returns the final `stats()`."""
        if not self._closed:
            self._closed = True
            self._closing.set()
            self._wake.set()
            self._thread.join(timeout)
            if self._thread.is_alive():
                self._error = self._error or f"writer thread did not finish within {timeout} s"
        return self.stats()

    def __enter__(self) -> McapLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the writer thread -----------------------------------------------------------------

    def _report_drops(self) -> None:
        with self._drop_lock:
            total = self._dropped
        new = total - self._dropped_reported
        if new > 0:
            self._dropped_reported = total
            self._sink.write(
                "/events",
                {
                    "t": self._sink.last_t,
                    "level": "warning",
                    "code": "log_dropped",
                    "message": f"{new} log message(s) dropped (queue full); {total} in total",
                    "actuator": None,
                    "dropped": new,
                    "dropped_total": total,
                },
            )

    def _flush(self) -> None:
        self._report_drops()
        self._sink.flush()

    def _write_queued(self) -> bool:
        """Pending attachments, then one bounded batch of the queue; whether anything was
        written."""
        dirty = False
        while self._control:
            a, ns = self._control.popleft()
            self._sink.attach(a, ns)
            dirty = True
        n = 0
        while self._queue and n < _BATCH:  # bounded batch: keep checking the timer
            topic, msg = self._queue.popleft()
            self._sink.write(topic, msg)
            n += 1
            dirty = True
            if n % _YIELD_EVERY == 0:
                time.sleep(0)  # hand the GIL to the control loop if it waits
        return dirty

    def _run(self) -> None:
        poll = min(0.05, self._flush_s / 5)
        last_flush = time.monotonic()
        dirty = False
        try:
            while True:
                dirty = self._write_queued() or dirty
                now = time.monotonic()
                with self._flushed:
                    want = self._flush_requests
                if want > self._flush_done and not self._queue:
                    self._flush()
                    last_flush, dirty = now, False
                    with self._flushed:
                        self._flush_done = want
                        self._flushed.notify_all()
                elif dirty and now - last_flush >= self._flush_s - poll:  # poll: our own lag
                    self._flush()
                    last_flush, dirty = now, False
                if self._closing.is_set() and not self._queue and not self._control:
                    break
                if not self._queue:
                    self._wake.wait(poll)
                    self._wake.clear()
            self._report_drops()
            self._sink.finish()
        except Exception as err:  # disk full, file removed...: stop writing, say why
            self._error = f"{type(err).__name__}: {err}"
        finally:
            with self._flushed:
                self._flushed.notify_all()
            self._sink.close()
