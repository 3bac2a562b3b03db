"""Whole rows counted once per tree, against each tree's own fruit: (a) split-and-count (the row's
frames cut into trees by trees.csv, each piece counted alone) and (b) the row count (one pass, one 3D
map, every fruit to the tree whose section holds it); and the row's SfM time.

    python -m bench rows [--presets day night] [--seeds 41 42] [--trees 5] [--frames 30] [--size 1280x960]
    python -m bench rows --long 1000      # SfM time against frames on one long day row, up to 1,000 frames
    python -m bench rows --preset realtime  # either, counted with a preset's settings
    python -m bench rows --preset realtime --precision float32  # ... and the network's arithmetic

The rendered rows (``fruitapp synth --row``) and their runs are kept under ``--work`` (default
/tmp/fruitapp-bench-rows): a second call with ``--recount`` re-counts them from their cached stages in
seconds (the time columns are then the first count's stage seconds).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import statistics
import time
from pathlib import Path

from bench.common import place_frame, stage_seconds
from bench.common import size as parse_size
from fruitapp.core.config import PipelineConfig
from fruitapp.core.config import preset as config_preset
from fruitapp.inputs.datasets import open_dataset, read_ground_truth
from fruitapp.run.pipeline import count_dataset
from fruitapp.run.runfolder import RunFolder
from fruitapp.run.session import LoadedRun
from fruitapp.synth import preset, render_row_dataset
from fruitapp.synth.dataset import PER_SEQUENCE_TRUTH_FILE, ROW_NAME


def split_dataset(row_data: Path, out: Path) -> Path:
    """The row's frames cut into one sequence per tree by its trees.csv (links, not copies)."""
    if (out / "ground_truth.csv").exists():
        return out
    shutil.rmtree(out, ignore_errors=True)
    row = open_dataset(row_data).sequences[0]
    files = sorted((row.frames_path).iterdir())
    for span in row.spans:
        frames = out / span.tree / "frames"
        frames.mkdir(parents=True)
        for f in files[span.start_frame:span.end_frame + 1]:
            place_frame(f, frames / f.name)
        shutil.copy(row.path / "camera.json", out / span.tree / "camera.json")
    shutil.copy(row_data / "ground_truth.csv", out / "ground_truth.csv")
    return out


def errors(counts: dict[str, int], truth: dict[str, int]) -> list[float]:
    return [100 * (counts[t] - truth[t]) / truth[t] for t in truth if t in counts and truth[t]]


def corrected(run: Path) -> dict[str, int]:
    """A finished run re-counted from its cache with this code's counting and row split (no stage re-runs)."""
    return {tree: view.result.corrected for tree, view in LoadedRun(run).count().items()}


def one_row(work: Path, name: str, seed: int, trees: int, frames: int, size: tuple[int, int], recount: bool,
            config: PipelineConfig = PipelineConfig(), tag: str = "") -> dict:
    data = work / f"{name}_{seed}"
    truth = render_row_dataset(data, preset(name, width=size[0], height=size[1]), trees=trees, frames=frames, seed=seed)
    started = time.perf_counter()
    run, split_run = work / f"run{tag}_{name}_{seed}", work / f"run{tag}_split_{name}_{seed}"
    if recount and (run / "counts.csv").exists() and (split_run / "counts.csv").exists():
        row, cut = corrected(run), corrected(split_run)
        row_seconds = sum(stage_seconds(run).values())
    else:
        row = {r.tree: r.corrected for r in count_dataset(data, run, config)}
        row_seconds = time.perf_counter() - started
        split = split_dataset(data, work / f"split_{name}_{seed}")
        cut = {r.tree: r.corrected for r in count_dataset(split, split_run, config)}
    per_sequence = read_ground_truth(data / PER_SEQUENCE_TRUTH_FILE)
    frames_total = truth.spans[-1][2] + 1
    return {"preset": name, "seed": seed, "frames": frames_total, "own": truth.own, "per_sequence": per_sequence,
            "row": row, "split": cut, "row_seconds": row_seconds,
            "row_stages": stage_seconds(run)}


def report(results: list[dict]) -> None:
    print("| orchard | frames | method | per-tree error mean % | std % | mean abs % | row total error % |")
    print("| --- | ---: | --- | ---: | ---: | ---: | ---: |")
    pooled: dict[tuple[str, str], list[float]] = {}
    totals: dict[tuple[str, str], list[float]] = {}
    for r in results:
        own_total = sum(r["own"].values())
        for method, counts in (("split and count", r["split"]), ("row count", r["row"])):
            e = errors(counts, r["own"])
            total = 100 * (sum(counts.values()) - own_total) / own_total
            pooled.setdefault((r["preset"], method), []).extend(e)
            totals.setdefault((r["preset"], method), []).append(total)
            print(f"| {r['preset']} seed {r['seed']}, {len(r['own'])} trees | {r['frames']} | {method} | "
                  f"{statistics.mean(e):+.1f} | {statistics.pstdev(e):.1f} | {statistics.mean(map(abs, e)):.1f} | "
                  f"{total:+.1f} |")
        seq = errors(r["split"], r["per_sequence"])
        print(f"| {r['preset']} seed {r['seed']} | | split and count against each piece's own truth | "
              f"{statistics.mean(seq):+.1f} | {statistics.pstdev(seq):.1f} | {statistics.mean(map(abs, seq)):.1f} | |")
    print("\nPooled over the seeds:\n")
    print("| preset | method | trees | per-tree error mean % | std % | row totals: mean % (worst) |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for (name, method), e in pooled.items():
        t = totals[(name, method)]
        print(f"| {name} | {method} | {len(e)} | {statistics.mean(e):+.1f} | {statistics.pstdev(e):.1f} | "
              f"{statistics.mean(t):+.1f} ({max(t, key=abs):+.1f}) |")
    print("\nRow count time (seconds, stages summed over the row):\n")
    print("| orchard | frames | total s | detections | tracks | sfm | landmarks | SfM s per 100 frames |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in results:
        s = r["row_stages"]
        print(f"| {r['preset']} seed {r['seed']} | {r['frames']} | {r['row_seconds']:.0f} | {s.get('detections', 0):.0f} | "
              f"{s.get('tracks', 0):.0f} | {s.get('sfm', 0):.0f} | {s.get('landmarks', 0):.0f} | "
              f"{100 * s.get('sfm', 0) / r['frames']:.0f} |")


def long_row(work: Path, frames_wanted: int, size: tuple[int, int], lengths: list[int],
             config: PipelineConfig = PipelineConfig(), tag: str = "") -> None:
    """SfM seconds against the pass's length: prefixes of one long rendered day row."""
    p = preset("day", width=size[0], height=size[1])
    frames_per_tree = 30
    per_tree = frames_per_tree * p.row_tree_spacing() / p.pass_length()
    trees = max(2, int(round((frames_wanted - frames_per_tree) / per_tree)) + 1)
    data = work / f"long_{frames_wanted}"
    render_row_dataset(data, p, trees=trees, frames=frames_per_tree, seed=77)
    files = sorted((data / ROW_NAME / "frames").iterdir())
    print(f"One day row past {trees} trees, {len(files)} frames at {size[0]}x{size[1]}{tag.replace('_', ', ')}; "
          f"SfM in chunks of {config.sfm.chunk_frames} frames (keyframes with the realtime preset), overlap "
          f"{config.sfm.chunk_overlap}:\n")
    print("| frames | chunks | SfM s | s per 100 frames | registered | detections s | tracks s |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for n in sorted({k for k in lengths if k < len(files)} | {len(files)}):  # and the whole pass
        prefix = work / f"long_{frames_wanted}_first{n}" / "row"
        if not prefix.exists():
            (prefix / "frames").mkdir(parents=True)
            for f in files[:n]:
                place_frame(f, prefix / "frames" / f.name)
            shutil.copy(data / ROW_NAME / "camera.json", prefix / "camera.json")
        run = work / f"run{tag}_long_{frames_wanted}_first{n}"
        count_dataset(prefix, run, config)
        seconds = stage_seconds(run)
        sfm = RunFolder(run).tree("row")
        from fruitapp.sfm.colmap import CachedSfm

        model = CachedSfm(sfm.path("sfm", ".npz"))
        full = model.full()
        chunks = model.message.split(" chunks")[0].split()[-1] if "chunks" in model.message else "1"
        print(f"| {n} | {chunks} | {seconds['sfm']:.0f} | {100 * seconds['sfm'] / n:.0f} | "
              f"{int(full.registered.sum())}/{n} | {seconds['detections']:.0f} | {seconds['tracks']:.0f} |", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["day", "night"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[43, 44, 45])
    parser.add_argument("--trees", type=int, default=5)
    parser.add_argument("--frames", type=int, default=30, help="frames per tree's pass (the row has more)")
    parser.add_argument("--size", default="1280x960")
    parser.add_argument("--long", type=int, default=0, metavar="FRAMES", help="time SfM on one row this long instead")
    parser.add_argument("--work", type=Path, default=Path("/tmp/fruitapp-bench-rows"))
    parser.add_argument("--preset", default="default", help="the counts' config preset (default: the defaults)")
    parser.add_argument("--precision", choices=["float32", "bfloat16", "int8"], help="the network's arithmetic, over the preset's")
    parser.add_argument("--recount", action="store_true",
                        help="re-count finished runs from their cache (after a change of the counting or the split)")
    args = parser.parse_args()
    size = parse_size(args.size)
    args.work.mkdir(parents=True, exist_ok=True)
    config = config_preset(args.preset)
    tag = "" if args.preset == "default" else f"_{args.preset}"
    if args.precision:
        config = dataclasses.replace(config, segment=dataclasses.replace(config.segment, precision=args.precision))
        tag += f"_{args.precision}"
    if args.long:
        long_row(args.work, args.long, size, [100, 300, 1000, 2000], config, tag)
        return
    results = [one_row(args.work, name, seed, args.trees, args.frames, size, args.recount, config, tag)
               for name in args.presets for seed in args.seeds]
    with open(args.work / "last_rows.json", "w") as f:
        json.dump(results, f, indent=1)
    report(results)


if __name__ == "__main__":
    main()
