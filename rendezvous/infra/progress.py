"""Progress lines on stderr for long work: one updating line on a terminal, plain lines otherwise."""

from __future__ import annotations

import sys
import time


class Progress:
    """`with Progress("planning") as p: p.update("iteration 3 ...")`."""

    def __init__(self, title: str, stream=None, quiet: bool = False) -> None:  # noqa: ANN001
        self.title = title
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self._last = 0.0
        self._width = 0

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.done()

    def update(self, text: str, force: bool = False) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        if not force and not self.tty and now - self._last < 1.0:
            return
        self._last = now
        line = f"{self.title}: {text} [{now - self.start:5.1f} s]"
        if self.tty:
            pad = max(0, self._width - len(line))
            self.stream.write("\r" + line + " " * pad)
            self._width = len(line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def done(self, text: str | None = None) -> None:
        if self.quiet:
            return
        if text is not None:
            self.update(text, force=True)
        if self.tty and self._width:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0
