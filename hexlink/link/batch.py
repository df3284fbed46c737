"""The laws compiled as they stand, for loops over many vehicles: numba on the very functions the per-vehicle path
calls.

``compile_modules(*modules)`` compiles every plain function of the modules with numba (``fastmath=False``), each
one's calls to the others going to their compiled forms, and gives one module-like object per module
(``compiled["sim.rigid_body"].step``), which compiled code can call. They are not cached one by one: the loop that
calls them is (``cache=True``), with their code linked in, which halves the first compile and loads as fast. A
compiled loop and the per-vehicle path then run the same formulas in the same operation order and give the same
floats. Their typed parameter records reach compiled code as structured arrays (``hexlink.link.records``).

``refresh_stale_cache`` and ``compile_once`` look after a cached entry point: its cache dropped when any module
linked into it changes, and one process at a time compiling it. The batch kernel's loop and the simulator's
compiled physics (``sim.compiled``) use them.
"""

from __future__ import annotations

import fcntl
import hashlib
import inspect
import types
from collections.abc import Sequence
from pathlib import Path

import numba
from numba import njit


def compile_modules(*modules: types.ModuleType) -> dict[str, types.ModuleType]:
    """{module name: a module of its functions compiled}, the functions' calls to each other rebound to the
    compiled forms (compiled lazily, when the code that calls them is)."""
    plain = {id(obj): obj for m in modules for obj in vars(m).values()
             if inspect.isfunction(obj) and obj.__module__ == m.__name__}
    made: dict[int, tuple] = {}
    for f in plain.values():
        scope = dict(f.__globals__)
        copy = types.FunctionType(f.__code__, scope, f.__name__, f.__defaults__, f.__closure__)
        copy.__qualname__, copy.__module__, copy.__doc__ = f.__qualname__, f.__module__, f.__doc__
        made[id(f)] = (njit(cache=False, fastmath=False)(copy), scope)
    for _, scope in made.values():
        for name, value in list(scope.items()):
            if id(value) in made and plain[id(value)] is value:
                scope[name] = made[id(value)][0]
    out = {}
    for m in modules:
        compiled = types.ModuleType(f"{m.__name__} (compiled)")
        for name, obj in vars(m).items():
            if id(obj) in made and plain[id(obj)] is obj:
                setattr(compiled, name, made[id(obj)][0])
        out[m.__name__] = compiled
    return out


def refresh_stale_cache(entry, sources: Sequence[types.ModuleType], name: str) -> None:
    """numba's cache of ``entry`` (a ``cache=True`` function) checks only its own file, so it would keep an older copy
    of a law changed in another module: keep a digest of every module in ``sources`` beside the cache, and drop the
    cached code when any of them has changed."""
    digest = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in sources)).hexdigest()
    try:
        stamp = Path(entry._cache._cache_path) / f"{name}.law-sources.sha256"
        if stamp.is_file() and stamp.read_text() == digest:
            return
        entry._cache.flush()
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except (OSError, AttributeError):   # a read-only install (numba caches elsewhere), or numba's cache API moved
        pass


def compile_once(entry, args: tuple, name: str) -> None:
    """Compile ``entry`` for these arguments' types, or load it from the cache, one process at a time: processes
    started together on a cold cache (a test suite's workers, a campaign's, a pair's) would otherwise each compile
    it, for seconds of CPU each; the first writes the cache and the others load it."""
    signature = tuple(numba.typeof(a) for a in args)
    try:
        lock_path = Path(entry._cache._cache_path) / f"{name}.compile.lock"
        lock_path.parent.mkdir(parents=True, exist_ok=True)
        lock = open(lock_path, "a")
    except (OSError, AttributeError):   # no writable cache directory: nothing to share, compile alone
        entry.compile(signature)
        return
    with lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        entry.compile(signature)
