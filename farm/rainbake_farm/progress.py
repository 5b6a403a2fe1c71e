"""A progress bar over tasks, on stderr: redrawn in place on a terminal, one line a task
otherwise (a CI log)."""

import sys
import time


class Bar:
    def __init__(self, total, what, quiet=False, stream=sys.stderr):
        self.total, self.what, self.quiet, self.stream = total, what, quiet, stream
        self.done = 0
        self.t0 = time.monotonic()
        self.tty = stream.isatty()

    def advance(self, retries=0):
        self.done += 1
        if self.quiet:
            return
        width = 30
        filled = width * self.done // max(self.total, 1)
        line = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} {self.what}, "
                f"{retries} retries, {time.monotonic() - self.t0:.1f} s")
        self.stream.write(("\r" + line) if self.tty else line + "\n")
        self.stream.flush()

    def note(self, text):
        if not self.quiet:
            self.stream.write(("\n" if self.tty else "") + f"note: {text}\n")
            self.stream.flush()

    def finish(self):
        if self.tty and not self.quiet and self.done:
            self.stream.write("\n")
