#!/usr/bin/env python3
"""Fly a copter with MAVProxy driven through its own console: the commands a user types, sent on its stdin.

It starts `mavproxy.py --master URL`, waits until MAVProxy is online with the vehicle and has its parameters,
then types `mode GUIDED`, `arm throttle`, `takeoff ALT`, reads the altitude with `status GLOBAL_POSITION_INT`,
optionally `param load FILE` and `param show NAME` for each parameter in the file, then `mode LAND` and waits
for `DISARMED`. It prints one JSON line with what MAVProxy printed at each step and exits 0 only if every step
succeeded. Nothing from hexlink is imported.

    hexlink sitl --speedup 2 &
    python tools/fly_mavproxy.py --param-file tuned.parm   # udpin:127.0.0.1:14550; any URL with --master
    python tools/fly_mavproxy.py --instance 2              # the pair of `hexlink sitl --instance 2`: UDP 14570
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path


class Console:
    """MAVProxy on a pipe: what it prints is collected by a thread; every wait is bounded."""

    def __init__(self, master: str, cwd: str):
        exe = shutil.which("mavproxy.py") or str(Path(sys.executable).with_name("mavproxy.py"))
        self.proc = subprocess.Popen([sys.executable, exe, f"--master={master}", "--no-state"],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     text=True, cwd=cwd, env=dict(os.environ, PYTHONUNBUFFERED="1"),
                                     start_new_session=True)        # its own group: close() ends its helpers too
        self.out: list[str] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            with self.lock:
                self.out.append(line)

    def text(self) -> str:
        with self.lock:
            return "".join(self.out)

    def send(self, line: str) -> int:
        """Type a command; returns the output position before it, for ``expect(..., since=)``."""
        mark = len(self.text())
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()
        return mark

    def expect(self, pattern: str, timeout: float, since: int = 0) -> re.Match:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            m = re.search(pattern, self.text()[since:])
            if m:
                return m
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise RuntimeError(f"MAVProxy never printed {pattern!r}; its last output: {self.text()[-600:]!r}")

    def retry(self, command: str, pattern: str, timeout: float, each_s: float = 4.0) -> re.Match:
        """Type ``command`` until MAVProxy prints ``pattern`` (a lossy link loses commands and acks)."""
        end = time.monotonic() + timeout
        while True:
            mark = self.send(command)
            try:
                return self.expect(pattern, min(each_s, max(0.1, end - time.monotonic())), mark)
            except RuntimeError:
                if time.monotonic() >= end or self.proc.poll() is not None:
                    raise

    def close(self) -> None:
        """Ask MAVProxy to exit, then end its whole process group: MAVProxy forks helper processes that outlive it
        (orphans that would go on talking to the vehicle's port), and it does not exit when its stdin closes."""
        try:
            self.proc.stdin.write("set requireexit True\nexit\n")
            self.proc.stdin.flush()
            self.proc.stdin.close()
        except OSError:
            pass
        try:
            self.proc.wait(3)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self.proc.wait(5)


def fly(args) -> dict:
    seen: dict = {}
    with tempfile.TemporaryDirectory(prefix="mavproxy-") as cwd:
        con = Console(args.master, cwd)
        try:
            seen["online_system"] = int(con.expect(r"online system (\d+)", args.timeout).group(1))
            if args.signing_passphrase:                  # MAVProxy's own command: SETUP_SIGNING, then sign
                con.expect(r"Setup signing key", 10, con.send(f"signing setup {args.signing_passphrase}"))
            seen["parameters"] = int(con.expect(r"Received (\d+) parameters", args.timeout).group(1))
            con.retry("mode GUIDED", r"Mode GUIDED", args.timeout)
            end = time.monotonic() + args.timeout
            while True:
                con.retry("arm throttle", r"\bARMED\b", args.timeout, each_s=5.0)   # pre-arm checks may refuse
                # A retry after a lost ACK finds the first takeoff under way: "already flying" is then its answer.
                # Lost takeoffs can outlast DISARM_DELAY, and the vehicle disarms on the ground: arm again, as a
                # pilot would.
                m = con.retry(f"takeoff {args.alt:g}",
                              r"NAV_TAKEOFF: ACCEPTED|Takeoff: already flying|Takeoff: not armed",
                              max(0.1, end - time.monotonic()))
                if "not armed" not in m.group(0):
                    break
                seen["rearmed"] = seen.get("rearmed", 0) + 1
                if time.monotonic() >= end:
                    raise RuntimeError("the vehicle disarmed before every takeoff")
            alt_mm, end = 0, time.monotonic() + args.timeout
            while time.monotonic() < end and alt_mm < 1000 * (args.alt - 0.2):
                alt_mm = int(con.expect(r"relative_alt : (-?\d+)", 5, con.send("status GLOBAL_POSITION_INT")).group(1))
                time.sleep(0.3)
            seen["relative_alt_mm"] = alt_mm
            if alt_mm < 1000 * (args.alt - 0.2):
                raise RuntimeError(f"the vehicle climbed only to {alt_mm / 1000:.2f} m")
            if args.param_file:
                con.expect(r"Loaded \d+ parameters", 10, con.send(f"param load {Path(args.param_file).resolve()}"))
                shown = {}
                for line in Path(args.param_file).read_text().splitlines():
                    parts = line.split("#", 1)[0].replace(",", " ").split()
                    if len(parts) >= 2:
                        m = con.expect(rf"{parts[0]}\s+(-?[\d.eE+-]+)", 10, con.send(f"param show {parts[0]}"))
                        shown[parts[0]] = float(m.group(1))
                seen["params_shown"] = shown
            time.sleep(args.hold)
            mark = len(con.text())
            con.retry("mode LAND", r"Mode LAND", args.timeout)
            con.expect(r"DISARMED", args.timeout, mark)
            seen["disarmed"] = True
            seen["ok"] = True
        finally:
            con.close()
    return seen


def instance(text: str) -> int:
    """``--instance N``: hexlink's instance N has every port shifted by 10 N (GCS UDP 14550 + 10 N)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if not 0 <= n <= 254:
        raise argparse.ArgumentTypeError(f"must be in 0..254, got {n}")
    return n


def default_url(n: int) -> str:
    """Where the vehicle of instance ``n`` sends its ground-station telemetry: UDP 14550 + 10 n on 127.0.0.1."""
    return f"udpin:127.0.0.1:{14550 + 10 * n}"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, with ``master`` filled in for the ``--instance`` when not given."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--master", metavar="URL", help="the vehicle's link, as mavproxy.py --master (default "
                                                   "udpin:127.0.0.1:14550+10N, N the --instance)")
    p.add_argument("--instance", type=instance, default=0, metavar="N", help="the hexlink instance (default 0)")
    p.add_argument("--alt", type=float, default=5.0, help="takeoff altitude above home [m]")
    p.add_argument("--hold", type=float, default=1.0, help="seconds of wall clock to hold before landing")
    p.add_argument("--param-file", metavar="FILE.parm", help="load this file with `param load` while flying and "
                                                             "read each of its parameters back")
    p.add_argument("--signing-passphrase", metavar="TEXT", help="`signing setup TEXT` first: MAVLink 2 signing")
    p.add_argument("--timeout", type=float, default=40.0, help="the most any one step may take [s of wall clock]")
    args = p.parse_args(argv)
    args.master = args.master or default_url(args.instance)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        out = fly(args)
    except (RuntimeError, OSError) as exc:
        print(json.dumps({"ok": False, "error": str(exc)}))
        return 1
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
