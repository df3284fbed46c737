"""How the processes report: the ``logging`` module, one logger per process and per link.

Loggers are ``hexlink.<process>`` (``sim``, ``fc``, ``relay``) and ``hexlink.<process>.<link>`` below them
(``hexlink.sim.link``, ``hexlink.fc.link``, ``hexlink.fc.gcs``). Lines look as they always have:

    sim ready: 127.0.0.1:9003 -> flight controller 127.0.0.1:9002, ...    (NOTICE: the life-cycle lines)
    sim: motor answers back at t=3.200 s                                   (INFO)
    sim: error: no answer from the flight controller ...                   (WARNING and above, on stderr)

The life-cycle lines (ready, linked, done) are what the launcher and users' scripts wait for, so they are
logged at NOTICE, between INFO and WARNING: ``--quiet`` (WARNING and NOTICE) keeps them, ``-v`` adds DEBUG.
"""

from __future__ import annotations

import logging
import sys

NOTICE = 25
logging.addLevelName(NOTICE, "NOTICE")


class _ProcessFormatter(logging.Formatter):
    def __init__(self, prog: str):
        super().__init__()
        self.prog = prog

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if record.exc_info:
            msg += "\n" + self.formatException(record.exc_info)
        if record.levelno == NOTICE:
            return f"{self.prog} {msg}"
        if record.levelno == logging.INFO:
            return f"{self.prog}: {msg}"
        return f"{self.prog}: {record.levelname.lower()}: {msg}"


class _Below(logging.Filter):
    def __init__(self, level: int):
        super().__init__()
        self.level = level

    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno < self.level


def process_logger(prog: str, verbose: bool = False, quiet: bool = False) -> logging.Logger:
    """The logger ``hexlink.<prog>``, set up once per process: life-cycle and information on stdout, warnings
    and errors on stderr, both unbuffered line by line."""
    log = logging.getLogger(f"hexlink.{prog}")
    for h in list(log.handlers):
        log.removeHandler(h)
    fmt = _ProcessFormatter(prog)
    out = logging.StreamHandler(sys.stdout)
    out.addFilter(_Below(logging.WARNING))
    err = logging.StreamHandler(sys.stderr)
    err.setLevel(logging.WARNING)
    for h in (out, err):
        h.setFormatter(fmt)
        log.addHandler(h)
    log.setLevel(logging.DEBUG if verbose else NOTICE if quiet else logging.INFO)
    log.propagate = False
    return log
