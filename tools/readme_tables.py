#!/usr/bin/env python3
"""Regenerate the documentation's tables from their sources: the parameter table from the flight controller's
own parameter definitions, the command and message table from the rules the vehicle checks commands against,
the `hexlink` command reference from its parser, and the benchmark tables from fresh runs of the benchmarks.

    python tools/readme_tables.py params                          # print the parameter table (Markdown)
    python tools/readme_tables.py params --check docs/reference.md # exit 1 if the page's copy is out of date
    python tools/readme_tables.py params --write docs/reference.md # replace the page's copy
    python tools/readme_tables.py commands --write docs/reference.md
    python tools/readme_tables.py cli --write docs/reference.md
    python tools/readme_tables.py client --write docs/client.md  # the ground-station client's API, from its docstrings
    python tools/readme_tables.py bench --seconds 20              # run the benchmarks, print their tables

A table sits in its file between `<!-- NAME:begin -->` and `<!-- NAME:end -->` (NAME: params, commands, cli,
client).
Benchmark figures depend on the machine and the moment, so they are printed to paste, never written
automatically.
"""

from __future__ import annotations

import argparse
import inspect
import re
import sys
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega

from firmware_model.control.gains import load_preset
from firmware_model.gcs.commands import COMMANDS, MESSAGES
from firmware_model.params import parameter_table
from firmware_model.settings import load_flight_settings
from hexlink.bench import headless, kernel, lockstep, realtime
from hexlink.cli import build_parser
from hexlink.gcs import client


def _num(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else f"{v:g}"


def param_table() -> str:
    preset = load_preset("default")
    rows = ["| name | default | units | range | what |", "|---|---|---|---|---|"]
    for d in parameter_table(preset.smc, preset.pid, load_flight_settings(), "smc", 400.0, 1):
        what = d.description + (" (read-only)" if d.read_only else "")
        rows.append(f"| `{d.name}` | {_num(d.default)} | {d.units or '-'} | {_num(d.lo)} .. {_num(d.hi)} | {what} |")
    return "\n".join(rows)


def command_table() -> str:
    """Every command (COMMAND_LONG / COMMAND_INT) with its parameter rules, then every message acted on."""
    rows = ["| command (id) | does | parameters checked | a value against the rules gets |", "|---|---|---|---|"]
    names = {v: k.removeprefix("MAV_RESULT_") for k, v in vars(_mavlink()).items() if k.startswith("MAV_RESULT_")}
    for c in COMMANDS.values():
        rules = "; ".join(p.describe() for p in c.params) or "-"
        refusals = sorted({names[p.refusal] for p in c.params} | ({"DENIED"} if c.params or c.frames else set()))
        got = (" or ".join(refusals) + ", with a STATUSTEXT naming the parameter") if refusals else "-"
        rows.append(f"| `{c.name}` ({c.id}) | {c.what} | {rules} | {got} |")
    rows += ["", "| message | accepted | a refusal gets | signed only |", "|---|---|---|---|"]
    for r in MESSAGES:
        rows.append(f"| `{r.name}` | {r.accepts} | {r.refusal} | {'yes' if r.guarded else 'no'} |")
    return "\n".join(rows)


def _mavlink():
    return ardupilotmega


CLI_WIDTH = 110          # the usage lines' width, fixed so the page does not depend on the terminal


def _commands(parser: argparse.ArgumentParser, path: str) -> list[tuple[str, str, argparse.ArgumentParser]]:
    """(command, its help, its parser) for every subcommand of ``parser``, depth first, in the parser's order."""
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help or "" for a in action._choices_actions}
            for name, child in action.choices.items():
                out.append((f"{path} {name}", helps.get(name, ""), child))
                out += _commands(child, f"{path} {name}")
    return out


def cli_table() -> str:
    """Every `hexlink` command: what it does and its usage, from the parser itself."""
    parser = build_parser()
    rows = ["| command | what it does |", "|---|---|"]
    usages = []
    for name, text, child in _commands(parser, "hexlink"):
        text = text.replace("|", "\\|")
        if any(isinstance(a, argparse._SubParsersAction) for a in child._actions):
            rows.append(f"| `{name} ...` | {text} |")
            continue
        rows.append(f"| `{name}` | {text} |")
        child.formatter_class = lambda prog: argparse.HelpFormatter(prog, width=CLI_WIDTH)
        usages.append(child.format_usage().removeprefix("usage: ").rstrip())
    return "\n".join(rows + ["", "```", *usages, "```"])


def public_api(module) -> list[tuple[str, object]]:
    """A module's public functions and classes, and each class's public methods and properties, in source order,
    as (qualified name, object)."""
    out = []
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        if inspect.isfunction(obj):
            out.append((name, obj))
        elif inspect.isclass(obj):
            out.append((name, obj))
            out += [(f"{name}.{attr}", member) for attr, member in vars(obj).items()
                    if not attr.startswith("_") and (inspect.isfunction(member) or isinstance(member, property))]
    return out


def _signature(fn) -> str:
    """``fn``'s signature as written, without ``self``."""
    return str(inspect.signature(fn, eval_str=True)).replace("(self, ", "(").replace("(self)", "()")


def client_reference() -> str:
    """``hexlink.gcs.client``'s public API from its docstrings: signatures, then what each does."""
    out = []
    for name, obj in public_api(client):
        if isinstance(obj, property):
            ret = inspect.signature(obj.fget, eval_str=True).return_annotation
            title = f"{name}" + ("" if ret is inspect.Signature.empty else f" -> {inspect.formatannotation(ret)}")
            title += " (property)"
        elif inspect.isclass(obj):
            title = f"class {name}" if issubclass(obj, Exception) else f"class {name}{_signature(obj.__init__)}"
        else:
            title = f"{name}{_signature(obj)}"
        out += [f"#### `{title}`", "", inspect.cleandoc(obj.__doc__ or "(undocumented)"), ""]
    return "\n".join(out).rstrip()


TABLES = {"params": param_table, "commands": command_table, "cli": cli_table, "client": client_reference}


def file_block(text: str, name: str) -> re.Match:
    """The table's block in a file: group 1 is the table (empty in a new block)."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    m = re.search(re.escape(begin) + r"\n(.*?)\n?" + re.escape(end), text, re.S)
    if not m:
        raise SystemExit(f"no {begin} ... {end} block in the file")
    return m


def table(args) -> int:
    made = TABLES[args.table]()
    if args.check or args.write:
        path = Path(args.check or args.write)
        text = path.read_text()
        block = file_block(text, args.table)
        if args.check:
            if block.group(1) != made:
                print(f"{path}: the {args.table} table is out of date; run tools/readme_tables.py {args.table} "
                      f"--write {path}")
                return 1
            print(f"{path}: the {args.table} table is up to date ({made.count(chr(10)) - 1} rows)")
            return 0
        end_marker = block.end(0) - len(f"<!-- {args.table}:end -->")
        path.write_text(text[:block.start(1)] + made + "\n" + text[end_marker:])
        print(f"{path}: {args.table} table written")
        return 0
    print(made)
    return 0


def bench(args) -> int:
    s = headless.measure(args.seconds, args.repeat)
    f = s["floor_x"]
    out = ["| configuration | simulated s per wall s | vs the numpy floor |", "|---|---|---|"]
    out += [f"| {r['label']} | {r['best_x']:.1f}x | {r['best_x'] / f:.1f}x |" for r in s["runs"]]
    out += [f"| numpy RK4 floor, paper model, 1 kHz | {f:.1f}x | 1 |", ""]
    out += kernel.markdown_table(kernel.measure(args.repeat)) + [""]
    m = lockstep.measure(args.seconds, args.repeat, args.exchanges, args.instance)
    hz, wire, raw = m["rate_hz"], m["wire"], m["raw"]
    out += ["| | exchanges or ticks per s | vs raw datagrams | vs the wire limit | x real time at 400 Hz |",
            "|---|---|---|---|---|"]
    w_sim, w_fc = (w * 1e6 for w in m["work_s"])
    for label, key in (("wire limit, raw datagrams, sleeping", "raw"),
                       (f"raw datagrams, polling {m['spin_us']:g} us first", "raw_polling"),
                       ("raw datagrams, sleeping, both on one CPU", "raw_one_cpu"),
                       ("wire limit, the same frames packed and parsed, polling", "wire"),
                       (f"raw datagrams, each side busy {w_sim:.0f} / {w_fc:.0f} us first (the pair's loop CPU), "
                        "sleeping on one CPU", "working"),
                       (f"raw datagrams, each side busy {w_sim:.0f} / {w_fc:.0f} us first, polling", "working_polling"),
                       ("lockstep pair, no logs, sleeping (`--spin-wait-us 0`)", "sleeping"),
                       ("lockstep pair, no logs, polling (the default)", "plain"),
                       ("lockstep pair, .tlog + state log, polling", "logged")):
        if m[key] == m[key]:                     # NaN: not measured (one CPU only, no affinity)
            out.append(f"| {label} | {m[key]:,.0f} | {m[key] / raw:.2f} | {m[key] / wire:.2f} | {m[key] / hz:.1f} |")
    out += ["", "| sim link codec, per exchange | pymavlink [us] | precompiled [us] | ratio |", "|---|---|---|---|"]
    for label, r in {**m["codec"]["operations"], "one exchange (all four)": m["codec"]["exchange"]}.items():
        out.append(f"| {label} | {r['pymavlink_us']:.1f} | {r['precompiled_us']:.1f} | "
                   f"{r['precompiled_us'] / r['pymavlink_us']:.2f} |")
    out.append("")
    fl, pr = realtime.floor(args.realtime_seconds), realtime.pair(args.realtime_seconds, args.instance + 1)
    out += ["| | floor | pair | pair - floor |", "|---|---|---|---|"]
    for label, key, sub in (("controller period error p50 [ms]", "period_error_ms", "p50"),
                            ("controller period error p99 [ms]", "period_error_ms", "p99"),
                            ("controller period error max [ms]", "period_error_ms", "max"),
                            ("ticks late by a whole period [%]", "late_by_a_period_pct", None),
                            ("sensor-to-PWM round trip p50 [ms]", "round_trip_ms", "p50"),
                            ("sensor-to-PWM round trip p99 [ms]", "round_trip_ms", "p99")):
        a, b = (fl[key][sub], pr[key][sub]) if sub else (fl[key], pr[key])
        out.append(f"| {label} | {a:.3f} | {b:.3f} | {b - a:+.3f} |")
    for sub in ("p50", "p99"):
        out.append(f"| controller compute per tick {sub} [ms] | - | {pr['compute_ms'][sub]:.3f} | - |")
    print("\n".join(out))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="table", required=True)
    for name, what in (("params", "the parameter table, from the controller's parameter definitions"),
                       ("commands", "the command and message table, from the rules commands are checked against"),
                       ("cli", "every hexlink command and its usage, from its parser"),
                       ("client", "the ground-station client's public API, from its docstrings")):
        pp = sub.add_parser(name, help=what)
        g = pp.add_mutually_exclusive_group()
        g.add_argument("--check", metavar="FILE", help="exit 1 if this file's table differs")
        g.add_argument("--write", metavar="FILE", help="replace this file's table")
        pp.set_defaults(func=table)
    pb = sub.add_parser("bench", help="run the benchmarks and print their tables")
    pb.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per headless and lockstep run")
    pb.add_argument("--repeat", type=int, default=3, help="runs per configuration (the best is shown)")
    pb.add_argument("--exchanges", type=int, default=20000, help="ping-pong exchanges per wire-limit run")
    pb.add_argument("--realtime-seconds", type=float, default=60.0, help="length of each realtime run")
    pb.add_argument("--instance", type=int, default=70, help="the pairs' instance (the realtime one takes the next)")
    pb.set_defaults(func=bench)
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
