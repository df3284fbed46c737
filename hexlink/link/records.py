"""Typed parameter records as numpy structured arrays, for compiled loops over many vehicles.

``records_array(records)`` turns a list of records (NamedTuples of floats, bools, ints, tuples of floats, tuples of
rows and nested records) into one structured array whose fields compiled code reads by the same names (``P.m``,
``P.kd[0]``, ``D.forces[k]``). The array shape of a field comes from its annotation (a number, a tuple of numbers, a
tuple of rows) and the longest value, or from ``shapes`` where the caller fixes it (so that every batch has one
layout, and a compiled loop one signature); shorter values are padded with zeros.
"""

from __future__ import annotations

import functools
import typing
from collections.abc import Sequence

import numpy as np


def _is_record(value) -> bool:
    return isinstance(value, tuple) and hasattr(value, "_fields")


@functools.cache
def _hints(cls: type) -> dict:
    try:
        return typing.get_type_hints(cls)
    except (NameError, TypeError):
        return {}


def _kind(cls: type, name: str) -> str | int:
    """A field's form from its annotation: its scalar type (f8, i8, ?), 1 for a tuple of numbers, 2 for a tuple of
    rows."""
    hint = _hints(cls).get(name)
    if typing.get_origin(hint) is tuple:
        return 2 if typing.get_origin(typing.get_args(hint)[0]) is tuple else 1
    return {bool: "?", int: "i8"}.get(hint, "f8")


def _size(values: list, rank: int) -> tuple[int, ...]:
    """The shape that holds every one of ``values`` (tuples of numbers, or of rows), at least one row."""
    if rank == 1:
        return (max(1, max(len(v) for v in values)),)
    return (max(1, max(len(v) for v in values)), max(1, max((len(row) for v in values for row in v), default=0)))


def record_dtype(records: Sequence, shapes: dict[str, tuple[int, ...]] | None = None) -> np.dtype:
    """The structured dtype that holds every one of ``records`` (records of one NamedTuple type, None for a record
    left at zero): numbers as their annotation says (float, int, bool), tuples of numbers as float arrays of the
    longest one's length, tuples of rows as float tables of the longest one's shape (at least one row), records as
    nested records; ``shapes`` fixes the shape of the fields it names (at any depth)."""
    present = [r for r in records if r is not None]
    if not present:
        raise ValueError("no record to take the layout from")
    cls = type(present[0])
    fields = []
    for k, name in enumerate(cls._fields):
        first = present[0][k]
        if _is_record(first):
            fields.append((name, record_dtype([r[k] for r in present], shapes)))
            continue
        kind = _kind(cls, name)
        if isinstance(kind, str):
            fields.append((name, kind))
            continue
        shape = shapes[name] if shapes and name in shapes else _size([r[k] for r in present], kind)
        fields.append((name, "f8", shape))
    return np.dtype(fields)


def _put(column: np.ndarray, values: list, name: str) -> None:
    """Array fields' values into their (zeroed) column, each padded with zeros to the field's shape; a value too
    large for it is refused."""
    shape = column.shape[1:]
    if len(shape) == 1:
        lengths = {len(v) for v in values}
        if lengths == {shape[0]}:
            column[:] = values
            return
        if max(lengths) > shape[0]:
            raise ValueError(f"{name}: more than {shape[0]} values for its field")
        for i, v in enumerate(values):
            column[i, :len(v)] = v
        return
    n, width = shape
    if all(len(v) == n and all(len(r) == width for r in v) for v in values):
        column[:] = values
        return
    for i, v in enumerate(values):
        if not v:
            continue
        if len(v) > n or any(len(r) > width for r in v):
            raise ValueError(f"{name}: a table larger than its field's {n} x {width}")
        for r, row in enumerate(v):
            column[i, r, :len(row)] = row


def _fill(target: np.ndarray, records: list, dtype: np.dtype) -> None:
    """Field by field, every record at once (a column assignment each) into a zeroed array."""
    for k, name in enumerate(dtype.names):
        sub = dtype.fields[name][0]
        values = [r[k] for r in records]
        if sub.names is not None:
            _fill(target[name], values, sub)
        elif sub.shape:
            _put(target[name], values, name)
        else:
            target[name] = values


def records_array(records: Sequence, shapes: dict[str, tuple[int, ...]] | None = None) -> np.ndarray:
    """One structured array of ``records`` (``record_dtype``), zeros where a record is None."""
    dtype = record_dtype(records, shapes)
    out = np.zeros(len(records), dtype=dtype)
    present = [i for i, r in enumerate(records) if r is not None]
    if len(present) == len(records):
        _fill(out, list(records), dtype)
    else:
        part = np.zeros(len(present), dtype=dtype)
        _fill(part, [records[i] for i in present], dtype)
        out[present] = part
    return out
