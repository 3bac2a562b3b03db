"""The benchmark suite in bench/: one entry point (``python -m bench``), no import path patching, and
docs/BENCHMARKS.md assembled from its result files with a command that re-runs each. No benchmark
runs here."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from bench import suite

REPO = Path(__file__).resolve().parents[1]
PAGE = REPO / "docs" / "BENCHMARKS.md"
RUNNER_OPTIONS = {"--as": 1, "--no-record": 0}


def _commands(text: str) -> list[list[str]]:
    """The words after every ``python -m bench`` of ``text`` (up to the end of its code span or line)."""
    return [m.group(1).split() for m in re.finditer(r"python -m bench\b([^`\n]*)", text)]


def _problems(words: list[str]) -> list[str]:
    """What is wrong with one printed command: a runner option, then a script or a suite command."""
    words = list(words)
    while words and words[0] in RUNNER_OPTIONS:
        option = words.pop(0)
        key = words.pop(0) if RUNNER_OPTIONS[option] else None
        if key is not None and key not in suite.TITLES:
            return [f"--as {key}: no such result key in bench.suite.GROUPS"]
    if not words:
        return ["no script named"]
    name = words[0]
    if name.isupper():  # a placeholder of the page's introduction: python -m bench NAME
        return []
    if name == "all" and "--only" in words:
        keys = {step[0] for step in suite.plan(Path("/tmp/fruitapp-bench"))}
        return [f"all --only {k}: not in the plan" for k in words[words.index("--only") + 1:]
                if not k.startswith("-") and k not in keys]
    if name in suite.COMMANDS or name in suite.modules():
        return []
    return [f"{name}: no such script"]


def test_every_command_on_the_benchmarks_page_names_a_script():
    commands = _commands(PAGE.read_text(encoding="utf-8"))
    assert len(commands) > 40
    problems = [f"python -m bench {' '.join(words)}: {p}" for words in commands for p in _problems(words)]
    assert problems == []


def test_a_misspelt_command_would_be_caught():
    assert _problems(["realtimes", "--seeds", "52"]) == ["realtimes: no such script"]
    assert _problems(["--as", "nowhere", "misses"]) != []
    assert _problems(["all", "--only", "nothing"]) != []
    assert _problems(["--as", "misses_accurate", "misses", "MODEL.pt"]) == []


def test_the_page_is_what_bench_docs_writes():
    assert suite.assemble() == PAGE.read_text(encoding="utf-8"), "run `python -m bench docs`"


def test_every_result_file_has_its_place_title_command_and_machine():
    for path in sorted(suite.RESULTS.glob("*.md")):
        text = path.read_text(encoding="utf-8")
        assert path.stem in suite.TITLES, f"{path.name}: add its key to bench.suite.GROUPS"
        assert text.startswith("### "), path.name
        assert "python -m bench" in text and "\n- Machine: " in text, path.name
        assert not re.search(r"\b(session|issue #\d+)", text, re.IGNORECASE), path.name


def test_no_script_patches_the_import_path():
    offenders = [p.name for p in sorted((REPO / "bench").glob("*.py")) if "sys.path" in p.read_text(encoding="utf-8")]
    assert offenders == []


def test_bench_list_lists_every_script():
    done = subprocess.run([sys.executable, "-m", "bench", "list"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    listed = {line.split()[0] for line in done.stdout.splitlines() if line.startswith("  ")}
    scripts = {p.stem.removeprefix("bench_") for p in (REPO / "bench").glob("*.py")} - suite.SUITE_MODULES
    assert scripts <= listed
    assert all(suite.summary(name) for name in scripts), "every script needs a module docstring"


def test_the_plan_runs_benchmarks_into_known_results():
    steps = suite.plan(Path("/tmp/fruitapp-bench"))
    assert len({key for key, *_ in steps}) == len(steps)
    for key, name, _args, _need in steps:
        assert suite.is_benchmark(name), name
        assert key in suite.TITLES, key


def test_a_run_records_its_output_and_help_records_nothing(tmp_path, monkeypatch, capsys):
    for name, counts in (("run_x_every", "10\nt2,20\n"), ("run_x_realtime", "11\nt2,20\n")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "counts.csv").write_text("tree,corrected\nt1," + counts)
    written = {}
    monkeypatch.setattr(suite, "write_result", lambda key, text: written.setdefault(key, text) and tmp_path / key)
    monkeypatch.setattr(sys, "argv", list(sys.argv))
    suite.main(["--as", "realtime_spread", "realtime_spread", "--work", str(tmp_path)])
    text = written["realtime_spread"]
    assert text.startswith(f"### {suite.TITLES['realtime_spread']}\n")
    assert "| run_x_realtime | 2 | 30 | 31 |" in text
    assert f"- Command: `python -m bench realtime_spread --work {tmp_path}`" in text
    assert "\n- Machine: " in text
    written.clear()
    try:
        suite.main(["realtime_spread", "--help"])
    except SystemExit as stop:
        assert stop.code == 0
    assert written == {}
    capsys.readouterr()


def test_the_detectors_table_reads_each_number_from_its_result_file():
    from bench import bench_detectors as detectors

    text = ("| training | tiles | test P, R, F1 (automatic scale, as fruitapp detect) |\n| --- | ---: | --- |\n"
            "| apple model as shipped | 0 | 0.6, 0.7, **0.650** |\n| fine-tuned (defaults) | 10 | 0.7, 0.7, **0.700** |\n"
            "| fine-tuned (refit) | 10 | 0.1, 0.1, **0.100** |\n\n"
            "Fine-tuning with default settings on 10 labelled 1280x960 frames: 2.5 minutes (28 epochs)\n")
    assert detectors.finetune_scores(text) == {"0": "0.650", "10": "0.700", "fine-tune": "2.5"}
    counts = ("| preset, rules changed | error | mistakes |\n| --- | ---: | ---: |\n| day, as they are | -13.6% | 224 |\n"
              "| day, size_min=0.5 | -17.1% | 239 |\n| night, as they are | -2.0% | 61 |\n")
    assert detectors.orchard_counts(counts) == {"day": "-13.6%, 224", "night": "-2.0%, 61"}
    rows = detectors.side_by_side(detectors.result("models"))  # the recorded results
    assert [r[1] for r in rows] == [d.weights for d in detectors.DETECTORS]
    assert all(re.fullmatch(r"0\.\d{3}", r[2]) and re.fullmatch(r"0\.\d{3}", r[3]) for r in rows), rows
