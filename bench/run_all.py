"""`make bench`: render the benchmark datasets (fixed seeds, both presets), run every benchmark, and
rewrite docs/BENCHMARKS.md from their output (machine, date and command of each section).

    python bench/run_all.py [--data /tmp/fruitapp-bench] [--only NAME ...] [--out docs/BENCHMARKS.md]

Sections whose inputs are missing (the segmentation benchmarks need ../shared/data) are reported as
skipped, never filled with old numbers. Takes a few hours on the 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data"
PY = sys.executable
SEEDS = (1, 2, 3)
TREES, FRAMES, SIZE = 6, 50, "960x720"


def datasets(data: Path) -> list[Path]:
    return [data / f"{p}_s{s}" for p in ("day", "night") for s in SEEDS]


def render(data: Path) -> None:
    for d in datasets(data):
        preset, seed = d.name.split("_s")
        subprocess.run([PY, "-m", "fruitapp.cli", "synth", "--preset", preset, "--seed", seed, "--trees", str(TREES),
                        "--frames", str(FRAMES), "--size", SIZE, "--out", str(d), "-q"], check=True)


def count(data: Path) -> list[Path]:
    runs = []
    for d in datasets(data):
        run = data / "runs" / d.name
        subprocess.run([PY, "-m", "fruitapp.cli", "count", str(d), "--out", str(run), "-q"], check=True)
        runs.append(run)
    return runs


def sections(data: Path) -> list[tuple[str, str, list[str], bool]]:
    """(name, title, command, available)"""
    day = [str(d) for d in datasets(data) if d.name.startswith("day")]
    night = [str(d) for d in datasets(data) if d.name.startswith("night")]
    runs = data / "runs"
    model = str(ROOT / "fruitapp" / "segment" / "weights" / "apple_fcn8s.pt")
    accurate = str(ROOT / "fruitapp" / "segment" / "weights" / "apple_lite0.pt")
    shared = SHARED.is_dir()
    return [
        ("segment", "Segmentation: the shipped apple model on held-out trees (frame mosaics)",
         [PY, "bench/bench_segment.py", model], shared),
        ("segment-split-off", "Segmentation: touching-fruit splitting off, 960 px",
         [PY, "bench/bench_segment.py", model, "--split-touching-off", "--max-side", "960"], shared),
        ("detect-scale", "Segmentation: fruitapp detect's automatic scale on test tiles, as they are and enlarged 2x",
         [PY, "bench/bench_detect_scale.py", "--enlarge"], shared),
        ("misses", "Segmentation: where the misses come from (held-out trees at frame scale)",
         [PY, "bench/bench_misses.py", model], shared),
        ("models", "Segmentation: the fast (from scratch) and accurate (pretrained encoder) models side by side",
         [PY, "bench/bench_models.py", model, accurate], shared),
        ("misses-accurate", "Segmentation: where the accurate model's misses come from",
         [PY, "bench/bench_misses.py", accurate], shared),
        ("finetune-accurate", "Fine-tuning the accurate model on pears (10 and 30 tiles)",
         [PY, "bench/bench_finetune.py", "--base", accurate], shared),
        ("widths", "Segmentation: network width, stem and precision vs speed", [PY, "bench/bench_widths.py"], True),
        ("finetune", "Fine-tuning on pears (10 and 30 tiles)", [PY, "bench/bench_finetune.py"], shared),
        ("synth", "Renderer speed", [PY, "bench/bench_synth.py"], True),
        ("synth-detection", "The shipped segmenter on rendered frames (day)",
         [PY, "bench/bench_synth_detection.py", day[0]], True),
        ("trackers", "Tracking: the paper's tracker against SORT, ByteTrack, OC-SORT, BoT-SORT (uncorrected counts)",
         [PY, "bench/bench_trackers.py", *day, *night, "--run-root", str(runs)], True),
        ("tracking-speed", "Tracking speed with 50 fruit per frame", [PY, "bench/bench_tracking_speed.py"], True),
        ("correction-day", "Count correction on rendered day orchards", [PY, "bench/bench_correction.py",
                                                                        *[str(runs / Path(d).name) for d in day]], True),
        ("correction-night", "Count correction on rendered night orchards", [PY, "bench/bench_correction.py",
                                                                            *[str(runs / Path(d).name) for d in night]], True),
        ("duplicates-day", "The duplicate rule's distance on day trees", [PY, "bench/bench_duplicates.py",
                                                                        *[str(runs / Path(d).name) for d in day]], True),
        ("sfm", "SfM: fruit-focused vs whole images vs COLMAP masks (60 frames, 1280x960)", [PY, "bench/bench_sfm.py"], True),
        ("sfm-stages", "SfM: time by stage with COLMAP options (60 frames, 1280x960)", [PY, "bench/bench_sfm_stages.py"], True),
        ("recount", "Re-count latency", [PY, "bench/bench_recount.py", *[str(runs / Path(d).name) for d in day + night]],
         True),
        ("batch", "Dask: trees per minute with 1 and 2 workers", [PY, "bench/bench_batch.py"], True),
        ("memory", "Peak memory against sequence length (200 to 2,000 frames)", [PY, "bench/bench_memory.py"], True),
        ("split", "Whole-row videos cut into trees, against the rendered boundaries",
         [PY, "bench/bench_split.py", str(ROOT / "data_samples" / "demo" / "day"), str(ROOT / "data_samples" / "demo" / "night")],
         True),
        ("dashboard", "Dashboard: kernel-side latency of a threshold change (bundled day demo)",
         [PY, "bench/bench_dashboard.py", str(ROOT / "data_samples" / "demo" / "day"), str(data / "dashboard_runs")], True),
        ("dashboard-browser", "Dashboard: latency in the browser, key press on a slider to the new numbers on the page",
         [PY, "bench/bench_dashboard_browser.py", str(ROOT / "data_samples" / "demo"), str(data / "dashboard_runs")], True),
        ("fit", "Fit to ground truth: held-out L1 of the fitted counting rules against the defaults",
         [PY, "bench/bench_fit.py", *[str(runs / Path(d).name) for d in day + night]], True),
        ("harvest", "Fruit size in mm and yield in kg against the rendered fruit radii, per scale source",
         [PY, "bench/bench_harvest.py", *[str(runs / Path(d).name) for d in day + night]], True),
        ("label-value", "Labelling in the dashboard: count error and F1 on pears before and after 3, 5, 10 labelled frames",
         [PY, "bench/bench_label_value.py", "--out", str(data / "label_value")], True),
        ("label-time", "Labelling in the dashboard: the page's fine-tune on 10 labelled 1280x960 frames, timed",
         [PY, "bench/bench_label_value.py", "--time-only", "--out", str(data / "label_value")], True),
        ("labelling-time", "Labelling in the dashboard: the work of one frame of about 30 fruit (held-out renders)",
         [PY, "bench/bench_labelling_time.py", "--data", day[0], night[0]], True),
        ("setup", "Setup: the README's two commands on a fresh clone", [PY, "bench/bench_setup.py"], True),
        ("scale", "Inference scale: the automatic choice against a fixed scale, every rendered preset and seed",
         [PY, "bench/bench_scale.py", *day, *night, "--runs", str(data / "scale_runs")], True),
        ("robustness", "Robustness: the bad-input and intrusion tests by class of fault",
         [PY, "bench/bench_robustness.py"], True),
        ("rows", "Whole rows: split-and-count against the row count, each tree's own fruit (5 trees, 60 frames a tree)",
         [PY, "bench/bench_rows.py", "--frames", "60", "--seeds", "43", "44", "--work", str(data / "rows")], True),
        ("rows-sfm", "Whole rows: SfM time against the pass's length, up to 1,000 frames",
         [PY, "bench/bench_rows.py", "--long", "1000", "--work", str(data / "rows")], True),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "fruitapp-bench")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these sections (names as listed)")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "BENCHMARKS.md")
    args = parser.parse_args()
    os.chdir(ROOT)
    wanted = sections(args.data)
    if args.only:
        wanted = [s for s in wanted if s[0] in args.only]
    needs_runs = {"trackers", "correction-day", "correction-night", "recount", "synth-detection", "duplicates-day", "fit", "harvest",
                  "labelling-time"}
    if any(s[0] in needs_runs for s in wanted):
        render(args.data)
        count(args.data)
    if any(s[0] in ("dashboard", "dashboard-browser") for s in wanted):
        from fruitapp.run.session import run_dir_for

        demo = ROOT / "data_samples" / "demo" / "day"
        subprocess.run([PY, "-m", "fruitapp.cli", "count", str(demo), "-q", "--out",
                        str(run_dir_for(demo, args.data / "dashboard_runs"))], check=True)
    machine = f"{platform.node()}: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, no GPU"
    parts = ["# Benchmarks", "",
             f"Written by `make bench` (`python bench/run_all.py`) on {time.strftime('%Y-%m-%d %H:%M %Z')}, "
             f"machine {machine}. Rendered datasets: both presets, seeds {', '.join(map(str, SEEDS))}, {TREES} trees x "
             f"{FRAMES} frames at {SIZE} each. Every number below is this run's output.", ""]
    for name, title, command, available in wanted:
        shown = " ".join(Path(c).name if c == PY else c for c in command)
        parts += [f"## {title}", "", f"`{shown}`", ""]
        if not available:
            parts += ["Skipped: its input (../shared/data) is not on this machine.", ""]
            continue
        start = time.perf_counter()
        done = subprocess.run(command, capture_output=True, text=True)
        seconds = time.perf_counter() - start
        output = done.stdout.strip() or "(no output)"
        if done.returncode:
            output += f"\n\nFAILED with exit code {done.returncode}:\n```\n{done.stderr.strip()[-2000:]}\n```"
        parts += [output, "", f"({seconds:.0f} s)", ""]
        print(f"{name}: {seconds:.0f} s, exit {done.returncode}", flush=True)
    args.out.write_text("\n".join(parts) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
