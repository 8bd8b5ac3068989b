"""An MCAP file being written: the lifecycle both log writers share.

RunLogWriter (run.mcap) and NodeLogWriter (nodes/<name>.mcap) differ in what they record, not
in how a file is opened, started, flushed and finished: that part lives here once, so a fix
to it (an exception while starting, a second close) reaches both.
"""

from __future__ import annotations

from collections.abc import Mapping
from contextlib import ExitStack
from pathlib import Path

from mcap.writer import LIBRARY_IDENTIFIER, Writer

from manet_mesh import __version__


class McapFile:
    """Open `path` for writing (parents created), start it and add `metadata` records.

    If anything fails while starting, the stream is closed before the error propagates.
    `close()` finishes the file (summary, footer) and is idempotent; `flush()` writes the
    open chunk and flushes the stream, so a SIGKILL loses nothing written before it.
    """

    def __init__(self, path: Path, *, chunk_size: int,
                 metadata: Mapping[str, Mapping[str, str]]) -> None:
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self._stack = ExitStack()
        stream = self._stack.enter_context(path.open("wb"))
        try:
            self.writer = Writer(stream, chunk_size=chunk_size)
            self.writer.start(profile="",
                              library=f"manet-mesh {__version__}; {LIBRARY_IDENTIFIER}")
            for name, record in metadata.items():
                self.writer.add_metadata(name, dict(record))
        except BaseException:
            self._stack.close()
            raise
        self.closed = False

    def flush(self) -> None:
        if not self.closed:
            self.writer.flush()  # type: ignore[no-untyped-call]

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.writer.finish()  # type: ignore[no-untyped-call]
        finally:
            self._stack.close()
