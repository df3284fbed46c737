"""The laws compiled as they stand, for loops over many vehicles: numba on the very functions the per-vehicle path
calls.

``compile_modules(*modules)`` compiles every plain function of the modules with numba (``fastmath=False``), each
one's calls to the others going to their compiled forms, and gives one module-like object per module
(``compiled["sim.rigid_body"].step``), which compiled code can call. They are not cached one by one: the loop that
calls them is (``cache=True``), with their code linked in, which halves the first compile and loads as fast. A
compiled loop and the per-vehicle path then run the same formulas in the same operation order and give the same
floats. Their typed parameter records reach compiled code as structured arrays (``hexlink.link.records``).

Only the batch kernel imports this (the SITL processes never load numba).
"""

from __future__ import annotations

import inspect
import types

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
