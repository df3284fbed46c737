"""What a process holds: its resident memory, read from /proc (Linux)."""

from __future__ import annotations

from pathlib import Path


def rss_kib(pid: int | str = "self") -> int:
    """Resident set size of process ``pid`` (this one by default) in KiB (VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    raise RuntimeError(f"no VmRSS for pid {pid}")
