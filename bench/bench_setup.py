"""Setup benchmark: the README's two commands on a fresh clone, timed.

Clones this repository into a temporary folder, then times `make test` (first: creates .venv and
installs), `make test` again (must be fast: nothing to install), and `make app` until the dashboard
answers HTTP 200 on 127.0.0.1.

    python -m bench setup [--keep] [--once]

``--once`` skips the second `make test` (the full suite takes about 15 minutes on two cores).

The pip cache of the machine is used as it is (a machine that never installed these packages
downloads them once more).
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from bench.common import REPO, tests_module


def timed(command: list[str], cwd: Path, log: Path) -> float:
    started = time.perf_counter()
    with open(log, "w") as out:
        code = subprocess.call(command, cwd=cwd, stdout=out, stderr=subprocess.STDOUT)
    seconds = time.perf_counter() - started
    if code != 0:
        sys.exit(f"{' '.join(command)} failed with code {code}; see {log}")
    return seconds


def time_app(clone: Path, log: Path, timeout: float = 300) -> float:
    port = tests_module("browserkit").free_port()
    started = time.perf_counter()
    with open(log, "w") as out:
        proc = subprocess.Popen(["make", "app", f"PORT={port}"], cwd=clone, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
        try:
            while time.perf_counter() - started < timeout:
                if proc.poll() is not None:
                    sys.exit(f"make app exited with code {proc.returncode}; see {log}")
                try:
                    with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=60) as response:
                        if response.status == 200:
                            return time.perf_counter() - started
                except OSError:
                    time.sleep(0.3)
            sys.exit(f"make app did not serve within {timeout}s; see {log}")
        finally:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", action="store_true", help="keep the temporary clone")
    parser.add_argument("--once", action="store_true", help="run make test once (the fresh clone's), not twice")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="fruitapp-setup-"))
    clone = work / "fruitapp"
    subprocess.check_call(["git", "clone", "-q", str(REPO), str(clone)])
    commit = subprocess.check_output(["git", "rev-parse", "--short", "HEAD"], cwd=clone, text=True).strip()
    rows = [("make test (fresh clone: venv + install + all tests)", timed(["make", "test"], clone, work / "test1.log"))]
    if not args.once:
        rows.append(("make test (second time)", timed(["make", "test"], clone, work / "test2.log")))
    rows.append(("make app (until the page answers 200)", time_app(clone, work / "app.log")))
    log = (work / ("test1.log" if args.once else "test2.log")).read_text()
    tests = [line for line in log.splitlines() if " passed" in line and line.startswith("=")]
    tail = " + ".join(line.strip("= ") for line in tests) or log.strip().splitlines()[-1]
    print(f"Commit {commit}, Python {platform.python_version()}; last line of the test run: `{tail}`\n")
    print("| step | seconds |\n| --- | ---: |")
    for name, seconds in rows:
        print(f"| {name} | {seconds:.0f} |")
    if args.keep:
        print(f"\nclone kept in {clone}")
    else:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
