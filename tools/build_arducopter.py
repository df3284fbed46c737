#!/usr/bin/env python3
"""Build ArduCopter SITL from ArduPilot's public source, for `hexlink sitl --firmware ardupilot` and the tests.

The steps are ArduPilot's own (its "Building ArduPilot" guide), run one after the other, each printed first:

    git clone --branch BRANCH https://github.com/ArduPilot/ardupilot.git DIR   (skipped if DIR is a checkout)
    git -C DIR checkout REF                                                   (with --ref)
    git -C DIR submodule update --init --recursive
    ./waf configure --board sitl                                              (in DIR)
    ./waf copter                                                              (in DIR)

and the binary lands in DIR/build/sitl/bin/arducopter. It needs git, a C++ toolchain (g++ or clang) and Python with
ArduPilot's build requirements (``pip install empy==3.3.4 pexpect future``; ArduPilot's
Tools/environment_install/install-prereqs-ubuntu.sh installs them all); on a 2-core machine the build takes about
20 minutes. Then point hexlink at it:

    export HEXLINK_ARDUCOPTER=DIR/build/sitl/bin/arducopter         # the tests find it there
    hexlink sitl --firmware ardupilot --ardupilot-bin $HEXLINK_ARDUCOPTER

ArduPilot is GPLv3; hexlink does not ship or link it, it talks to the binary over UDP (docs/ardupilot.md).
"""

from __future__ import annotations

import argparse
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

REPO_URL = "https://github.com/ArduPilot/ardupilot.git"


def steps(dest: Path, branch: str, ref: str | None, jobs: int | None, clone: bool) -> list[tuple[list[str], Path]]:
    """The commands, each with the directory it runs in."""
    out: list[tuple[list[str], Path]] = []
    if clone:
        out.append((["git", "clone", "--branch", branch, REPO_URL, str(dest)], dest.parent))
    if ref:
        out.append((["git", "-C", str(dest), "checkout", ref], dest.parent))
    out.append((["git", "-C", str(dest), "submodule", "update", "--init", "--recursive"], dest.parent))
    out.append(([sys.executable, "waf", "configure", "--board", "sitl"], dest))
    out.append(([sys.executable, "waf", "copter"] + (["-j", str(jobs)] if jobs else []), dest))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dest", default="ardupilot", help="where the ArduPilot checkout goes (default ./ardupilot)")
    p.add_argument("--branch", default="master", help="the branch to clone (default master)")
    p.add_argument("--ref", help="a commit or tag to check out after cloning, for a reproducible build")
    p.add_argument("--jobs", "-j", type=int, help="parallel compile jobs (default: waf's choice)")
    p.add_argument("--dry-run", action="store_true", help="print the steps, run nothing")
    args = p.parse_args(argv)
    dest = Path(args.dest).expanduser().resolve()
    clone = not (dest / ".git").exists()
    plan = steps(dest, args.branch, args.ref, args.jobs, clone)
    missing = [tool for tool in ("git",) if shutil.which(tool) is None]
    if not args.dry_run and missing:
        print(f"build_arducopter: {', '.join(missing)} not found; install it first", file=sys.stderr)
        return 2
    for cmd, cwd in plan:
        print(f"$ (cd {shlex.quote(str(cwd))} && {shlex.join(cmd)})", flush=True)
        if args.dry_run:
            continue
        cwd.mkdir(parents=True, exist_ok=True)
        r = subprocess.run(cmd, cwd=cwd)
        if r.returncode != 0:
            print(f"build_arducopter: step failed with exit code {r.returncode}: {shlex.join(cmd)}", file=sys.stderr)
            return 1
    binary = dest / "build" / "sitl" / "bin" / "arducopter"
    if args.dry_run:
        print(f"the binary would be {binary}")
        return 0
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        print(f"build_arducopter: the build finished but {binary} is not there", file=sys.stderr)
        return 1
    print(f"built {binary}\n  export HEXLINK_ARDUCOPTER={binary}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
