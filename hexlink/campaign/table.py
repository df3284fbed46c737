"""A campaign's results: one row per flight, every input and every metric a column, in Parquet (pyarrow).

On disk, a results directory holds ``campaign.toml`` (the spec as run), ``parts/part-NNNNNN.parquet`` (one file per
finished chunk, each written to a temporary name and renamed, so a file is whole or absent) and, when the campaign
is complete, ``results.parquet`` (all parts, sorted by the flights' order). A campaign resumed over the same
directory reads the keys of its parts and flies only the flights that are missing: an interrupted run loses at most
the chunks that were in flight.
"""

from __future__ import annotations

import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

RESULTS = "results.parquet"
PARTS = "parts"


def _table(rows: list[dict]) -> pa.Table:
    columns: dict[str, list] = {}
    for row in rows:
        for k in row:
            columns.setdefault(k, [])
    for k in columns:
        columns[k] = [_cell(row.get(k)) for row in rows]
    return pa.table({k: _array(v) for k, v in columns.items()})


def _cell(v):
    if isinstance(v, (list, tuple, dict)):
        return str(v)
    return v


def _array(values: list) -> pa.Array:
    kinds = {type(v) for v in values if v is not None}
    if kinds <= {int, float} and float in kinds:
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    if len(kinds) > 1:
        return pa.array([None if v is None else str(v) for v in values], pa.string())
    return pa.array(values)


def _write_atomic(table: pa.Table, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    with open(tmp, "rb") as f:
        os.fsync(f.fileno())
    os.replace(tmp, path)


class ResultStore:
    def __init__(self, directory: str | Path):
        self.dir = Path(directory)
        self.parts = self.dir / PARTS
        self.parts.mkdir(parents=True, exist_ok=True)
        for stale in self.parts.glob(".*.tmp"):
            stale.unlink(missing_ok=True)         # a part that was being written when the run was stopped
        self._next = 1 + max((int(p.stem.split("-")[1]) for p in self.parts.glob("part-*.parquet")), default=0)

    def done_keys(self) -> set[str]:
        """The flights the table has a row for without an error (a flight that ended in an error, say a SITL pair
        that found no free instance, is flown again by the next run; its new row replaces the old)."""
        keys: set[str] = set()
        for p in sorted(self.parts.glob("part-*.parquet")):
            t = pq.read_table(p, columns=["key", "error"])
            for key, error in zip(t.column("key").to_pylist(), t.column("error").to_pylist()):
                if error is None:
                    keys.add(key)
                else:
                    keys.discard(key)
        return keys

    def row_keys(self) -> set[str]:
        """The flights the table has a row for, with or without an error."""
        keys: set[str] = set()
        for p in sorted(self.parts.glob("part-*.parquet")):
            keys.update(pq.read_table(p, columns=["key"]).column("key").to_pylist())
        return keys

    def append(self, rows: list[dict]) -> Path:
        path = self.parts / f"part-{self._next:06d}.parquet"
        self._next += 1
        _write_atomic(_table(rows), path)
        return path

    def rows(self, order: dict[str, int] | None = None) -> list[dict]:
        """Every flight's latest row (only the flights of ``order``, key -> its place in the campaign, if given;
        their ``index`` is then that place), in the campaign's order."""
        seen: dict[str, dict] = {}
        for p in sorted(self.parts.glob("part-*.parquet")):
            for row in pq.read_table(p).to_pylist():
                if order is None or row["key"] in order:
                    seen[row["key"]] = row
        if order is not None:
            for key, row in seen.items():
                row["index"] = order[key]
        return sorted(seen.values(), key=lambda r: r["index"])

    def consolidate(self, order: dict[str, int] | None = None) -> Path:
        """``results.parquet``: every flight's row (of ``order``), one table (columns a part lacks are null there)."""
        path = self.dir / RESULTS
        _write_atomic(_table(self.rows(order)), path)
        return path

    def drop_results(self) -> None:
        """The consolidated table no longer says what the campaign is (a run that changed or did not finish)."""
        (self.dir / RESULTS).unlink(missing_ok=True)


def read_results(path: str | Path) -> list[dict]:
    """The rows of a results directory (its consolidated table, or its parts so far) or of a Parquet file."""
    p = Path(path)
    if p.is_dir():
        if (p / RESULTS).exists():
            return pq.read_table(p / RESULTS).to_pylist()
        return ResultStore(p).rows()
    return pq.read_table(p).to_pylist()
