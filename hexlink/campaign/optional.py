"""Optional extras, imported only when asked for: a missing one is a clear error naming the extra to install."""

from __future__ import annotations

from types import ModuleType

DASK_INSTALL = "pip install 'hexlink[dask]'"


class MissingExtra(RuntimeError):
    """An option needs an extra that is not installed; the message says which and how to install it."""


def dask_distributed(what: str) -> ModuleType:
    """Dask's ``distributed``, or ``MissingExtra`` saying that ``what`` needs the dask extra."""
    try:
        import distributed  # noqa: PLC0415 - Dask is an optional extra, imported when a cluster is asked for
    except ImportError:
        raise MissingExtra(f"{what} needs the dask extra: {DASK_INSTALL}") from None
    return distributed
