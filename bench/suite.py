"""The suite's entry point (``python -m bench``): the registry of scripts, the runner that records a
benchmark's result file, the page docs/BENCHMARKS.md assembled from them, and ``all``'s plan.

    python -m bench list                       every script, with what it does
    python -m bench NAME [ARGS ...]            run one (NAME: its file name without "bench_"), record its result
    python -m bench --as KEY NAME [ARGS ...]   ... recorded as docs/benchmarks/KEY.md (a second setting of NAME)
    python -m bench --no-record NAME [ARGS]    run it without writing a result file
    python -m bench all [--data DIR] [--only KEY ...]   render the orchards, run the plan, then `docs` (hours)
    python -m bench docs                       write docs/BENCHMARKS.md from docs/benchmarks/*.md
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import importlib
import io
import shlex
import subprocess
import sys
import time
from pathlib import Path

from bench.common import (
    ACCURATE_CENTRES_MODEL,
    ACCURATE_MODEL,
    APPLES,
    APPLES_CENTRES_MODEL,
    APPLES_MODEL,
    CENTRES_MODEL,
    DEMO,
    FAST_MODEL,
    PEARS,
    REPO,
    RESULTS,
    SHARED,
    machine,
    orchard_datasets,
    orchard_runs,
    render_and_count,
    result_text,
    stopwatch,
    today,
    write_result,
)
from bench.orchards import DEFAULT_DATA

BENCH = Path(__file__).resolve().parent
CHOICE_TRIES = ["--try", "size_min=0.5 duplicate_reprojection=0.25", "--try", "size_min=0.5", "--try",
                "duplicate_reprojection=0.25", "--try", "size_min=0.35", "--try", "duplicate_reprojection=0.45",
                "--try", "together_extent=1.25", "--try", "together_extent=1.6"]
"""The counting rules' alternatives ``fruit_errors --try`` compares on the validation seeds: the paper's
smallest size with the duplicate rule of before, and a step either side of each default."""
SUITE_MODULES = {"__init__", "__main__", "common", "suite"}
COMMANDS = {"list": "every script, with what it does", "all": "render the orchards, run every benchmark, then docs (hours)",
            "docs": "write docs/BENCHMARKS.md from the result files in docs/benchmarks/"}

AIDED_RULE_TRIES = ["|", "| together_extent=1.2", "| together_extent=1.6", "| refind_gap=0", "| refind_gap=10",
                    "| duplicate_reprojection=0.25", "| duplicate_reprojection=0.5", "| duplicate_distance=0.5",
                    "| duplicate_distance=1.5", "| track_age_fraction=0.07", "| track_age_fraction=0.15",
                    "| size_min=0.3", "| size_min=0.5", "| depth_factor=1.3", "| depth_factor=1.7"]
"""The counting rules tried again with the landmark-aided pass, on sparse and dense validation trees."""

GROUPS: list[tuple[str, list[tuple[str, str]]]] = [
    ("The count, fruit by fruit", [
        ("fruit_errors", "Each fruit counted once: the per-fruit error breakdown of held-out trees"),
        ("fruit_errors_row", "Each fruit counted once, in rows"),
        ("fruit_errors_dense", "Each fruit counted once, on dense trees (190-280 fruit in view, in clusters, 1280x960)"),
        ("aided", "How the landmark-aided pass's settings were chosen: validation trees, sparse and dense"),
        ("aided_heldout", "What the landmark-aided pass and its 3D joins gain on held-out trees, sparse and dense"),
        ("aided_rules", "The counting rules tried again with the pass, on validation trees sparse and dense"),
    ]),
    ("Segmentation and detection", [
        ("detectors", "The shipped detectors side by side: accuracy, adapting, speed and the count"),
        ("segment", "The shipped model on 1280x960 frames of held-out trees"),
        ("models", "The shipped models side by side, on red and green apples"),
        ("models_distilled", "A fast student distilled from the accurate model (not shipped), beside its base: made "
                             "by `python -m bench train_apple_model --base fruitapp/segment/weights/apples_fcn8s.pt "
                             "--teacher accurate --epochs 30 --learning-rate 1e-3 --half --out /tmp/student/student.pt` "
                             "(10 min)"),
        ("fruit_by", "Blobs against centres: each model's fruit read three ways from one network pass"),
        ("fruit_by_accurate", "Blobs against centres: the pretrained-encoder models"),
        ("misses", "Where the fast model's misses come from"),
        ("misses_accurate", "Where the accurate model's misses come from"),
        ("detect_scale", "`fruitapp detect` on photos of any resolution"),
        ("scale", "The automatic inference scale on rendered orchards"),
        ("scale_decoys", "The automatic scale against misleading starts"),
        ("scale_outliers", "A probe frame's fruit size against the median frame's"),
        ("synth", "Renderer speed"),
        ("synth_detection", "The shipped segmenter on rendered frames"),
    ]),
    ("Tracking", [
        ("trackers", "The paper's tracker against SORT, ByteTrack, OC-SORT and BoT-SORT"),
        ("tracking_speed", "Tracking speed"),
    ]),
    ("Structure from motion", [
        ("sfm", "Fruit-focused images against whole images"),
        ("sfm_stages", "SfM time by stage and COLMAP option"),
        ("keyframe_poses", "The poses of the frames between keyframes"),
        ("keyframe_poses_night", "The poses of the frames between keyframes, night"),
        ("triangulation", "Triangulating blob centres: pycolmap against a hand-written DLT"),
    ]),
    ("Correction and counting", [
        ("fruit_errors_choice", "How the counting rules were chosen: validation orchards"),
        ("fruit_errors_row_choice", "How the counting rules were chosen: validation rows"),
        ("fruit_errors_apples", "Which model counts: the validation orchards with the red-and-green model"),
        ("fruit_errors_accurate", "Which model counts: the validation orchards with the accurate model"),
        ("fruit_errors_centres", "Which model counts: the validation orchards with the centres model (fruit as points)"),
        ("fruit_errors_fast_s11", "Which model counts: the same validation orchards (seed 11) with the default model"),
        ("fruit_errors_separate", "Joins decided in 3D: groups placed apart never one fruit (separate_distance), "
                                  "validation orchards"),
        ("fruit_errors_hard", "Each fruit counted once, on denser foliage and a faster walk"),
        ("fruit_errors_paper", "The per-fruit error breakdown of the paper's count of tracks"),
        ("fruit_errors_tracks", "The per-fruit error breakdown with tracks counted, not fruit"),
        ("fruit_errors_row_tracks", "The per-fruit error breakdown of rows with tracks counted, not fruit"),
        ("correction", "Count correction on rendered orchards"),
        ("correction_night", "Count correction on rendered night orchards"),
        ("duplicates", "The duplicate rules on pairs of tracks"),
        ("duplicates_night", "The duplicate rules on pairs of tracks, night"),
        ("recount", "Re-count latency"),
        ("landmarks", "What placing the fruit in 3D costs"),
        ("fit", "Counting rules fitted to ground truth"),
        ("split", "Whole-row videos cut into trees"),
    ]),
    ("Whole rows", [
        ("rows", "Each fruit counted once, for its own tree"),
        ("rows_sfm", "SfM time against the pass's length"),
        ("rows_realtime", "Rows counted with the real-time preset"),
        ("rows_sfm_realtime", "SfM time against the pass's length, real-time preset"),
    ]),
    ("Real time and speed", [
        ("realtime", "Blocks of 10 trees: the real-time preset against every-frame SfM"),
        ("realtime_spread", "How far single trees scatter, and what that means for a block"),
        ("frame_costs", "Per-frame costs behind the real-time preset"),
        ("overlap", "One tree's SfM overlapped with the next tree's segmentation"),
        ("int8", "The network in int8 against float32 on real photos"),
        ("int8_layers", "int8 layers kept in float32, and what a tree's segmentation costs"),
        ("widths", "Network speed by width, stem and arithmetic"),
        ("batch", "Whole orchards on Dask"),
        ("memory", "Peak memory against sequence length"),
    ]),
    ("Dashboard", [
        ("dashboard", "Kernel-side latency of a threshold change"),
        ("dashboard_browser", "Latency in the browser, and page loads"),
        ("dashboard_browser_loaded", "Latency in the browser on a loaded machine (two more processes busy)"),
    ]),
    ("Robustness and setup", [
        ("robustness", "Bad inputs and intrusions, by class of fault"),
        ("setup", "The README's two commands on a fresh clone"),
    ]),
    ("Harvest and yield", [
        ("harvest", "Fruit size in millimetres and yield in kilograms"),
    ]),
    ("Labelling and fine-tuning", [
        ("labelling_time", "The work of labelling one frame"),
        ("label_value", "What a few labelled frames are worth"),
        ("label_value_time", "The Label tab's fine-tune, timed"),
        ("finetune", "Fine-tuning the fast model to pears"),
        ("finetune_green", "Fine-tuning the fast model to green apples"),
        ("finetune_apples", "Fine-tuning the red-and-green model to pears"),
        ("finetune_centres", "Fine-tuning the centres model (fruit as points) to pears"),
        ("finetune_accurate", "Fine-tuning the accurate model to pears"),
        ("finetune_green_accurate", "Fine-tuning the accurate model to green apples"),
    ]),
]
TITLES = {key: title for _, entries in GROUPS for key, title in entries}

INTRO = """# Benchmarks

Results of the scripts in `bench/`, by capability. Each section says what it measures, shows the
table, the command that re-runs it (from the repository root) and the machine and date it ran on.
Every machine so far had 2 CPU cores and no GPU, and their speed drifts by 10-30% from one hour to
the next: compare speeds within one table only.

- `python -m bench list` lists the scripts; `python -m bench NAME --help` shows a script's options.
- `python -m bench NAME ...` runs one and writes its section to `docs/benchmarks/NAME.md`
  (`--as KEY` for a second setting of one script); `python -m bench docs` assembles this page from
  those files, in a fixed order. Edit the result files, not this page.
- `make bench` (`python -m bench all`) renders the benchmark orchards, runs every benchmark and
  writes this page (hours). The segmentation and fine-tuning benchmarks read the real labelled
  photos in `../shared/data`; without them they are skipped.
- The run-based benchmarks read rendered orchards counted with the defaults:
  `python -m bench orchards [--data DIR] [--seeds ...] [--trees N]` renders `DIR/<preset>_s<seed>`
  (DIR: `/tmp/fruitapp-bench`) and counts them into `DIR/runs/<preset>_s<seed>`; each section names
  its own."""


# ---------------------------------------------------------------------------------------------------
# The registry


def modules() -> dict[str, str]:
    """NAME -> module name, for every script in bench/ (benchmarks first, then tools)."""
    stems = sorted(p.stem for p in BENCH.glob("*.py") if p.stem not in SUITE_MODULES)
    found = {s.removeprefix("bench_"): s for s in stems if s.startswith("bench_")}
    found.update({s: s for s in stems if not s.startswith("bench_")})
    return found


def is_benchmark(name: str) -> bool:
    """Benchmarks record a result file; tools (training, textures, contact sheets, profiles) do not."""
    return modules()[name].startswith("bench_")


def docstring(name: str) -> str:
    """A script's module docstring, read without importing it (torch and COLMAP stay unloaded)."""
    tree = ast.parse((BENCH / f"{modules()[name]}.py").read_text(encoding="utf-8"))
    return ast.get_docstring(tree) or ""


def summary(name: str) -> str:
    return docstring(name).splitlines()[0] if docstring(name) else ""


def about(name: str) -> str:
    """What a benchmark measures: its docstring's first paragraph."""
    return " ".join(docstring(name).split("\n\n")[0].split())


def print_list() -> None:
    names = modules()
    width = max(map(len, [*names, *COMMANDS]))
    print("benchmarks (python -m bench NAME [ARGS]; NAME --help for its options):")
    for name in (n for n in names if is_benchmark(n)):
        print(f"  {name:<{width}}  {summary(name)}")
    print("tools:")
    for name in (n for n in names if not is_benchmark(n)):
        print(f"  {name:<{width}}  {summary(name)}")
    print("suite:")
    for command, text in COMMANDS.items():
        print(f"  {command:<{width}}  {text}")


# ---------------------------------------------------------------------------------------------------
# Running one script


class _Tee(io.TextIOBase):
    """stdout as it is, and a copy of it: the result file's tables."""

    def __init__(self, stream) -> None:
        self.stream, self.parts = stream, []

    def write(self, text: str) -> int:
        self.stream.write(text)
        self.parts.append(text)
        return len(text)

    def flush(self) -> None:
        self.stream.flush()


def run(name: str, args: list[str], key: str | None = None, record: bool = True) -> Path | None:
    """Run script ``name`` with ``args`` in this process. A benchmark that finishes writes its
    result file (``KEY.md``, default ``NAME.md``) from what it printed; --help or an error writes none."""
    module = importlib.import_module(f"bench.{modules()[name]}")
    key = key or name
    shown = ["--as", key] if key != name else []
    sys.argv = [f"python -m bench {name}", *args]
    tee = _Tee(sys.stdout)
    with stopwatch() as watch, contextlib.redirect_stdout(tee):
        module.main()
    if not (record and is_benchmark(name)):
        return None
    command = "python -m bench " + shlex.join([*shown, name, *args])
    text = result_text(TITLES.get(key, summary(name)), about(name), "".join(tee.parts), command,
                       f"{machine()}; {today()} ({watch.seconds:.0f} s)")
    path = write_result(key, text)
    print(f"wrote {_rel(path)}", file=sys.stderr)
    return path


# ---------------------------------------------------------------------------------------------------
# The page


def assemble(folder: Path = RESULTS) -> str:
    """docs/BENCHMARKS.md: the introduction, then the result files by capability in GROUPS' order
    (files under no group last, by name)."""
    parts = [INTRO]
    for group, entries in GROUPS:
        sections = [(folder / f"{key}.md").read_text(encoding="utf-8").strip() for key, _ in entries
                    if (folder / f"{key}.md").is_file()]
        if sections:
            parts += [f"## {group}", *sections]
    others = sorted(p for p in folder.glob("*.md") if p.stem not in TITLES)
    if others:
        parts += ["## Other results", *(p.read_text(encoding="utf-8").strip() for p in others)]
    return "\n\n".join(parts) + "\n"


def write_docs(out: Path = REPO / "docs" / "BENCHMARKS.md") -> None:
    out.write_text(assemble(), encoding="utf-8")
    print(f"wrote {out.relative_to(REPO)}")


# ---------------------------------------------------------------------------------------------------
# make bench


def _rel(path: Path) -> str:
    """A path as the commands print it: inside the checkout relative to it, else as it is."""
    path = Path(path)
    for base, prefix in ((REPO, ""), (REPO.parent, "../")):
        with contextlib.suppress(ValueError):
            return prefix + str(path.relative_to(base))
    return str(path)


def plan(data: Path) -> list[tuple[str, str, list[str], str]]:
    """(result key, script, arguments, what it needs: "" | "shared" | "orchards" | "dashboard") in order."""
    day, night = ([str(d) for d in orchard_datasets(data, (p,))] for p in ("day", "night"))
    day_runs, night_runs = ([str(r) for r in orchard_runs(data, (p,))] for p in ("day", "night"))

    def validation_runs(preset: str) -> list[str]:  # counted by fruit_errors_choice, earlier in the plan
        from bench.bench_fruit_errors import WORK

        return [str(WORK / "runs" / f"{preset}_trees_800x600_40_4_s{seed}") for seed in (11, 12)]
    blocks = data / "blocks"
    block = {(p, s): blocks / f"{p}_1280x960_60_{s}" for p in ("day", "night") for s in (52, 7, 3)}
    runs = {(p, s, setting): str(blocks / f"run_{block[p, s].name}_{setting}") for p, s in block
            for setting in ("every", "realtime")}
    fast, accurate, demo = _rel(FAST_MODEL), _rel(ACCURATE_MODEL), _rel(DEMO)
    rows, labels = str(data / "rows"), str(data / "label_value")
    int8_trees = [str(block[p, s] / t) for p, s, t in (("day", 52, "tree_09"), ("day", 52, "tree_03"), ("night", 52, "tree_04"),
                                                      ("night", 52, "tree_06"), ("day", 7, "tree_01"), ("night", 7, "tree_03"))]
    return [
        ("segment", "segment", [fast, "--max-side", "1280"], "shared"),
        ("models", "models", [fast, accurate, _rel(APPLES_MODEL)], "shared"),
        ("fruit_by", "fruit_by", [fast, _rel(CENTRES_MODEL), _rel(APPLES_MODEL), _rel(APPLES_CENTRES_MODEL)], "shared"),
        ("fruit_by_accurate", "fruit_by", [accurate, _rel(ACCURATE_CENTRES_MODEL), "--no-speed"], "shared"),
        ("misses", "misses", [fast], "shared"),
        ("misses_accurate", "misses", [accurate], "shared"),
        ("detect_scale", "detect_scale", ["--enlarge"], "shared"),
        ("scale", "scale", [*day, *night, "--runs", str(data / "scale_runs")], "orchards"),
        ("scale_decoys", "scale_decoys", [], ""),
        ("scale_outliers", "scale_outliers", [f"{demo}/day", f"{demo}/night", _rel(APPLES / "images"),
                                              _rel(PEARS / "images")], "shared"),
        ("synth", "synth", [], ""),
        ("synth_detection", "synth_detection", [f"{demo}/day", f"{demo}/night"], ""),
        ("trackers", "trackers", [*day, *night, "--run-root", str(data / "tracker_runs")], "orchards"),
        ("tracking_speed", "tracking_speed", [], ""),
        ("sfm", "sfm", [], ""),
        ("sfm_stages", "sfm_stages", [], ""),
        ("triangulation", "triangulation", [], ""),
        ("fruit_errors_choice", "fruit_errors", ["--seeds", "11", "12", *CHOICE_TRIES], ""),
        ("fruit_errors_row_choice", "fruit_errors", ["--seeds", "11", "--kind", "row", *CHOICE_TRIES], ""),
        ("fruit_errors_apples", "fruit_errors", ["--seeds", "11", "12", "--model", _rel(APPLES_MODEL)], ""),
        ("fruit_errors_accurate", "fruit_errors", ["--seeds", "11", "12", "--model", accurate], ""),
        ("fruit_errors_centres", "fruit_errors", ["--seeds", "11", "--model", _rel(CENTRES_MODEL)], ""),
        ("fruit_errors_fast_s11", "fruit_errors", ["--seeds", "11"], ""),
        ("fruit_errors_separate", "fruit_errors", ["--seeds", "11", "--try", "separate_distance=1", "--try",
                                                   "separate_distance=2", "--try", "separate_distance=3"], ""),
        ("fruit_errors", "fruit_errors", ["--seeds", "21"], ""),
        ("fruit_errors_hard", "fruit_errors", ["--seeds", "21", "--kind", "hard"], ""),
        ("fruit_errors_dense", "fruit_errors", ["--seeds", "21", "--kind", "dense", "--trees", "3"], ""),
        ("aided", "aided", [], ""),
        ("aided_rules", "aided", [a for t in AIDED_RULE_TRIES for a in ("--try", t)], ""),
        ("aided_heldout", "aided", ["--seeds", "21", "--try", "2D |", "--try", "outside=0 |", "--try", "|"], ""),
        ("fruit_errors_row", "fruit_errors", ["--seeds", "21", "--kind", "row"], ""),
        ("fruit_errors_paper", "fruit_errors", ["--seeds", "21", "--rules", "paper"], ""),
        ("fruit_errors_tracks", "fruit_errors", ["--seeds", "21", "--set", "merge_tracks=False"], ""),
        ("fruit_errors_row_tracks", "fruit_errors", ["--seeds", "21", "--kind", "row", "--set", "merge_tracks=False"], ""),
        ("correction", "correction", day_runs, "orchards"),
        ("correction_night", "correction", night_runs, "orchards"),
        ("duplicates", "duplicates", validation_runs("day"), ""),
        ("duplicates_night", "duplicates", validation_runs("night"), ""),
        ("landmarks", "landmarks", validation_runs("day") + validation_runs("night"), ""),
        ("recount", "recount", day_runs + night_runs, "orchards"),
        ("fit", "fit", day_runs + night_runs, "orchards"),
        ("split", "split", [f"{demo}/day", f"{demo}/night"], ""),
        ("rows", "rows", ["--frames", "60", "--seeds", "41", "43", "44", "--work", rows], ""),
        ("rows_sfm", "rows", ["--long", "1000", "--work", rows], ""),
        ("rows_realtime", "rows", ["--seeds", "41", "--preset", "realtime", "--work", rows], ""),
        ("rows_sfm_realtime", "rows", ["--long", "1000", "--preset", "realtime", "--work", rows], ""),
        ("realtime", "realtime", ["--presets", "day", "night", "--frames", "60", "--trees", "10", "--seeds", "52", "7", "3",
                                  "--settings", "every", "realtime", "--work", str(blocks)], ""),
        ("realtime_spread", "realtime_spread", ["--work", str(blocks)], ""),
        ("keyframe_poses", "keyframe_poses", [str(block["day", 52]), runs["day", 52, "realtime"], runs["day", 52, "every"]], ""),
        ("keyframe_poses_night", "keyframe_poses", [str(block["night", 52]), runs["night", 52, "realtime"],
                                                    runs["night", 52, "every"]], ""),
        ("int8_layers", "int8_layers", [*int8_trees, "--row-steps", "1", "4"], ""),
        ("frame_costs", "frame_costs", ["--work", str(data / "frame_costs")], ""),
        ("overlap", "overlap", ["--frames", "60", "--parallax", "0.05", "--work", str(data / "overlap")], ""),
        ("int8", "int8", [], "shared"),
        ("widths", "widths", ["--widths", "0.125", "0.25", "--max-side", "1280", "960"], ""),
        ("batch", "batch", [], ""),
        ("memory", "memory", [], ""),
        ("dashboard", "dashboard", [f"{demo}/day", str(data / "dashboard_runs")], "dashboard"),
        ("dashboard_browser", "dashboard_browser", [demo, str(data / "dashboard_runs"), "--reloads", "2"], "dashboard"),
        ("dashboard_browser_loaded", "dashboard_browser", [demo, str(data / "dashboard_runs"), "--reloads", "2",
                                                            "--load", "2"], "dashboard"),
        ("robustness", "robustness", [], ""),
        ("setup", "setup", ["--once"], ""),
        ("harvest", "harvest", day_runs + night_runs, "orchards"),
        ("labelling_time", "labelling_time", ["--data", day[0], night[0]], "orchards"),
        ("label_value", "label_value", ["--out", labels], ""),
        ("label_value_time", "label_value", ["--time-only", "--out", labels], ""),
        ("finetune", "finetune", ["--compare-refit"], "shared"),
        ("finetune_green", "finetune", ["--fruit", "green"], "shared"),
        ("finetune_apples", "finetune", ["--base", _rel(APPLES_MODEL)], "shared"),
        ("finetune_centres", "finetune", ["--base", _rel(CENTRES_MODEL)], "shared"),
        ("finetune_accurate", "finetune", ["--base", accurate], "shared"),
        ("finetune_green_accurate", "finetune", ["--fruit", "green", "--base", accurate], "shared"),
        ("detectors", "detectors", [], ""),  # last: it reads the results recorded above
    ]


def run_all(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench all", description=COMMANDS["all"])
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA, help="rendered data and runs")
    parser.add_argument("--only", nargs="+", metavar="KEY", help="run only these results (keys as in the plan)")
    args = parser.parse_args(argv)
    steps = [s for s in plan(args.data) if not args.only or s[0] in args.only]
    needs = {s[3] for s in steps}
    if "orchards" in needs:
        render_and_count(args.data, ("day", "night"), (1, 2, 3), 6, 50, "960x720")
    if "dashboard" in needs:
        from fruitapp.run.session import run_dir_for

        subprocess.run([sys.executable, "-m", "fruitapp.cli", "count", str(DEMO / "day"), "-q", "--out",
                        str(run_dir_for(DEMO / "day", args.data / "dashboard_runs"))], check=True, cwd=REPO)
    failed = []
    for key, name, script_args, need in steps:
        if need == "shared" and not SHARED.is_dir():
            print(f"{key}: skipped, {SHARED} is not on this machine (its result file stays as it was)", flush=True)
            continue
        started = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "bench", "--as", key, name, *script_args], cwd=REPO)
        print(f"{key}: {time.perf_counter() - started:.0f} s, exit {done.returncode}", flush=True)
        if done.returncode:
            failed.append(key)
    write_docs()
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


# ---------------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    key, record = None, True
    while argv and argv[0] in ("--as", "--no-record"):
        if argv.pop(0) == "--no-record":
            record = False
        elif argv:
            key = argv.pop(0)
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip() + "\n")
        print_list()
        return 0
    command, rest = argv[0], argv[1:]
    if command == "list":
        print_list()
        return 0
    if command == "docs":
        write_docs()
        return 0
    if command == "all":
        return run_all(rest)
    if command not in modules():
        print(f"no benchmark or tool named {command!r}; `python -m bench list` lists them", file=sys.stderr)
        return 2
    run(command, rest, key, record)
    return 0
