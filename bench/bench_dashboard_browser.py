"""Dashboard latency as a user feels it: a key press on the size slider in Chromium until the counts
chart and the summary table on the page show the new numbers (kernel, websocket and drawing included).

    python -m bench dashboard_browser DATA_ROOT RUNS_DIR [--changes 20] [--tabs Counts 'Tree view' '3D map']
                                        [--reloads 0] [--load 0]

DATA_ROOT's first dataset must already be counted into RUNS_DIR (``make bench`` does it with the
dashboard's run folder layout); the served page reopens it. The slider's lower handle steps by 0.1
with the arrow keys, first up then down, so every change moves fruit between "counted" and "too
small". A change that shows no new number within 5 s is reported, not timed. ``--reloads N`` then
reloads the page N times (each reload starts a new kernel, as a user's visit does), timing each to
the saved counts' table. ``--load N`` keeps N more processes busy on the CPU all along (a count
running beside the page, a test suite): how a loaded machine changes what a user waits.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench.common import tests_module

SNAPSHOTS = {
    "Counts": ("() => { const p = Array.from(document.querySelectorAll('.js-plotly-plot'))"
               ".find(p => (p.data || []).some(t => t.name === 'corrected count'));"
               " const t = document.querySelector('table.fruitapp-summary');"
               " return JSON.stringify(p ? p.data.map(d => Array.from(d.y || [])) : null) + (t ? t.innerText : ''); }"),
    "Tree view": ("() => Array.from(document.querySelectorAll('img')).filter(i => i.offsetParent)"
                  ".map(i => i.src.length + ':' + i.src.slice(-40)).join('|')"),
    "3D map": "() => { const e = document.querySelector('.fruitapp-map-legend'); return e ? e.innerText : ''; }",
}
"""What a user looks at on each tab: the chart and table; the frame picture (a new blob per redraw);
the map's legend (its counts move with the scene's groups)."""


def serve(data_root: Path, runs: Path, log_path: Path) -> tuple[subprocess.Popen, str]:
    browserkit = tests_module("browserkit")
    port = browserkit.free_port()
    log = open(log_path, "w")
    proc = subprocess.Popen([sys.executable, "-m", "fruitapp.cli", "app", "--port", str(port), "--data-root",
                             str(data_root)], stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                            env=dict(os.environ, FRUITAPP_RUNS_DIR=str(runs)))
    browserkit.wait_for_port(port, proc)
    return proc, browserkit.served_url(log_path)


def open_page(page, url: str | None) -> tuple[float, float, float]:
    """Seconds from the request (``url``, or a reload for None) to the page's load event, to the
    dashboard's title, and to the saved counts' table."""
    start = time.perf_counter()
    if url is None:
        page.reload(timeout=120_000)
    else:
        page.goto(url, timeout=120_000)
    loaded = time.perf_counter() - start
    page.get_by_text("fruitapp: fruit counts per tree").wait_for(timeout=120_000)
    header = time.perf_counter() - start
    page.get_by_text("Opened the saved counts").wait_for(timeout=120_000)
    page.wait_for_function("() => document.querySelector('table.fruitapp-counts')", timeout=60_000)
    return loaded, header, time.perf_counter() - start


def busy(n: int) -> list[subprocess.Popen]:
    """``n`` processes spinning on the CPU until killed."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data_root", type=Path)
    parser.add_argument("runs_dir", type=Path)
    parser.add_argument("--changes", type=int, default=20)
    parser.add_argument("--reloads", type=int, default=0, help="reloads timed after the slider's changes")
    parser.add_argument("--tabs", nargs="+", default=list(SNAPSHOTS), choices=list(SNAPSHOTS),
                        help="the tabs shown while the slider moves, one after the other")
    parser.add_argument("--load", type=int, default=0, help="processes kept busy beside the page all along")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    spinning = busy(args.load)
    with tempfile.TemporaryDirectory() as tmp:
        proc, url = serve(args.data_root.resolve(), args.runs_dir.resolve(), Path(tmp) / "app.log")
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path="/usr/bin/chromium", headless=True,
                                            args=["--no-sandbox", "--disable-gpu"])
                page = browser.new_page(viewport={"width": 1366, "height": 900})
                loaded, header, ready = open_page(page, url)
                handle = page.locator(".noUi-target:has(.noUi-handle-upper) .noUi-handle-lower").first
                results = {}
                for tab in args.tabs:
                    page.get_by_role("tab", name=tab).click()
                    page.wait_for_timeout(3000)
                    handle.focus()
                    times, unchanged = [], 0
                    snapshot = SNAPSHOTS[tab]
                    for k in range(args.changes):
                        before = page.evaluate(snapshot)
                        t0 = page.evaluate("() => performance.now()")
                        page.keyboard.press("ArrowRight" if k < args.changes // 2 else "ArrowLeft")
                        try:
                            t1 = page.wait_for_function(f"(before) => {{ const now = ({snapshot})();"
                                                        " return now !== before ? performance.now() : false; }",
                                                        arg=before, polling="raf", timeout=5000).json_value()
                            times.append(t1 - t0)
                        except Exception:  # noqa: BLE001 - no new number within 5 s: say so
                            unchanged += 1
                        page.wait_for_timeout(300)
                    results[tab] = (times, unchanged)
                reloads = [open_page(page, None) for _ in range(args.reloads)]
                browser.close()
        finally:
            os.killpg(proc.pid, 15)
            proc.wait(timeout=30)
            for spinner in spinning:
                spinner.kill()
                spinner.wait()
    print(f"machine: {os.cpu_count()} cores, {args.load} more processes kept busy beside the page\n")
    print(f"page loaded {loaded:.1f} s, widgets drawn {header:.1f} s, saved counts shown {ready:.1f} s "
          "after the first request")
    for k, (loaded, header, ready) in enumerate(reloads, 1):
        print(f"reload {k}: page loaded {loaded:.1f} s, widgets drawn {header:.1f} s, saved counts shown {ready:.1f} s")
    print("| tab shown | changes timed | no change seen | median ms | worst ms |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for tab, (times, unchanged) in results.items():
        print(f"| {tab} | {len(times)} | {unchanged} | {statistics.median(times):.0f} | {max(times):.0f} |"
              if times else f"| {tab} | 0 | {unchanged} | - | - |")
    if args.changes and not any(times for times, _ in results.values()):
        raise SystemExit("no change was seen on the page")


if __name__ == "__main__":
    main()
