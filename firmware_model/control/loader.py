"""Loading a user's controller from ``package.module:Class`` (``--controller``, ``RunSpec.controller``).

The module is imported with importlib in the flight-controller process, so it must be importable there: from
the directory the process starts in (the launcher's working directory), from ``PYTHONPATH``, or installed in
its environment. Every way this can fail is refused with a ``PluginError`` that says why.
"""

from __future__ import annotations

import importlib
import inspect
import os
import re
import sys

from firmware_model.control.plugin import COMMANDS, AttitudeController
from hexlink.link.airframe import Airframe

_DOTTED = r"[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*"
SPEC = re.compile(rf"^({_DOTTED}):([A-Za-z_][A-Za-z0-9_]*)$")


class PluginError(ValueError):
    """A controller spec that cannot be imported, does not implement the interface, or fails to build."""


def is_plugin_spec(text: str) -> bool:
    """Whether ``text`` names a plug-in (``module:Class``) rather than a built-in law (``smc``, ``pid``)."""
    return ":" in text


def parse_spec(spec: str) -> tuple[str, str]:
    m = SPEC.match(spec)
    if m is None:
        raise PluginError(f"controller {spec!r}: expected package.module:Class (e.g. examples.my_controller:"
                          "CascadedPD), or smc or pid")
    return m.group(1), m.group(2)


def load_class(spec: str) -> type:
    """The class ``spec`` names, imported; checked to have the interface's methods."""
    module_name, class_name = parse_spec(spec)
    here = os.getcwd()
    if here not in sys.path and "" not in sys.path:
        # as `python -m` finds it: the processes run that way, the `hexlink` command and scripts do not
        sys.path.append(here)
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        raise PluginError(f"controller {spec!r}: cannot import {module_name!r} ({exc}); the module must be "
                          "importable by the flight-controller process: run from the directory that holds "
                          "the package (it is searched last), set PYTHONPATH, or install it") from exc
    except Exception as exc:      # anything the user's module raises while it is imported
        raise PluginError(f"controller {spec!r}: importing {module_name!r} failed: "
                          f"{type(exc).__name__}: {exc}") from exc
    cls = getattr(module, class_name, None)
    if cls is None:
        raise PluginError(f"controller {spec!r}: module {module_name!r} has no {class_name!r}")
    if not inspect.isclass(cls):
        raise PluginError(f"controller {spec!r}: {class_name!r} is a {type(cls).__name__}, not a class")
    missing = [m for m in ("control", "reset") if not callable(getattr(cls, m, None))]
    if missing:
        raise PluginError(f"controller {spec!r}: {class_name} does not implement the controller interface: "
                          f"no {' or '.join(m + '()' for m in missing)} (docs/controllers.md)")
    return cls


def check_controller(ctrl: object, what: str) -> AttitudeController:
    """``ctrl`` if it implements the interface, else a PluginError that lists what is wrong."""
    problems = []
    name = getattr(ctrl, "name", None)
    if not (isinstance(name, str) and name):
        problems.append(f"name must be a non-empty str, got {name!r}")
    commands = getattr(ctrl, "commands", None)
    if commands not in COMMANDS:
        problems.append(f"commands must be one of {COMMANDS}, got {commands!r}")
    for method, args in (("reset", ()), ("control", (0.0, None, None, 0.0))):
        fn = getattr(ctrl, method, None)
        if not callable(fn):
            problems.append(f"no {method}()")
            continue
        try:
            inspect.signature(fn).bind(*args)
        except TypeError:
            problems.append(f"{method}() must take {'(t, state, setpoint, dt)' if args else 'no arguments'}")
        except ValueError:
            pass                  # no signature to inspect (a builtin): leave it to the first call
    if problems:
        raise PluginError(f"controller {what}: does not implement the controller interface: "
                          f"{'; '.join(problems)} (docs/controllers.md)")
    return ctrl  # type: ignore[return-value]


def load_controller(spec: str, airframe: Airframe) -> AttitudeController:
    """``Class(airframe)`` for ``spec`` = ``package.module:Class``, checked against the interface."""
    cls = load_class(spec)
    try:
        ctrl = cls(airframe)
    except Exception as exc:      # the user's constructor: whatever it raises is a refusal, not a crash
        raise PluginError(f"controller {spec!r}: {cls.__name__}(airframe) raised {type(exc).__name__}: {exc}") \
            from exc
    return check_controller(ctrl, repr(spec))
