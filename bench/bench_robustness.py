"""Every bad-input and intrusion test, run and tallied by class of fault; a hypothesis test counts its
examples as tried inputs, and a test passes when the fault is handled (a one-line named error, a note
in the result, or the refusal it expects). A second table runs each crafted file of tests/hostile_files.py
(small files that declare gigabytes) through its command and lists the command's peak memory.

    python -m bench robustness
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

from bench.common import REPO, tests_module

FILES = ["tests/test_bad_inputs.py", "tests/test_fuzz.py", "tests/test_fuzz_readers.py", "tests/test_appserver.py",
         "tests/test_controller.py", "tests/test_io.py", "tests/test_labels.py", "tests/test_infer.py",
         "tests/test_runfolder.py", "tests/test_config.py", "tests/test_cli.py", "tests/test_pipeline.py",
         "tests/test_links_and_types.py", "tests/test_csv_limits.py", "tests/test_formula_cells.py",
         "tests/test_tree_names.py", "tests/test_table_values.py", "tests/test_local_servers.py",
         "tests/test_hostile_memory.py", "tests/test_hostile_writes.py", "tests/test_hostile_requests.py",
         "tests/test_escapes.py", "tests/test_hostile_runs.py", "tests/test_reproducible.py", "tests/test_page_memory.py"]
CLASSES = [  # (class, words in a test's name); the first match wins
    ("intrusion: token, Host, Origin, kernel cap, served files", ("stranger", "kernel", "own_names", "host", "origin",
                                                                  "serves_no_files", "map", "outside_the_data",
                                                                  "other_sites", "framed", "traversal")),
    ("small files declaring gigabytes (read before decoding)", ("gigabytes", "declaring", "declared", "compressed_record",
                                                                "size_cannot_be_known", "rle_mask", "headers_give",
                                                                "frames_change_size", "from_its_header")),
    ("exports and stages written only where they should", ("planted", "exports_folder", "linked_out_of_the_run",
                                                          "linked_out_of_the_dataset", "temporary")),
    ("names and paths shown escaped (terminal, log, page)", ("escape", "crafted_name", "shown_by_one_rule", "nul",
                                                             "crafted_error", "log_lines")),
    ("a run bound to its dataset; rows, positions, the same count twice", ("another_dataset", "dataset_changed",
                                                                           "fingerprint", "side_table", "spans",
                                                                           "between_two_trees", "meridian",
                                                                           "no_line_in_positions", "writes_the_run_folder",
                                                                           "counted_twice", "changed_dataset",
                                                                           "map_file_leaves_off", "hand_counts")),
    ("the page's settings kept (page.json, last dataset)", ("page_file", "last_dataset", "survive", "reset_to_defaults")),
    ("links out, pipes, devices and file sizes", ("link", "pipe", "any_kind", "gigabytes", "wrong_type", "no_file",
                                                  "lock")),
    ("formula cells in CSV and XLSX", ("formula",)),
    ("CSV limits, table values and tree names", ("huge_field", "csv", "tree_name", "names", "number", "twice",
                                                 "position", "inside_another", "underscored", "vanished")),
    ("damaged run folder or cache", ("damaged", "truncated", "cache", "run_json", "done_markers", "npz")),
    ("crafted model files", ("model_file", "pickle", "crafted", "card", "not_our_models", "model_choice")),
    ("numbers too large or not finite", ("large", "huge", "digits", "int64", "1e", "overflow", "ground_truth")),
    ("frames and videos (size, decoding, limits)", ("frame", "video", "jpeg", "pixel", "tiny", "camera")),
    ("labels and annotation files", ("yolo", "coco", "svg", "mask", "label")),
    ("paths, permissions and odd names", ("path", "unreadable", "permission", "writable", "odd", "unicode", "refus")),
    ("config and command-line values", ("config", "set", "step", "workers", "argument", "option", "ranges", "mot")),
]
HARDENING_FILES = {"tests/test_links_and_types.py", "tests/test_csv_limits.py", "tests/test_formula_cells.py",
                   "tests/test_tree_names.py", "tests/test_table_values.py", "tests/test_local_servers.py",
                   "tests/test_hostile_memory.py", "tests/test_hostile_writes.py", "tests/test_hostile_requests.py",
                   "tests/test_escapes.py", "tests/test_hostile_runs.py", "tests/test_reproducible.py",
                   "tests/test_page_memory.py"}
"""Files of hostile and boundary inputs only: every test in them counts."""
FUZZ_EXAMPLES = {"tests/test_fuzz.py": 150, "tests/test_fuzz_readers.py": 80}
RUN_FOLDER_FUZZ_EXAMPLES = 30  # tests/test_links_and_types.py, the run folder's files fuzzed


def classify(name: str) -> str:
    lowered = name.lower()
    for label, words in CLASSES:
        if any(w in lowered for w in words):
            return label
    return "other bad input"


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "junit.xml"
        subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", f"--junitxml={report}",
                        "-m", "not browser", *FILES], cwd=REPO, check=False, stdout=subprocess.DEVNULL)
        cases = ET.parse(report).getroot().iter("testcase")
        tally: dict[str, list[int]] = defaultdict(lambda: [0, 0, 0])
        for case in cases:
            name, file = case.get("name", ""), case.get("classname", "").replace(".", "/") + ".py"
            if not any(k in name.lower() for k in ("bad", "refus", "damaged", "fuzz", "crafted", "odd", "link",
                                                   "stranger", "cap", "limit", "cut_short", "truncat", "unreadable",
                                                   "named", "message", "pickle", "too", "error", "invalid", "wrong")) \
                    and file not in FUZZ_EXAMPLES and file not in HARDENING_FILES:
                continue
            examples = FUZZ_EXAMPLES.get(file, 1) if file in FUZZ_EXAMPLES and "extremes" not in name else 1
            examples = RUN_FOLDER_FUZZ_EXAMPLES if "any_kind" in name else examples
            failed = case.find("failure") is not None or case.find("error") is not None
            skipped = case.find("skipped") is not None
            row = tally[classify(name)]
            row[0] += examples
            row[1] += 0 if failed or skipped else examples
            row[2] += 1
    print("| class of fault | inputs tried | handled | tests |")
    print("| --- | ---: | ---: | ---: |")
    for label in [c for c, _ in CLASSES] + ["other bad input"]:
        if label in tally:
            tried, handled, tests = tally[label]
            print(f"| {label} | {tried} | {handled} | {tests} |")
    tried, handled, tests = (sum(r[i] for r in tally.values()) for i in range(3))
    print(f"| all | {tried} | {handled} | {tests} |")
    hostile_file_peaks()


def hostile_file_peaks() -> None:
    """Each crafted file of tests/hostile_files.py read by its command in a child process: the exit
    code and the child's peak resident memory (ru_maxrss), which must stay under a gigabyte."""
    hostile = tests_module("hostile_files")
    with tempfile.TemporaryDirectory() as tmp:
        cases = hostile.write_cases(Path(tmp) / "crafted", hostile.counted_run(Path(tmp) / "counted"))
        print()
        print(f"Small files that declare gigabytes, each through the command that reads it in a child process "
              f"(exit 2 and one line expected; peak memory under {hostile.MAX_PEAK_MB} MB):")
        print()
        print("| hostile file | command | exit | peak memory (MB) |")
        print("| --- | --- | ---: | ---: |")
        for case in cases:
            outcome = hostile.run_case(case)
            print(f"| {case.name} | `fruitapp {case.command}` | {outcome.exit} | {outcome.peak_mb:.0f} |", flush=True)


if __name__ == "__main__":
    main()
