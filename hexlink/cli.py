"""The `hexlink` command."""

from __future__ import annotations

import argparse
import sys


def _rate(value: str) -> float:
    try:
        f = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {value!r}") from None
    if not (f > 0 and f < 1e6):
        raise argparse.ArgumentTypeError(f"rate must be a positive number of Hz, got {value}")
    return f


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

    ls = esub.add_parser("link-sweep", help="SMC vs PID takeoff/hold/land over a grid of link loss and delay")
    ls.add_argument("--losses", default="0,0.1,0.2,0.3", help="loss probabilities, each way")
    ls.add_argument("--delays-ms", default="0,10,25,50", help="one-way delays [ms] (+-30%% jitter)")
    ls.add_argument("--seed", type=int, default=0)
    ls.add_argument("--json", metavar="FILE")
    ls.add_argument("--plots", metavar="DIR")
    ls.add_argument("--workers", type=int, default=None)
    ls.add_argument("--no-progress", action="store_true")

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


def _add_bench(sub) -> None:
    bench = sub.add_parser("bench", help="benchmarks (figures are printed, never asserted)")
    bsub = bench.add_subparsers(dest="bench", required=True)
    bsim = bsub.add_parser("sim", help="closed-loop headless flight speed in simulated s per wall s")
    bsim.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    bsim.add_argument("--repeat", type=int, default=3)
    bsim.add_argument("--profile", action="store_true", help="print where a tick's time goes (cProfile)")
    block = bsub.add_parser("lockstep", help="lockstep SITL ticks per second next to the wire limit")
    block.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per lockstep run")
    block.add_argument("--repeat", type=int, default=3)
    block.add_argument("--exchanges", type=int, default=20000, help="ping-pong exchanges per wire-limit run")
    block.add_argument("--profile", action="store_true", help="also profile both processes")
    brt = bsub.add_parser("realtime", help="realtime loop timing and latency next to the machine's floor")
    brt.add_argument("--seconds", type=float, default=60.0, help="length of each run (floor, then the pair)")


def _speedup(value: str) -> float:
    try:
        f = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {value!r}") from None
    if not (f >= 0 and f < 1e6):
        raise argparse.ArgumentTypeError(f"speed-up must be >= 0 (0 = as fast as possible), got {value}")
    return f


def _add_sitl(sub) -> None:
    p = sub.add_parser("sitl", help="start the simulator and the flight controller as two processes",
                       description="Start the SITL pair (simulator + flight controller over MAVLink/UDP on "
                                   "127.0.0.1). Prints a line containing 'ready' once both talk; Ctrl-C stops both.")
    p.add_argument("--controller", choices=("smc", "pid"), default="smc")
    p.add_argument("--preset", default="default", help="controller gain preset (default, paper)")
    p.add_argument("--feedforward", choices=("on", "off"), help="PID hover feed-forward (default: the preset's)")
    p.add_argument("--clock", choices=("lockstep", "realtime"), default="lockstep")
    p.add_argument("--speedup", type=_speedup, default=1.0, help="lockstep: F x wall clock; 0 = as fast as possible")
    p.add_argument("--rate", type=_rate, default=None, metavar="HZ", help="controller rate (default 400)")
    p.add_argument("--physics-substeps", type=int, default=None, help="RK4 steps per controller tick (default 2)")
    p.add_argument("--reference", help="scripted reference flown from start-up, e.g. 'paper' or 'z=5' or "
                                       "'0:z=2; 10:z=5,yaw=90deg' (until the GCS commands land, the way to fly)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many simulated seconds")
    p.add_argument("--log-dir", metavar="DIR", help="write .tlog files, the state log and flight.json")
    p.add_argument("--instance", type=int, default=0, help="run beside others: ports + 10 x N, system id N + 1")
    p.add_argument("--gcs", metavar="URL", action="append", default=[],
                   help="another ground-station link (udpout:H:P, udpin:H:P, tcpin:H:P; repeatable; 'none' drops "
                        "the defaults udpout 127.0.0.1:14550+10N and tcpin 127.0.0.1:5760+10N)")
    p.add_argument("--params", metavar="FILE.parm", help="parameter file: loaded at start, saved on every change")
    p.add_argument("--plant", choices=("rigid_body", "paper"), default="rigid_body")
    p.add_argument("--vehicle", metavar="FILE.toml", help="the simulated vehicle (and the controller's model)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="a simulated-vehicle parameter error, e.g. body.mass_kg=2.5 (the controller keeps its model)")
    p.add_argument("--disturbances", metavar="FILE.toml", help="disturbance schedule for the simulator")
    p.add_argument("--paper-disturbance", choices=("none", "jump", "load", "loss"))
    p.add_argument("--noise", action="store_true", help="the paper's sensor noise")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--faults", metavar="SPEC", help="inject faults on the sim <-> controller link through a relay, "
                                                    "e.g. 'loss=0.1,delay=5ms,jitter=3ms,seed=1' (docs/faults.md)")
    p.add_argument("--gcs-faults", metavar="SPEC", help="inject faults on the UDP ground-station link (14550)")
    p.add_argument("--quiet", action="store_true", help="do not echo the processes' output")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hexlink", description=__doc__,
                                     epilog="hexlink sim ... / hexlink fc ... start one process of the pair "
                                            "(see hexlink sim --help, hexlink fc --help)")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_sitl(sub)
    sub.add_parser("sim", help="the simulator process alone (options: hexlink sim --help)", add_help=False)
    sub.add_parser("fc", help="the flight-controller process alone (options: hexlink fc --help)", add_help=False)
    sub.add_parser("relay", help="a fault-injecting MAVLink/UDP relay (options: hexlink relay --help)",
                   add_help=False)
    demo = sub.add_parser("demo", help="start the pair and fly takeoff, hold, move, land through the GCS link")
    demo.add_argument("--controller", choices=("smc", "pid"), default="smc")
    demo.add_argument("--speedup", type=_speedup, default=1.0, help="lockstep pacing (default 1: real time)")
    demo.add_argument("--instance", type=int, default=0)
    demo.add_argument("--out", default="out/demo", help="where the summary, plots and logs go (default out/demo)")
    from hexlink.gcs_cli import add_client_commands
    add_client_commands(sub, "the vehicle's GCS link (default udpin:127.0.0.1:14550+10N; "
                             "tcp:127.0.0.1:5760 if another ground station holds 14550)")
    rep = sub.add_parser("report", help="a timing-and-loss report of a flight from its logs, with plots")
    rep.add_argument("flight_dir", help="a --log-dir of hexlink sitl (or out/demo/logs)")
    rep.add_argument("--plots", metavar="DIR", help="where the PNGs go (default FLIGHT_DIR/report)")
    rep.add_argument("--json", metavar="FILE", help="write the report as JSON")
    _add_experiment(sub)
    _add_bench(sub)
    return parser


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
        from hexlink.logs import write_json
        write_json(path, out)
        print(f"JSON written to {path}")


def _sitl(args) -> int:
    from hexlink.launcher import PairOptions, run_sitl
    opts = PairOptions(instance=args.instance, clock=args.clock, speedup=args.speedup, rate_hz=args.rate,
                       physics_substeps=args.physics_substeps, controller=args.controller, preset=args.preset,
                       feedforward=None if args.feedforward is None else args.feedforward == "on",
                       reference=args.reference, duration_s=args.duration, log_dir=args.log_dir, plant=args.plant,
                       vehicle=args.vehicle, vehicle_set=tuple(args.set), model=args.vehicle,
                       disturbances=args.disturbances, paper_disturbance=args.paper_disturbance, noise=args.noise,
                       seed=args.seed, gcs=tuple(args.gcs), params=args.params, faults=args.faults,
                       gcs_faults=args.gcs_faults)
    return run_sitl(opts, echo=not args.quiet)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "sim":
        from sim.process import main as sim_main
        return sim_main(argv[1:], prog="hexlink sim")
    if argv and argv[0] == "fc":
        from firmware_model.process import main as fc_main
        return fc_main(argv[1:], prog="hexlink fc")
    if argv and argv[0] == "relay":
        from hexlink.relay import main as relay_main
        return relay_main(argv[1:], prog="hexlink relay")
    args = build_parser().parse_args(argv)
    if args.command == "sitl":
        return _sitl(args)
    if args.command == "report":
        from hexlink.report import run_report
        try:
            print(run_report(args.flight_dir, args.plots, args.json))
        except FileNotFoundError as exc:
            print(f"hexlink report: {exc}", file=sys.stderr)
            return 1
        return 0
    if args.command == "demo":
        from hexlink.demo import run_demo
        return run_demo(out_dir=args.out, controller=args.controller, speedup=args.speedup, instance=args.instance)
    if args.command in ("arm", "disarm", "takeoff", "land", "mode", "param", "watch"):
        from hexlink.gcs_cli import run_client_command
        return run_client_command(args)
    if args.command == "experiment" and args.experiment == "paper" and args.via == "sitl":
        from hexlink.experiments.sitl_paper import format_sitl_report, run_paper_via_sitl
        out = run_paper_via_sitl(rate_hz=args.rate, fidelity=args.plant, duration_s=args.duration,
                                 preset=args.preset, groups=tuple(args.only) if args.only else ("tables",),
                                 workers=args.workers, progress=not args.no_progress, keep_logs=args.keep_logs)
        print(format_sitl_report(out))
        _write_json(args.json, out)
        return 0
    if args.command == "experiment" and args.experiment == "paper":
        from hexlink.experiments.paper import format_report, run_paper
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
    if args.command == "experiment" and args.experiment == "link-sweep":
        from hexlink.experiments.link_sweep import format_link_sweep, run_link_sweep
        out = run_link_sweep(losses=_floats(args.losses, "--losses"), delays_ms=_floats(args.delays_ms, "--delays-ms"),
                             seed=args.seed, workers=args.workers, progress=not args.no_progress,
                             plots_dir=args.plots)
        print(format_link_sweep(out))
        _write_json(args.json, out)
        for p in out.get("plots", []):
            print(f"plot: {p}")
        return 0
    if args.command == "experiment" and args.experiment == "rate":
        from hexlink.experiments.rate import format_rate_report, run_rate_study
        presets = tuple(args.preset) if args.preset else ("paper", "default")
        out = run_rate_study(rates_hz=_floats(args.rates, "--rates"),
                             delays_s=[d / 1000.0 for d in _floats(args.delays_ms, "--delays-ms")],
                             presets=presets, fidelity=args.plant, duration_s=args.duration,
                             workers=args.workers, progress=not args.no_progress, plots_dir=args.plots)
        print(format_rate_report(out))
        _write_json(args.json, out)
        return 0
    if args.command == "bench" and args.bench == "lockstep":
        from hexlink.experiments.bench_lockstep import bench_lockstep
        print(bench_lockstep(seconds=args.seconds, repeat=args.repeat, exchanges=args.exchanges,
                             profile=args.profile))
        return 0
    if args.command == "bench" and args.bench == "realtime":
        from hexlink.experiments.bench_realtime import bench_realtime
        print(bench_realtime(seconds=args.seconds))
        return 0
    if args.command == "bench" and args.bench == "sim":
        from hexlink.experiments.bench_sim import bench_sim
        print(bench_sim(seconds=args.seconds, repeat=args.repeat, profile=args.profile))
        return 0
    return 2


if __name__ == "__main__":
    sys.exit(main())
