"""Options declared once: a frozen dataclass whose fields carry their command-line form.

    @dataclass(frozen=True)
    class SimOptions(ProcessOptions):
        speedup: float = option(1.0, "lockstep pacing: F x wall clock, 0 = as fast as possible")

From that one declaration, ``add_options`` builds the argparse arguments (of one class, or of several into
one parser, each name and flag once), ``from_args`` builds the options back from the parsed namespace, and
``to_argv`` writes the arguments that reproduce a set of options (the launcher starts each process with
it). The type annotation decides the argument's form: ``bool`` is a switch, ``bool | None`` takes on/off,
``tuple[str, ...]`` is repeatable, ``int``/``float``/``str`` (optionally ``| None``) take one value.
Validation lives in each class's ``__post_init__`` (a ValueError with a clear message), so options built in
code are checked exactly as options typed on a command line.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import types
import typing
from dataclasses import dataclass, field
from typing import Any, TypeVar

from hexlink.link.spin import SpinWait

T = TypeVar("T")
ON_OFF = ("on", "off")


def option(default: Any, help: str, *, flags: tuple[str, ...] = (), metavar: str | None = None,
           choices: tuple[str, ...] | None = None, parse: Any = None) -> Any:
    """A dataclass field that is also a command-line option (``--field-name`` unless ``flags`` are given; when
    several classes share a parser, a flag already taken is left out, so list a unique one first). ``parse``
    turns the typed text into the value when the annotation's type cannot (argparse's ``type``)."""
    meta = {"help": help, "flags": flags, "metavar": metavar, "choices": choices, "cli": True, "parse": parse}
    if isinstance(default, (list, dict, set)):
        raise TypeError("option defaults must be immutable (use a tuple)")
    return field(default=default, metadata=meta)


def flags_of(f: dataclasses.Field) -> tuple[str, ...]:
    return f.metadata.get("flags") or ("--" + f.name.replace("_", "-"),)


def cli_fields(cls: type) -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(cls) if f.metadata.get("cli")]


def _kind(hint: Any) -> tuple[str, type | None]:
    """(form, value type) of a field's annotation."""
    if hint is bool:
        return "switch", None
    origin = typing.get_origin(hint)
    if origin is tuple:
        return "repeat", typing.get_args(hint)[0]
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if args == [bool]:
            return "on_off", None
        return "value", args[0]
    return "value", hint


def add_options(parser: argparse.ArgumentParser, *classes: type, skip: tuple[str, ...] = (),
                choices: dict[str, tuple[str, ...]] | None = None) -> None:
    """Arguments for every option field of ``classes``; a name seen before (a shared field) and a flag taken
    before are added once. ``choices`` gives a field's choices where they come from a registry the options'
    module cannot import (the firmwares of a pair)."""
    names: set[str] = set(skip)
    taken: set[str] = set()
    for cls in classes:
        hints = typing.get_type_hints(cls)
        for f in cli_fields(cls):
            if f.name in names:
                continue
            names.add(f.name)
            flags = [fl for fl in flags_of(f) if fl not in taken]
            if not flags:
                raise ValueError(f"{cls.__name__}.{f.name}: every flag of it is taken")
            taken.update(flags)
            m = f.metadata
            kw: dict[str, Any] = {"dest": f.name, "help": m["help"]}
            kind, typ = _kind(hints[f.name])
            if kind == "switch":
                kw.update(action="store_true", default=f.default)
            elif kind == "on_off":
                kw.update(choices=ON_OFF, default=None)
            elif kind == "repeat":
                kw.update(action="append", default=None, type=typ, metavar=m["metavar"])
            else:
                kw.update(type=m.get("parse") or typ, default=f.default, metavar=m["metavar"],
                          choices=(choices or {}).get(f.name, m["choices"]))
            parser.add_argument(*flags, **{k: v for k, v in kw.items() if v is not None or k == "default"})


def from_args(cls: type[T], args: argparse.Namespace, **given: Any) -> T:
    """Options of ``cls`` from a parsed namespace (fields the parser did not have keep their defaults)."""
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in cli_fields(cls):
        if not hasattr(args, f.name):
            continue
        v = getattr(args, f.name)
        kind, _ = _kind(hints[f.name])
        if kind == "on_off":
            v = None if v is None else v == "on"
        elif kind == "repeat":
            v = f.default if v is None else tuple(v)
        values[f.name] = v
    values.update(given)
    return cls(**values)


def parse_options(cls: type[T], parser: argparse.ArgumentParser, argv: list[str] | None = None) -> T:
    """Parse ``argv`` into options of ``cls``; a value the options refuse is a usage error (exit 2), as a value
    argparse refuses is."""
    return options_or_usage(cls, parser, parser.parse_args(argv))


def options_or_usage(cls: type[T], parser: argparse.ArgumentParser, args: argparse.Namespace, **given: Any) -> T:
    try:
        return from_args(cls, args, **given)
    except ValueError as exc:
        parser.error(str(exc))


def _text(v: Any) -> str:
    return repr(float(v)) if isinstance(v, float) else str(v)


def to_argv(opts: Any) -> list[str]:
    """The arguments that give ``opts`` on the command line (fields at their default are left out)."""
    hints = typing.get_type_hints(type(opts))
    out: list[str] = []
    for f in cli_fields(type(opts)):
        v = getattr(opts, f.name)
        if v == f.default:
            continue
        flag = flags_of(f)[0]
        kind, _ = _kind(hints[f.name])
        if kind == "switch":
            if v:
                out.append(flag)
        elif kind == "on_off":
            out += [flag, "on" if v else "off"]
        elif kind == "repeat":
            for item in v:
                out += [flag, _text(item)]
        elif v is not None:
            out += [flag, _text(v)]
    return out


def fields_of(*classes: type) -> set[str]:
    return {f.name for cls in classes for f in dataclasses.fields(cls)}


# --- what both processes of the pair share ------------------------------------------------------------------

CLOCKS = ("lockstep", "realtime")
SENSOR_LINKS = ("state", "raw")      # --sensors: the sim link's frames
RATE_RANGE_HZ = (1.0, 10000.0)
MAX_SPIN_WAIT_US = 10000.0
AUTO = "auto"


def instance_number(text: str) -> int | None:
    """``--instance N``, or ``--instance auto`` (None): the launcher chooses a free instance."""
    if text.strip().lower() == AUTO:
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number 0..254 or 'auto', got {text!r}") from None


@dataclass(frozen=True)
class ProcessOptions:
    """The options the simulator and the flight controller share (given once to ``hexlink sitl``)."""

    instance: int | None = option(0, "run beside other pairs: ports + 10 x N, system id N + 1 (default 0); 'auto' "
                                     "(hexlink sitl): the first instance whose ports are all free", metavar="N|auto",
                                  parse=instance_number)
    clock: str = option("lockstep", "lockstep (the simulator owns time) or realtime (both on the wall clock)",
                        choices=CLOCKS)
    sensors: str = option("state", "what the sim link carries: state (attitude and position, docs/sitl.md) or raw "
                                   "(IMU, magnetometer, barometer and GPS as HIL_SENSOR and HIL_GPS; the flight "
                                   "controller estimates its state, docs/sensors.md)", choices=SENSOR_LINKS)
    rate: float | None = option(None, "controller tick rate [Hz] (default 400, from rates.toml); both processes "
                                      "must use the same", metavar="HZ")
    spin_wait_us: float = option(500.0, "lockstep: a wait for the peer polls this long before it sleeps [us], "
                                        "backing off where the peer is slow (0: always sleep; docs/sitl.md)",
                                 metavar="US")
    log_dir: str | None = option(None, "write the logs here (.tlog files, state and loop logs, JSON summaries)",
                                 metavar="DIR")
    verbose: bool = option(False, "say more (debug messages)", flags=("-v", "--verbose"))
    quiet: bool = option(False, "say less: warnings, errors and the ready / done lines only")

    def __post_init__(self) -> None:
        if self.instance == AUTO:
            object.__setattr__(self, "instance", None)      # None: chosen by the launcher when it starts
        if self.instance is not None and (isinstance(self.instance, str) or not 0 <= self.instance <= 254):
            raise ValueError(f"--instance must be in 0..254 or 'auto', got {self.instance}")
        if self.rate is not None and not (math.isfinite(self.rate)
                                          and RATE_RANGE_HZ[0] <= self.rate <= RATE_RANGE_HZ[1]):
            raise ValueError(f"--rate must be in [{RATE_RANGE_HZ[0]:g}, {RATE_RANGE_HZ[1]:g}] Hz, got {self.rate}")
        check_spin_wait_us(self.spin_wait_us)
        if self.clock not in CLOCKS:
            raise ValueError(f"--clock must be one of {CLOCKS}, got {self.clock!r}")
        if self.sensors not in SENSOR_LINKS:
            raise ValueError(f"--sensors must be one of {SENSOR_LINKS}, got {self.sensors!r}")

    def spin_wait(self) -> SpinWait | None:
        """The lockstep waits' polling (None in realtime, whose waits are the clock's)."""
        return SpinWait(self.spin_wait_us * 1e-6) if self.clock == "lockstep" else None


def check_spin_wait_us(value: float) -> None:
    """A ValueError unless ``value`` is a ``--spin-wait-us`` (the pair's processes and the relay take it)."""
    if not (math.isfinite(value) and 0 <= value <= MAX_SPIN_WAIT_US):
        raise ValueError(f"--spin-wait-us must be in [0, {MAX_SPIN_WAIT_US:g}] us, got {value}")


def positive(name: str, value: float | None, allow_none: bool = True) -> None:
    """A ValueError naming the option unless ``value`` is a positive finite number (or None where allowed)."""
    if value is None and allow_none:
        return
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"--{name.replace('_', '-')} must be a positive number, got {value!r}")
