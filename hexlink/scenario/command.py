"""`hexlink scenario run FILE... | --library` and `hexlink scenario list`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from hexlink.scenario.spec import Scenario

DEFAULT_INSTANCE = 100


def add_parser(sub) -> None:
    p = sub.add_parser("scenario", help="declarative flight tests: run scenario files, list the shipped library")
    ssub = p.add_subparsers(dest="scenario_command", required=True)
    r = ssub.add_parser("run", help="fly scenario files and judge their expectations (exit 1 if one fails)")
    r.add_argument("files", nargs="*", metavar="FILE.toml", help="scenario files (see docs/testing.md)")
    r.add_argument("--library", action="store_true", help="also every scenario shipped with hexlink")
    r.add_argument("--controllers", metavar="LIST", help="fly each scenario with each of these controllers "
                   "(comma-separated, e.g. smc,pid), overriding the files' own")
    r.add_argument("--workers", type=int, default=1, help="scenarios flown at once, each on its own instance")
    r.add_argument("--instance-start", type=int, default=DEFAULT_INSTANCE, metavar="N",
                   help=f"each scenario flies on the first free instance from N (default {DEFAULT_INSTANCE}), as "
                        "`hexlink sitl --instance auto` chooses one")
    r.add_argument("--out", metavar="DIR", help="keep each flight's logs under DIR (default: removed)")
    r.add_argument("--junit", metavar="FILE.xml", help="write a JUnit XML report")
    r.add_argument("--json", metavar="FILE.json", help="write the results as JSON")
    r.add_argument("--quiet", action="store_true", help="no line per scenario as it ends")
    r.set_defaults(func=run_command)
    ls = ssub.add_parser("list", help="the shipped scenarios and what each checks")
    ls.set_defaults(func=list_command)


def expand(files: list[str], with_library: bool, controllers: str | None) -> list[Scenario]:
    from hexlink.scenario.spec import ScenarioError, library, load
    paths = [Path(f) for f in files] + (library() if with_library else [])
    if not paths:
        raise ScenarioError("no scenario files given (FILE.toml ... or --library)")
    scenarios = [load(p) for p in paths]
    if controllers:
        names = [c.strip() for c in controllers.split(",") if c.strip()]
        scenarios = [s.with_sitl(controller=c) for s in scenarios for c in names]
        for s in scenarios:
            s.options()                                   # a bad controller name is refused before anything flies
    return scenarios


def run_command(args: argparse.Namespace) -> int:
    from hexlink.scenario import report
    from hexlink.scenario.runner import run_many
    from hexlink.scenario.spec import ScenarioError
    if args.workers < 1:
        print("hexlink scenario run: --workers must be at least 1", file=sys.stderr)
        return 2
    try:
        scenarios = expand(args.files, args.library, args.controllers)
    except ScenarioError as exc:
        print(f"hexlink scenario run: {exc}", file=sys.stderr)
        return 2

    def progress(r) -> None:
        if not args.quiet:
            print(f"  {r.verdict:<5} {r.scenario.name} ({r.wall_s:.1f} s)", file=sys.stderr,
                  flush=True)

    results = run_many(scenarios, args.workers, args.instance_start, args.out, on_result=progress)
    print(report.table(results))
    if args.json:
        report.write_json(results, args.json)
    if args.junit:
        Path(args.junit).write_text(report.junit(results))
    return 0 if all(r.ok for r in results) else 1


def list_command(args: argparse.Namespace) -> int:
    from hexlink.scenario.spec import library, load
    for path in library():
        sc = load(path)
        print(f"{path.stem}: {sc.description}")
        for e in sc.expect:
            print(f"    expects {e.describe()}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="hexlink")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
