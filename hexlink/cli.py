"""The `hexlink` command: each subcommand's parser is declared next to what it runs and dispatched through
``set_defaults(func=...)``; the process commands (``sim``, ``fc``, ``sitl``) derive theirs from the processes'
options classes."""

from __future__ import annotations

import argparse
import os
import sys

from firmware_model.control.loader import PluginError, is_plugin_spec, load_class
from firmware_model.options import FcOptions
from hexlink.campaign.command import add_parser as add_campaign_parser
from hexlink.campaign.command import add_tune_parser
from hexlink.campaign.optional import MissingExtra
from hexlink.gcs.commands import add_client_commands, run_client_command
from hexlink.link.logs import write_json
from hexlink.link.options import add_options, options_or_usage
from hexlink.scenario.command import add_parser as add_scenario_parser
from hexlink.sitl import relay
from hexlink.sitl.firmwares import FIRMWARES
from hexlink.sitl.options import PAIR_MANAGED, PairOptions
from hexlink.testing import check_fc
from sim import process as sim_process
from sim.options import SimOptions


def _rate(value: str) -> float:
    try:
        f = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {value!r}") from None
    if not (f > 0 and f < 1e6):
        raise argparse.ArgumentTypeError(f"rate must be a positive number of Hz, got {value}")
    return f


def _floats(text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SystemExit(f"hexlink: {what}: expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise SystemExit(f"hexlink: {what}: empty list")
    return values


def _write_json(path: str | None, out: dict) -> None:
    if path:
        write_json(path, out)
        print(f"JSON written to {path}")


# --- the processes -----------------------------------------------------------------------------------------
# Each command imports what it runs when it runs: `hexlink mode GUIDED` should not pay for the simulator, the
# benchmarks and the experiments (the whole package takes about a second to import).

def _run_sim(args) -> int:
    return sim_process.run(options_or_usage(SimOptions, args.parser, args))


def _run_fc(args) -> int:
    from firmware_model import process as fc_process
    return fc_process.run(options_or_usage(FcOptions, args.parser, args))


def _run_sitl(args) -> int:
    from hexlink.sitl.launcher import run_sitl
    try:
        opts = PairOptions.from_args(args)
    except ValueError as exc:
        args.parser.error(str(exc))
    return run_sitl(opts, echo=not opts.sim.quiet)


def _run_relay(args) -> int:
    return relay.run(args)


def _add_processes(sub) -> None:
    p = sub.add_parser("sitl", help="start the simulator and the flight controller as two processes",
                       description="Start the SITL pair (simulator + flight controller over MAVLink/UDP on "
                                   "127.0.0.1). Prints a line containing 'ready' once both talk; Ctrl-C stops both. "
                                   "--quiet also stops echoing the processes' output.")
    add_options(p, SimOptions, FcOptions, PairOptions, skip=PAIR_MANAGED,
                choices={**sim_process.option_choices(), "firmware": tuple(FIRMWARES)})
    p.set_defaults(func=_run_sitl, parser=p)
    p = sub.add_parser("sim", help="the simulator process alone", description="The simulator process (the "
                                                                              "vehicle side of the sim link).")
    add_options(p, SimOptions, choices=sim_process.option_choices())
    p.set_defaults(func=_run_sim, parser=p)
    p = sub.add_parser("fc", help="the flight-controller process alone", description="The flight-controller "
                                                                                     "process.")
    add_options(p, FcOptions)
    p.set_defaults(func=_run_fc, parser=p)
    p = sub.add_parser("relay", help="a fault-injecting MAVLink/UDP relay between two endpoints")
    relay.add_relay_arguments(p)
    p.set_defaults(func=_run_relay)


# --- flying ------------------------------------------------------------------------------------------------

def _run_demo(args) -> int:
    from hexlink.demo import run_demo
    return run_demo(out_dir=args.out, controller=args.controller, speedup=args.speedup, instance=args.instance)


def _run_report(args) -> int:
    from hexlink.sitl.report import run_report
    try:
        print(run_report(args.flight_dir, args.plots, args.json))
    except FileNotFoundError as exc:
        print(f"hexlink report: {exc}", file=sys.stderr)
        return 1
    return 0


def _controller(value: str) -> str:
    try:
        FcOptions(controller=value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


def _speedup(value: str) -> float:
    try:
        f = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {value!r}") from None
    if not (f >= 0 and f < 1e6):
        raise argparse.ArgumentTypeError(f"speed-up must be >= 0 (0 = as fast as possible), got {value}")
    return f


def _add_flying(sub) -> None:
    demo = sub.add_parser("demo", help="start the pair and fly takeoff, hold, move, land through the GCS link")
    demo.add_argument("--controller", default="smc", type=_controller,
                      help="smc, pid or a plug-in package.module:Class (docs/controllers.md)")
    demo.add_argument("--speedup", type=_speedup, default=1.0, help="lockstep pacing (default 1: real time)")
    demo.add_argument("--instance", type=int, default=0)
    demo.add_argument("--out", default="out/demo", help="where the summary, plots and logs go (default out/demo)")
    demo.set_defaults(func=_run_demo)
    add_client_commands(sub, "the vehicle's GCS link (default tcp:127.0.0.1:5760+10N, the vehicle's TCP server, so "
                             "a ground station listening on UDP 14550+10N keeps its telemetry)", run_client_command)
    rep = sub.add_parser("report", help="a timing-and-loss report of a flight from its logs, with plots")
    rep.add_argument("flight_dir", help="a --log-dir of hexlink sitl (or out/demo/logs)")
    rep.add_argument("--plots", metavar="DIR", help="where the PNGs go (default FLIGHT_DIR/report)")
    rep.add_argument("--json", metavar="FILE", help="write the report as JSON")
    rep.set_defaults(func=_run_report)


# --- experiments -------------------------------------------------------------------------------------------

def _run_paper(args) -> int:
    from hexlink.experiments.paper import format_report, run_paper
    from hexlink.experiments.sitl_paper import format_sitl_report, run_paper_via_sitl
    if args.via == "sitl":
        out = run_paper_via_sitl(rate_hz=args.rate, fidelity=args.plant, duration_s=args.duration,
                                 preset=args.preset, groups=tuple(args.only) if args.only else ("tables",),
                                 workers=args.workers, progress=not args.no_progress, keep_logs=args.keep_logs)
        print(format_sitl_report(out))
        _write_json(args.json, out)
        return 0
    groups = tuple(args.only) if args.only else ("tables", "mass", "inertia")
    out = run_paper(rate_hz=args.rate, fidelity=args.plant, duration_s=args.duration, preset=args.preset,
                    json_path=args.json, plots_dir=args.plots, workers=args.workers,
                    progress=not args.no_progress, groups=groups)
    print(format_report(out))
    if args.json:
        print(f"JSON written to {args.json}")
    for p in out.get("plots", []):
        print(f"plot: {p}")
    return 0


def _run_link_sweep(args) -> int:
    from hexlink.experiments.link_sweep import format_link_sweep, run_link_sweep
    try:
        controllers = tuple(_controller(c.strip()) for c in args.controllers.split(",") if c.strip())
        for c in controllers:
            if is_plugin_spec(c):
                load_class(c)                   # refused here, with the reason, rather than in every worker
    except (argparse.ArgumentTypeError, PluginError) as exc:
        print(f"hexlink experiment link-sweep: {exc}", file=sys.stderr)
        return 2
    out = run_link_sweep(losses=_floats(args.losses, "--losses"), delays_ms=_floats(args.delays_ms, "--delays-ms"),
                         controllers=controllers, seed=args.seed, workers=args.workers,
                         progress=not args.no_progress, plots_dir=args.plots)
    print(format_link_sweep(out))
    _write_json(args.json, out)
    for p in out.get("plots", []):
        print(f"plot: {p}")
    return 0


def _run_rate(args) -> int:
    from hexlink.experiments.rate import format_rate_report, run_rate_study
    presets = tuple(args.preset) if args.preset else ("paper", "default")
    out = run_rate_study(rates_hz=_floats(args.rates, "--rates"),
                         delays_s=[d / 1000.0 for d in _floats(args.delays_ms, "--delays-ms")],
                         presets=presets, fidelity=args.plant, duration_s=args.duration,
                         workers=args.workers, progress=not args.no_progress, plots_dir=args.plots)
    print(format_rate_report(out))
    _write_json(args.json, out)
    return 0


def _names(text: str, known: tuple[str, ...], what: str) -> tuple[str, ...]:
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    bad = [n for n in names if n not in known]
    if bad or not names:
        raise SystemExit(f"hexlink: {what}: expected some of {', '.join(known)}, got {text!r}")
    return names


def _px4_given(px4_bin: str | None, command: str, without: str) -> str | None:
    """The PX4 binary of --px4-bin or $HEXLINK_PX4; if neither, say so on stderr (what runs without it)."""
    from hexlink.sitl.px4 import PX4_ENV, find_px4

    binary = find_px4(px4_bin)
    if binary is None:
        print(f"hexlink {command}: PX4 was not given (--px4-bin PATH or ${PX4_ENV}): {without}", file=sys.stderr)
    return binary


def _run_vs_ardupilot(args) -> int:
    from hexlink.experiments.vs_ardupilot import (
        CONTROLLERS,
        DEFAULT_CONTROLLERS,
        SCENARIOS,
        format_vs_ardupilot,
        run_vs_ardupilot,
    )
    from hexlink.sitl.px4 import BUILD_HINT

    scenarios = _names(args.scenarios, SCENARIOS, "--scenarios")
    px4_bin = _px4_given(args.px4_bin, "experiment vs-ardupilot", "no PX4 flights")
    default = ",".join(DEFAULT_CONTROLLERS + (("px4",) if px4_bin else ()))
    controllers = _names(args.controllers or default, CONTROLLERS, "--controllers")
    binary = args.ardupilot_bin or os.environ.get("HEXLINK_ARDUCOPTER")
    if "arducopter" in controllers and not binary:
        print("hexlink experiment vs-ardupilot: the arducopter runs need --ardupilot-bin PATH or HEXLINK_ARDUCOPTER "
              "(your own arducopter SITL binary: ArduPilot's \"Building the code\" guide and its SITL setup guide, "
              "on ardupilot.org, say how to get one), or leave arducopter out of --controllers", file=sys.stderr)
        return 2
    if "px4" in controllers and not px4_bin:
        print(f"hexlink experiment vs-ardupilot: the px4 runs need --px4-bin PATH ({BUILD_HINT}), or leave px4 out "
              f"of --controllers", file=sys.stderr)
        return 2

    def progress(res: dict) -> None:
        if not args.no_progress:
            print(f"  {res['scenario']:<10} {res['controller']:<10} {res['wall_s']:6.1f} s"
                  + (f"  FAILED: {res['error']}" if res.get("error") else ""), file=sys.stderr, flush=True)

    out = run_vs_ardupilot(binary, scenarios, controllers, instance=args.instance, out_dir=args.out,
                           preset=args.preset, progress=progress, px4_bin=px4_bin)
    print(format_vs_ardupilot(out))
    _write_json(args.json, out)
    for p in out.get("plots", []):
        print(f"plot: {p}")
    failed = [r for row in out["scenarios"].values() for r in row.values() if r.get("error")]
    return 1 if failed else 0


def _add_experiment(sub) -> None:
    exp = sub.add_parser("experiment", help="headless experiments (the paper's tables and beyond)")
    esub = exp.add_subparsers(dest="experiment", required=True)

    paper = esub.add_parser("paper", help="the paper's SMC-vs-PID comparison and robustness tests")
    paper.add_argument("--rate", type=_rate, default=None, metavar="HZ",
                       help="sample the controller at HZ (default: continuous-time, as the paper)")
    paper.add_argument("--plant", choices=("paper", "rigid_body"), default="paper",
                       help="plant fidelity (rigid_body is the model-error test)")
    paper.add_argument("--preset", default="paper", help="controller gain preset (default: paper)")
    paper.add_argument("--duration", type=float, default=20.0, help="horizon T [s] (default 20)")
    paper.add_argument("--only", choices=("tables", "mass", "inertia"), action="append",
                       help="run only these groups (repeatable)")
    paper.add_argument("--json", metavar="FILE", help="write the results as JSON")
    paper.add_argument("--plots", metavar="DIR", help="write the figures as PNG files")
    paper.add_argument("--workers", type=int, default=None, help="parallel processes (default: CPUs)")
    paper.add_argument("--no-progress", action="store_true", help="no progress bar")
    paper.add_argument("--via", choices=("inprocess", "sitl"), default="inprocess",
                       help="sitl: fly each run through the two real processes in lockstep and show the IAE next "
                            "to the in-process runs (sampled at --rate, default 400 Hz; tables group unless --only)")
    paper.add_argument("--keep-logs", metavar="DIR", help="--via sitl: keep each flight's logs under DIR")
    paper.set_defaults(func=_run_paper)

    ls = esub.add_parser("link-sweep", help="SMC vs PID takeoff/hold/land over a grid of link loss and delay")
    ls.add_argument("--losses", default="0,0.1,0.2,0.3", help="loss probabilities, each way")
    ls.add_argument("--delays-ms", default="0,10,25,50", help="one-way delays [ms] (+-30%% jitter)")
    ls.add_argument("--controllers", default="smc,pid",
                    help="comma-separated: smc, pid, plug-ins package.module:Class (default smc,pid)")
    ls.add_argument("--seed", type=int, default=0)
    ls.add_argument("--json", metavar="FILE")
    ls.add_argument("--plots", metavar="DIR")
    ls.add_argument("--workers", type=int, default=None)
    ls.add_argument("--no-progress", action="store_true")
    ls.set_defaults(func=_run_link_sweep)

    rate = esub.add_parser("rate", help="SMC and PID against controller rate and loop delay")
    rate.add_argument("--preset", action="append", help="gain presets to study (default: paper and default)")
    rate.add_argument("--rates", default="100,200,400,500,1000,2000", help="controller rates [Hz]")
    rate.add_argument("--delays-ms", default="0,2.5,5,10,20", help="added loop delays [ms]")
    rate.add_argument("--plant", choices=("paper", "rigid_body"), default="paper")
    rate.add_argument("--duration", type=float, default=6.0, help="horizon of each run [s] (default 6)")
    rate.add_argument("--json", metavar="FILE")
    rate.add_argument("--plots", metavar="DIR")
    rate.add_argument("--workers", type=int, default=None)
    rate.add_argument("--no-progress", action="store_true")
    rate.set_defaults(func=_run_rate)

    vs = esub.add_parser("vs-ardupilot", help="ArduCopter vs the paper's SMC and PID on identical physics: step, gust, "
                                              "loss of lift, GCS blackout, GCS link faults")
    vs.add_argument("--ardupilot-bin", metavar="PATH", help="the arducopter SITL binary (default $HEXLINK_ARDUCOPTER)")
    vs.add_argument("--scenarios", default="step,gust,loss,blackout,gcs-faults",
                    help="which scenarios (comma-separated)")
    vs.add_argument("--px4-bin", metavar="PATH", help="the px4 binary of a PX4 SITL build (default $HEXLINK_PX4): "
                                                      "PX4 flies too")
    vs.add_argument("--controllers", default=None,
                    help="which flight controllers (comma-separated: arducopter, smc, pid, px4; default "
                         "arducopter,smc,pid, and px4 when a PX4 binary is given)")
    vs.add_argument("--preset", default="default", help="the gain preset of hexlink's SMC and PID (default: default)")
    vs.add_argument("--instance", type=int, default=0, help="the first instance; each controller takes the next")
    vs.add_argument("--out", default="out/vs_ardupilot", help="where the logs and the plot go")
    vs.add_argument("--json", metavar="FILE")
    vs.add_argument("--no-progress", action="store_true")
    vs.set_defaults(func=_run_vs_ardupilot)


# --- benchmarks --------------------------------------------------------------------------------------------

def _run_bench_sim(args) -> int:
    from hexlink.bench.headless import bench_sim
    print(bench_sim(seconds=args.seconds, repeat=args.repeat, profile=args.profile, controller=args.controller))
    return 0


def _run_bench_kernel(args) -> int:
    from hexlink.bench.kernel import bench_kernel
    print(bench_kernel(repeat=args.repeat, profile=args.profile))
    return 0


def _run_bench_lockstep(args) -> int:
    from hexlink.bench.lockstep import bench_lockstep
    print(bench_lockstep(seconds=args.seconds, repeat=args.repeat, exchanges=args.exchanges, profile=args.profile,
                         controller=args.controller, load=args.load))
    return 0


def _run_bench_realtime(args) -> int:
    from hexlink.bench.realtime import bench_realtime
    print(bench_realtime(seconds=args.seconds, profile=args.profile, controller=args.controller, load=args.load))
    return 0


def _run_bench_ardupilot(args) -> int:
    from hexlink.bench import json_link
    from hexlink.bench.ardupilot import bench_ardupilot, format_rows, measure

    binary = args.ardupilot_bin or os.environ.get("HEXLINK_ARDUCOPTER")
    if not binary and not args.sim_only:
        print("hexlink bench ardupilot: needs --ardupilot-bin PATH or HEXLINK_ARDUCOPTER (your own arducopter SITL "
              "binary: ArduPilot's \"Building the code\" guide and its SITL setup guide, on ardupilot.org, say how "
              "to get one), or --sim-only for the simulator's rows alone", file=sys.stderr)
        return 2
    print(json_link.table(json_link.measure(frames=args.frames)), flush=True)
    px4_bin = _px4_given(args.px4_bin, "bench ardupilot", "no row \"PX4 on hexlink's physics\"")
    print()
    if args.sim_only:
        if px4_bin:                    # PX4's row needs no ArduCopter: next to hexlink's own pair
            rows = measure(None, args.seconds, args.instance, own=(), on=(), logs=False, px4_bin=px4_bin)
            print(format_rows(rows, args.seconds))
        return 0
    print(bench_ardupilot(binary, seconds=args.seconds, instance=args.instance, px4_bin=px4_bin))
    return 0


def _non_negative_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"expected 0 or more, got {n}")
    return n


def _add_bench(sub) -> None:
    bench = sub.add_parser("bench", help="benchmarks (figures are printed, never asserted)")
    bsub = bench.add_subparsers(dest="bench", required=True)
    bsim = bsub.add_parser("sim", help="closed-loop headless flight speed in simulated s per wall s")
    bsim.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    bsim.add_argument("--repeat", type=int, default=3)
    bsim.add_argument("--profile", action="store_true", help="print where a tick's time goes (cProfile)")
    bsim.add_argument("--controller", default="smc", type=_controller,
                      help="smc, pid or a plug-in package.module:Class (docs/controllers.md)")
    bsim.set_defaults(func=_run_bench_sim)
    bker = bsub.add_parser("kernel", help="the batch flight kernel's vehicle-steps per s at N = 1 ... 1024, next to "
                                          "the per-vehicle path")
    bker.add_argument("--repeat", type=int, default=3)
    bker.add_argument("--profile", action="store_true", help="also split a batch of 1024 into set-up, loop, results")
    bker.set_defaults(func=_run_bench_kernel)
    block = bsub.add_parser("lockstep", help="lockstep SITL ticks per second next to the wire limit")
    block.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per lockstep run")
    block.add_argument("--repeat", type=int, default=3)
    block.add_argument("--exchanges", type=int, default=20000, help="ping-pong exchanges per wire-limit run")
    block.add_argument("--profile", action="store_true", help="also profile both processes")
    block.add_argument("--controller", default="smc", type=_controller,
                      help="smc, pid or a plug-in package.module:Class (docs/controllers.md)")
    block.add_argument("--load", type=_non_negative_int, default=0, metavar="N",
                       help="run N CPU-bound processes beside the bench, as on a shared runner")
    block.set_defaults(func=_run_bench_lockstep)
    brt = bsub.add_parser("realtime", help="realtime loop timing and latency next to the machine's floor")
    brt.add_argument("--seconds", type=float, default=60.0, help="length of each run (floor, then the pair)")
    brt.add_argument("--profile", action="store_true", help="then profile both processes in a run of their own")
    brt.add_argument("--controller", default="smc", type=_controller,
                      help="smc, pid or a plug-in package.module:Class (docs/controllers.md)")
    brt.add_argument("--load", type=_non_negative_int, default=0, metavar="N",
                     help="run N CPU-bound processes beside the floor and the pair, as on a shared runner")
    brt.set_defaults(func=_run_bench_realtime)
    bap = bsub.add_parser("ardupilot", help="ArduCopter on hexlink's physics in lockstep next to ArduCopter on its own "
                                            "physics and hexlink's own pair")
    bap.add_argument("--ardupilot-bin", metavar="PATH", help="the arducopter SITL binary (default $HEXLINK_ARDUCOPTER)")
    bap.add_argument("--px4-bin", metavar="PATH", help="the px4 binary of a PX4 SITL build (default $HEXLINK_PX4): "
                                                       "adds the row \"PX4 on hexlink's physics\"")
    bap.add_argument("--seconds", type=float, default=5.0, help="wall seconds measured per configuration")
    bap.add_argument("--instance", type=int, default=75, help="the instance every run uses in turn")
    bap.add_argument("--frames", type=int, default=20000,
                     help="frames per run of the simulator against a peer that does no work (the first rows)")
    bap.add_argument("--sim-only", action="store_true",
                     help="no ArduCopter: the simulator against a peer that does no work (and with --px4-bin, PX4 "
                          "on hexlink's physics next to hexlink's own pair)")
    bap.set_defaults(func=_run_bench_ardupilot)
    bsc = bsub.add_parser("scenarios", help="the shipped scenario library in lockstep next to the in-process loop")
    bsc.add_argument("--instance", type=int, default=72, help="the instance every scenario uses in turn")
    bsc.set_defaults(func=_run_bench_scenarios)
    bca = bsub.add_parser("campaign", help="flights per second of each campaign engine, and Dask's overhead over the "
                                           "local pool")
    bca.add_argument("--seconds", type=float, default=5.0, help="simulated seconds per flight")
    bca.add_argument("--workers", type=int, default=None, help="pool and LocalCluster size (default: the CPUs)")
    bca.add_argument("--no-sitl", action="store_true", help="leave out the SITL pairs")
    bca.add_argument("--no-dask", action="store_true", help="leave out the LocalCluster")
    bca.set_defaults(func=_run_bench_campaign)


def _run_bench_campaign(args) -> int:
    from hexlink.bench.campaign import bench_campaign
    print(bench_campaign(args.seconds, args.workers, not args.no_sitl, not args.no_dask))
    return 0


def _run_bench_scenarios(args) -> int:
    from hexlink.bench.scenarios import bench_scenarios
    print(bench_scenarios(args.instance))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hexlink", description="hexlink: a SITL flight-controller bridge over "
                                                                  "MAVLink for a hexacopter")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_processes(sub)
    _add_flying(sub)
    _add_experiment(sub)
    _add_bench(sub)
    add_scenario_parser(sub)
    add_campaign_parser(sub)
    add_tune_parser(sub)
    p = sub.add_parser("check-fc", help="check a flight-controller process against the sim-link contract",
                       description=check_fc.__doc__.split("\n\n")[0])
    check_fc.add_arguments(p)
    p.set_defaults(func=check_fc.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return args.func(args)
    except MissingExtra as exc:
        print(f"hexlink: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:          # Ctrl-C: what was kept, if the command says, and no traceback
        print(f"\nhexlink: {str(exc) or 'interrupted'}", file=sys.stderr)
        return 130
    except BrokenPipeError:                   # `hexlink watch | head`: the reader left; nothing more to say
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # so the interpreter's final flush of stdout cannot fail again
        return 141


if __name__ == "__main__":
    sys.exit(main())
