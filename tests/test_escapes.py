"""Names that would act on a terminal (issue 53, item 3): a dataset's models/chosen.json whose
"model" sets the window title and clears the screen, or holds a NUL; a tree folder named with an
escape; a config key; a frame's file name in a log line. Whatever the CLI, a log or the page shows goes
through one rule (fruitapp.core.printable): no control character, bidi override or stray newline
reaches the output, and the thing is still named."""

from __future__ import annotations

import json
import logging
import os
import shutil
import subprocess
import sys
import unicodedata
from pathlib import Path
from types import SimpleNamespace

import pytest
from conftest import write_dataset

from fruitapp.cli import main
from fruitapp.core.errors import InputError
from fruitapp.core.printable import PrintableFormatter, printable

TITLE_AND_CLEAR = "\x1b]0;pwned\x07\x1b[2J"
SHOWN_TITLE_AND_CLEAR = "\\x1b]0;pwned\\x07\\x1b[2J"


def hidden(text: str) -> list[str]:
    """The characters of ``text`` a terminal acts on or does not show (line breaks between lines aside)."""
    return [c for c in text if c != "\n" and unicodedata.category(c) in ("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp")]


def run_cli(*args: str, cwd: Path) -> tuple[int, str, str]:
    """The `fruitapp` command as a user runs it, with its own logging: (exit code, stdout, stderr less
    the progress bars' own carriage returns and cursor-up codes)."""
    done = subprocess.run([sys.executable, "-m", "fruitapp.cli", *args], capture_output=True, text=True, cwd=cwd,
                          env=dict(os.environ, FRUITAPP_RUNS_DIR=str(cwd / "runs")), timeout=600,
                          errors="surrogateescape")
    return done.returncode, done.stdout, done.stderr.replace("\x1b[A", "").replace("\r", "\n")


@pytest.mark.parametrize("word, shown", [("a", "a"), ("été/中文", "été/中文"), ("tab\there", "tab\\there"),
                                         ("two\nlines", "two\\nlines"), (TITLE_AND_CLEAR, SHOWN_TITLE_AND_CLEAR),
                                         ("nul\0", "nul\\x00"), ("del\x7f c1\x9b", "del\\x7f c1\\x9b"),
                                         ("txt.\u202eexe", "txt.\\u202eexe"), ("zero\u200bwidth", "zero\\u200bwidth"),
                                         ("bad\udcffbyte", "bad\\udcffbyte"), ("line\u2028sep", "line\\u2028sep")])
def test_a_crafted_name_is_shown_by_one_rule(word, shown):
    assert printable(word) == shown
    assert printable(printable(word)) == shown  # escaping twice shows the same
    message = str(InputError("refused", Path("/data") / word))
    assert not hidden(message) and shown in message


def test_a_crafted_model_name_in_chosen_json_is_named_escaped_in_the_error(tmp_path, capsys):
    dataset = write_dataset(tmp_path / "orchard")
    (dataset / "models").mkdir()
    (dataset / "models" / "chosen.json").write_text(json.dumps({"model": TITLE_AND_CLEAR}))
    assert main(["count", str(dataset), "--out", str(tmp_path / "run")]) == 2
    out, err = capsys.readouterr()
    assert not hidden(out + err), hidden(out + err)
    assert err.count("\n") == 1 and "chosen.json" in err and SHOWN_TITLE_AND_CLEAR in err
    assert not (tmp_path / "run").exists()


def test_a_model_name_with_a_nul_is_refused_with_a_message_that_names_it(tmp_path, capsys):
    dataset = write_dataset(tmp_path / "orchard")
    (dataset / "models").mkdir()
    (dataset / "models" / "chosen.json").write_text(json.dumps({"model": "fast\u0000\u202e.pt"}))
    assert main(["count", str(dataset), "--out", str(tmp_path / "run")]) == 2
    out, err = capsys.readouterr()
    assert not hidden(out + err), hidden(out + err)
    assert err.count("\n") == 1 and "fast\\x00\\u202e.pt" in err


def test_a_tree_folder_named_with_an_escape_is_escaped_in_its_name_and_its_path(tmp_path, capsys):
    dataset = write_dataset(tmp_path / "orchard")
    (dataset / "tree2").rename(dataset / f"tree2{TITLE_AND_CLEAR}\u202e")
    assert main(["count", str(dataset), "--out", str(tmp_path / "run")]) == 2
    out, err = capsys.readouterr()
    assert not hidden(out + err), hidden(out + err)
    assert err.count("\n") == 1
    assert err.count(f"tree2{SHOWN_TITLE_AND_CLEAR}\\u202e") == 2, err  # the folder's path and the tree's name


def test_a_config_key_named_with_an_escape_is_escaped_in_the_error(tmp_path, capsys):
    config = tmp_path / "config.json"
    config.write_text(json.dumps({"correct": {TITLE_AND_CLEAR: 1}}))
    assert main(["count", str(write_dataset(tmp_path / "orchard")), "--out", str(tmp_path / "run"),
                 "--config", str(config)]) == 2
    _, err = capsys.readouterr()
    assert not hidden(err) and err.count("\n") == 1 and SHOWN_TITLE_AND_CLEAR in err and "is not a known key" in err


def test_a_path_typed_into_the_page_is_escaped_in_the_refusal(tmp_path):
    from fruitapp.app.browse import resolve_inside_roots

    for path in (tmp_path / f"x{TITLE_AND_CLEAR}", tmp_path / "x\u202eq", f"{tmp_path}/x\0y"):
        with pytest.raises(InputError) as refused:
            resolve_inside_roots(path, [tmp_path / "root"])
        assert not hidden(str(refused.value)), str(refused.value)


def test_the_dashboard_shows_a_crafted_error_message_escaped():
    from fruitapp.app.dashboard import Dashboard

    board = SimpleNamespace(message=SimpleNamespace(value=""), status=SimpleNamespace(value=""))
    Dashboard.on_error(board, f"orchard{TITLE_AND_CLEAR}\u202e: refused\nsecond line")
    Dashboard.on_status(board, f"Stopped by an error. tree{TITLE_AND_CLEAR}")
    for shown in (board.message.value, board.status.value):
        assert not hidden(shown) and "\n" not in shown and "\\x1b]0;pwned" in shown


def test_log_lines_of_a_crafted_name_stay_one_line_without_control_characters():
    shown = PrintableFormatter("%(levelname)s %(name)s: %(message)s")
    record = logging.LogRecord("fruitapp.x", logging.WARNING, __file__, 1, "skipping %s", (f"a{TITLE_AND_CLEAR}\nb",),
                               None)
    assert shown.format(record) == f"WARNING fruitapp.x: skipping a{SHOWN_TITLE_AND_CLEAR}\\nb"
    try:
        raise ValueError(f"inner {TITLE_AND_CLEAR}")
    except ValueError:
        record.exc_info = sys.exc_info()
    lines = shown.format(record).splitlines()
    assert len(lines) > 2 and not any(hidden(line) for line in lines)  # a traceback keeps its lines, escaped


def test_a_chosen_model_file_named_with_escapes_is_named_escaped_by_count_recount_and_logs(tmp_path, tiny_model):
    """The model file exists: count says it counts with it, logs a damaged frame named with an escape,
    and the run it writes is recounted and evaluated; no output holds a control character."""
    dataset = write_dataset(tmp_path / "orchard", truth={"tree1": 3, "tree2": 2})
    (dataset / "models").mkdir()
    shutil.copyfile(tiny_model, dataset / "models" / f"{TITLE_AND_CLEAR}.pt")
    (dataset / "models" / "chosen.json").write_text(json.dumps({"model": f"{TITLE_AND_CLEAR}.pt"}))
    (dataset / "tree1" / "frames" / f"0003{TITLE_AND_CLEAR}.png").write_bytes(b"\x89PNG\r\n\x1a\n damaged")
    code, out, err = run_cli("count", str(dataset), "--out", "run", cwd=tmp_path)
    assert code == 0, err
    assert f"counting with the model chosen for this dataset: {SHOWN_TITLE_AND_CLEAR}.pt" in out
    assert f"0003{SHOWN_TITLE_AND_CLEAR}.png" in err  # the skipped frame's log line
    outputs = [out, err]
    for command in (["recount", "run"], ["evaluate", "run"], ["export-tracks", "run", "--out", "tracks"]):
        code, out, err = run_cli(*command, cwd=tmp_path)
        assert code == 0, (command, err)
        outputs += [out, err]
    for text in outputs:
        assert not hidden(text), hidden(text)
