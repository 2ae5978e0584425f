"""Log lines: one per event with level and key=value fields, for journald and a terminal, repeats rate-limited."""

from __future__ import annotations

import logging
import os
import sys
import threading
import time

# journald reads a "<N>" prefix as the syslog priority of the line (sd-daemon(3)).
_SYSLOG_PRIORITY = {logging.DEBUG: 7, logging.INFO: 6, logging.WARNING: 4, logging.ERROR: 3, logging.CRITICAL: 2}


class RepeatFilter(logging.Filter):
    """Passes the first warning/error of each (logger, message template) per window; counts the rest.

    The next record that passes says how many were suppressed, so a flood (a stranger publishing garbage at
    1 kHz, a sensor flapping) costs one line per window instead of filling the journal.
    """

    def __init__(self, window_s: float = 5.0, clock=time.monotonic):
        super().__init__()
        self.window_s = window_s
        self._clock = clock
        self._lock = threading.Lock()
        self._last: dict[tuple[str, str], float] = {}
        self._suppressed: dict[tuple[str, str], int] = {}

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno < logging.WARNING or record.name == "teleopd.service":
            return True  # floods are warnings and errors; info lines (ready, reload, stop) and debug pass
        key = (record.name, str(record.msg))
        now = self._clock()
        with self._lock:
            last = self._last.get(key)
            if last is not None and now - last < self.window_s:
                self._suppressed[key] = self._suppressed.get(key, 0) + 1
                return False
            self._last[key] = now
            suppressed = self._suppressed.pop(key, 0)
            if len(self._last) > 4096:  # bounded memory whatever the message variety
                self._last.clear()
        if suppressed:
            record.msg = f"{record.msg} [repeated={suppressed} in the last {self.window_s:g}s]"
        return True


class _Formatter(logging.Formatter):
    def __init__(self, journal: bool):
        # journald stamps every line itself; a terminal needs the time.
        super().__init__("%(levelname)s %(name)s: %(message)s" if journal
                         else "%(asctime)s.%(msecs)03d %(levelname)s %(name)s: %(message)s", datefmt="%H:%M:%S")
        self.journal = journal

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record).replace("\n", " | ")  # one event, one line, even with a traceback
        return f"<{_SYSLOG_PRIORITY.get(record.levelno, 6)}>{text}" if self.journal else text


def stderr_is_journal(env: dict[str, str] | None = None) -> bool:
    """Whether stderr is connected to journald ($JOURNAL_STREAM names its device:inode)."""
    env = os.environ if env is None else env
    value = env.get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(x) for x in value.split(":"))
        st = os.fstat(sys.stderr.fileno())
    except (ValueError, OSError):
        return False
    return st.st_dev == dev and st.st_ino == ino


def setup(level: str = "info", window_s: float = 5.0) -> None:
    """Configure the root logger for the daemon: level, one-line format, repeat limiting."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_Formatter(stderr_is_journal()))
    handler.addFilter(RepeatFilter(window_s))
    root = logging.getLogger()
    for old in list(root.handlers):
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level.upper())
