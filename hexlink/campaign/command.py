"""`hexlink campaign run SPEC`, `hexlink campaign report DIR` and `hexlink campaign list`."""

from __future__ import annotations

import sys
from pathlib import Path

from hexlink.campaign.catalog import ENGINES, shipped_dir


def add_parser(sub) -> None:
    p = sub.add_parser("campaign", help="many flights over a grid or a random sample, into one results table")
    csub = p.add_subparsers(dest="campaign_command", required=True)
    r = csub.add_parser("run", help="fly a campaign file (or a shipped campaign by name), resuming what is missing")
    r.add_argument("spec", metavar="SPEC", help="a campaign file (docs/campaigns.md) or a shipped campaign's name")
    r.add_argument("--out", metavar="DIR", help="the results directory (default out/campaigns/<name>); a re-run "
                   "over it flies only the flights it does not have")
    r.add_argument("--engine", choices=ENGINES, help="override the file's engine")
    r.add_argument("--workers", type=int, metavar="N", help="local pool size (default: the number of CPUs)")
    r.add_argument("--dask", metavar="ADDR", help="run on a Dask cluster: tcp://scheduler:8786, or local:N to "
                   "start a LocalCluster of N worker processes on 127.0.0.1")
    r.add_argument("--limit", type=int, metavar="N", help="fly at most N of the missing flights, then stop")
    r.add_argument("--no-plots", action="store_true", help="no summary plots at the end")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.set_defaults(func=run_command)
    rep = csub.add_parser("report", help="the summary table and plots of a results directory")
    rep.add_argument("dir", metavar="DIR", help="a results directory written by `hexlink campaign run`")
    rep.add_argument("--spec", metavar="SPEC", help="the campaign file (default: the copy kept in DIR)")
    rep.set_defaults(func=report_command)
    ls = csub.add_parser("list", help="the campaigns shipped with hexlink")
    ls.set_defaults(func=list_command)


def add_tune_parser(sub) -> None:
    tuning = shipped_dir().parent / "tuning"
    t = sub.add_parser("tune", help="tune the SMC or PID gains over a robustness set of flights; write a .parm file")
    t.add_argument("--controller", choices=("smc", "pid"), default="smc")
    t.add_argument("--robust", metavar="FILE", default=str(tuning / "robust.toml"),
                   help="the flights the cost is the mean over (a campaign file without controller or gains; "
                        "default: the shipped robustness set)")
    t.add_argument("--held-out", metavar="FILE", default=str(tuning / "held-out.toml"),
                   help="the flights the result is judged on next to the paper's gains and the defaults")
    t.add_argument("--generations", type=int, default=20, help="differential-evolution generations (default 20)")
    t.add_argument("--popsize", type=int, default=8, help="population per dimension (default 8; 12 dimensions)")
    t.add_argument("--preset", default="default", help="the preset the other gains (PID filter, limits) come from")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", metavar="DIR", default="out/tune", help="where the .parm file and the report go")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=tune_command)


def tune_command(args) -> int:
    from hexlink.campaign.spec import CampaignError, load_campaign, resolve
    from hexlink.campaign.tune import report_text, tune, write_outputs
    if args.generations < 1 or args.popsize < 1:
        print("hexlink tune: --generations and --popsize must be >= 1", file=sys.stderr)
        return 2
    try:
        robust, held = load_campaign(resolve(args.robust)), load_campaign(resolve(args.held_out))
        result = tune(args.controller, robust, held, args.generations, args.popsize, args.seed, args.preset,
                      progress=not args.quiet)
    except (CampaignError, ValueError) as e:
        print(f"hexlink tune: {e}", file=sys.stderr)
        return 2
    print(report_text(result))
    for path in write_outputs(result, Path(args.out)):
        print(f"  wrote {path}")
    return 0


def _report(rows: list[dict], spec, directory: Path, plots: bool) -> None:
    from hexlink.campaign.report import summary_table, write_plots
    print(summary_table(rows, spec))
    if plots:
        for path in write_plots(rows, spec, directory / "plots"):
            print(f"  plot: {path}")


def run_command(args) -> int:
    from hexlink.campaign.runner import run_campaign
    from hexlink.campaign.spec import CampaignError, load_campaign, resolve
    from hexlink.campaign.table import ResultStore
    try:
        spec = load_campaign(resolve(args.spec))
    except CampaignError as e:
        print(f"hexlink campaign: {e}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("out") / "campaigns" / spec.name
    try:
        result = run_campaign(spec, out, engine=args.engine, workers=args.workers, dask=args.dask,
                              progress=not args.quiet, limit=args.limit)
    except (ValueError, OSError) as e:
        print(f"hexlink campaign: {e}", file=sys.stderr)
        return 2
    print(result.summary())
    rows = ResultStore(out).rows({f.key: f.index for f in spec.flights()})
    if rows:
        _report(rows, spec, out, plots=not args.no_plots)
    return 1 if result.lost_chunks else 0


def report_command(args) -> int:
    from hexlink.campaign.spec import CampaignError, load_campaign, resolve
    from hexlink.campaign.table import ResultStore
    directory = Path(args.dir)
    try:
        spec = load_campaign(resolve(args.spec) if args.spec else directory / "campaign.toml")
        rows = ResultStore(directory).rows({f.key: f.index for f in spec.flights()})
    except (CampaignError, OSError) as e:
        print(f"hexlink campaign: {e}", file=sys.stderr)
        return 2
    print(f"campaign {spec.name}: {len(rows)} of {len(spec.flights())} flights in {directory}")
    _report(rows, spec, directory, plots=True)
    return 0


def list_command(args) -> int:
    from hexlink.campaign.spec import load_campaign, shipped
    for name, path in shipped().items():
        spec = load_campaign(path)
        print(f"{name:<20} {len(spec.flights()):>6} flights  engine {spec.engine:<9} {spec.description}")
    return 0
