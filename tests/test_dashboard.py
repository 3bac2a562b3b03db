
import pytest

from conftest import write_dataset, write_sequence, write_video
from fruitapp.dashboard import Dashboard, data_roots, find_datasets, resolve_inside_roots
from fruitapp.errors import InputError


def test_paths_outside_the_data_roots_are_refused(tmp_path):
    root = tmp_path / "data"
    (root / "orchard").mkdir(parents=True)
    assert resolve_inside_roots(root / "orchard", [root]) == (root / "orchard").resolve()
    for outside in (tmp_path, root / ".." / "elsewhere", "/etc"):
        with pytest.raises(InputError, match="refused: the dashboard only opens folders under its data roots"):
            resolve_inside_roots(outside, [root.resolve()])


def test_symlink_out_of_the_root_is_refused(tmp_path):
    root = tmp_path / "data"
    root.mkdir()
    (root / "link").symlink_to(tmp_path)
    with pytest.raises(InputError, match="refused"):
        resolve_inside_roots(root / "link", [root.resolve()])


def test_data_roots_from_the_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("FRUITAPP_DATA_ROOTS", f"{tmp_path / 'a'}:{tmp_path / 'b'}")
    assert data_roots() == [(tmp_path / "a").resolve(), (tmp_path / "b").resolve()]
    monkeypatch.delenv("FRUITAPP_DATA_ROOTS")
    assert data_roots()[0].name == "data_samples"


def test_find_datasets_finds_datasets_and_lone_sequences(tmp_path):
    write_dataset(tmp_path / "day", trees={"t1": 2})
    write_sequence(tmp_path / "more" / "single", frames=2)
    write_video(tmp_path / "videos" / "row1" / "clip.avi", frames=2)
    (tmp_path / "empty").mkdir()
    found = [p.relative_to(tmp_path).as_posix() for p in find_datasets([tmp_path])]
    assert found == ["day", "more", "videos"]


def test_dashboard_opens_a_dataset_and_previews_its_first_tree(tmp_path):
    write_dataset(tmp_path / "orchard", trees={"t1": 3, "t2": 2}, truth={"t1": 5})
    board = Dashboard(roots=[tmp_path.resolve()])
    assert board.dataset is not None and board.dataset.trees == ["t1", "t2"]
    assert "2 trees, 5 frames, ground truth for 1" in board.message.value
    assert "<td>t1</td><td>3</td><td>frames/</td>" in board.table.value
    assert board.preview.value[:2] == b"\xff\xd8"  # a JPEG
    board.tree_picker.value = "t2"
    assert board.preview.value[:2] == b"\xff\xd8"


def test_dashboard_refuses_outside_paths_and_keeps_the_open_dataset(tmp_path):
    write_dataset(tmp_path / "data" / "orchard", trees={"t1": 2})
    write_dataset(tmp_path / "secret", trees={"s": 2})
    board = Dashboard(roots=[(tmp_path / "data").resolve()])
    board.path_box.value = str(tmp_path / "secret")
    board.open_button.click()
    assert "refused" in board.message.value
    assert board.dataset.trees == ["t1"]


def test_dashboard_without_datasets_says_what_to_do(tmp_path):
    board = Dashboard(roots=[tmp_path.resolve()])
    assert board.dataset is None and "No dataset found" in board.message.value


def test_bad_folder_message_names_it(tmp_path):
    (tmp_path / "junk").mkdir()
    board = Dashboard(roots=[tmp_path.resolve()])
    board.open(str(tmp_path / "junk"))
    assert "no sequences found" in board.message.value and "junk" in board.message.value
