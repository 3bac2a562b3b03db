import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from fruitapp.core.errors import InputError
from fruitapp.segment.labels import load_labelled_images, read_coco, read_mask, read_svg_circles, read_yolo

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


def test_yolo_box_becomes_its_inscribed_ellipse(tmp_path):
    path = tmp_path / "a.txt"
    path.write_text("0 0.5 0.5 0.5 0.25\n\n1 0.1 0.1 0.1 0.1\n")
    labels = read_yolo(path, width=40, height=80)
    assert labels.boxes == pytest.approx(np.array([[10, 30, 30, 50], [2, 4, 6, 12]]))
    kept = read_yolo(path, width=40, height=80, classes={0})
    assert len(kept) == 1
    mask = kept.to_mask()
    assert mask.shape == (80, 40)
    assert mask[40, 20] == 1 and mask[30, 10] == 0  # centre in, box corner out
    assert mask.sum() == pytest.approx(np.pi * 10 * 10, rel=0.03)


@pytest.mark.parametrize("text, message", [
    ("0 0.5 0.5 0.2\n", "line 1: expected 'class x_center y_center width height', got 4 fields"),
    ("0 0.5 0.5 0.2 0.2\n0 0.5 half 0.2 0.2\n", "line 2: y_center must be a number, got 'half'"),
    ("0 1.5 0.5 0.2 0.2\n", "line 1: x_center must be normalised to 0..1"),
    ("-1 0.5 0.5 0.2 0.2\n", "line 1: class must be a whole number >= 0"),
])
def test_bad_yolo_lines_are_named(tmp_path, text, message):
    path = tmp_path / "bad.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=r"bad\.txt, " + message):
        read_yolo(path, 10, 10)


def test_zero_size_yolo_boxes_are_skipped_with_a_warning(tmp_path, caplog):
    path = tmp_path / "a.txt"
    path.write_text("0 0.5 0.5 0.2 0.0\n0 0.5 0.5 0.2 0.2\n")
    assert len(read_yolo(path, 10, 10)) == 1
    assert "a.txt, line 1: skipping a box of zero width or height" in caplog.text


def test_svg_circles_as_label_ag_writes_them(tmp_path):
    path = tmp_path / "a.svg"
    path.write_text('<svg xmlns="http://www.w3.org/2000/svg" width="100" height="60">\n'
                    '  <circle cx="20" cy="30" r="5"/>\n  <circle cx="70.5" cy="10" r="8px"/>\n</svg>\n')
    labels = read_svg_circles(path)
    assert (labels.width, labels.height) == (100, 60)
    assert labels.boxes.tolist() == [[15, 25, 25, 35], [62.5, 2, 78.5, 18]]
    assert labels.to_mask()[30, 20] == 1


@pytest.mark.parametrize("text, message", [
    ('<svg width="10" height="10">\n<circle cx="1" cy="1"/>\n</svg>', "line 2: circle without 'r'"),
    ('<svg width="10" height="10">\n\n<circle cx="1" cy="x" r="2"/></svg>', "line 3: cy must be a number"),
    ('<svg width="10" height="10">\n<circle cx="1" cy="1" r="2">\n</svg>', "line 3: not valid SVG/XML"),
    ('<svg>\n<circle cx="1" cy="1" r="2"/></svg>', "image size unknown"),
])
def test_bad_svg_is_named(tmp_path, text, message):
    path = tmp_path / "bad.svg"
    path.write_text(text)
    with pytest.raises(InputError, match=r"bad\.svg(: |, )" + message):
        read_svg_circles(path)


def test_coco_boxes_and_polygons(tmp_path):
    path = tmp_path / "coco.json"
    path.write_text(json.dumps({
        "images": [{"id": 1, "file_name": "sub/img1.jpg", "width": 50, "height": 40}],
        "annotations": [
            {"image_id": 1, "bbox": [10, 10, 10, 10]},
            {"image_id": 1, "segmentation": [[30, 5, 40, 5, 40, 15, 30, 15]]},
        ]}))
    labels = read_coco(path)["img1"]
    assert labels.boxes.tolist() == [[10, 10, 20, 20], [30, 5, 40, 15]]
    mask = labels.to_mask()
    assert mask[15, 15] == 1 and mask[10, 35] == 1 and mask[10, 10] == 0


def test_coco_rle_masks_are_decoded_not_turned_into_boxes(tmp_path):
    import cv2
    from pycocotools import mask as coco_mask

    disc = np.zeros((40, 50), np.uint8)
    cv2.circle(disc, (20, 18), 9, 1, -1)
    compressed = coco_mask.encode(np.asfortranarray(disc))
    compressed["counts"] = compressed["counts"].decode()
    raw = {"size": [40, 50], "counts": [int(disc.T.size)]}  # uncompressed: one run of background
    path = tmp_path / "coco.json"
    path.write_text(json.dumps({
        "images": [{"id": 1, "file_name": "a.jpg", "width": 50, "height": 40},
                   {"id": 2, "file_name": "b.jpg", "width": 50, "height": 40}],
        "annotations": [{"image_id": 1, "segmentation": compressed, "iscrowd": 1},
                        {"image_id": 2, "segmentation": raw, "bbox": [1, 1, 3, 3]}]}))
    with pytest.raises(InputError, match=r"annotations\[1\]: RLE mask is empty"):
        read_coco(path)
    data = json.loads(path.read_text())
    data["annotations"] = data["annotations"][:1]
    path.write_text(json.dumps(data))
    mask = read_coco(path)["a"].to_mask()
    overlap = (mask & disc).sum() / (mask | disc).sum()
    assert overlap > 0.9 and mask[18, 20] == 1 and mask[2, 2] == 0  # the disc, not its box
    data["annotations"][0]["segmentation"] = {"size": [10, 10], "counts": compressed["counts"]}
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=r"annotations\[0\]: RLE mask is 10x10 but its image is 50x40"):
        read_coco(path)


@pytest.mark.parametrize("data, message", [
    ({"images": []}, "needs 'images' and 'annotations' lists"),
    ({"images": [{"id": 1}], "annotations": []}, r"images\[0\]: needs id, file_name"),
    ({"images": [{"id": 1, "file_name": "a.jpg", "width": 5, "height": 5}],
      "annotations": [{"image_id": 2, "bbox": [0, 0, 1, 1]}]}, r"annotations\[0\]: image_id 2 is not in 'images'"),
    ({"images": [{"id": 1, "file_name": "a.jpg", "width": 5, "height": 5}],
      "annotations": [{"image_id": 1, "bbox": [0, 0, -1, 1]}]}, r"annotations\[0\]: bbox numbers must be finite, width and height > 0"),
    ({"images": [{"id": 1, "file_name": "a.jpg", "width": 5, "height": 5}],
      "annotations": [{"image_id": 1}]}, r"annotations\[0\]: needs a bbox or a polygon"),
])
def test_bad_coco_is_named(tmp_path, data, message):
    path = tmp_path / "c.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=message):
        read_coco(path)


def test_mask_png_components_become_boxes(tmp_path):
    mask = np.zeros((20, 30), np.uint8)
    mask[2:6, 3:8] = 255
    mask[10:15, 20:22] = 1
    cv2.imwrite(str(tmp_path / "m.png"), mask)
    labels = read_mask(tmp_path / "m.png", 30, 20)
    assert sorted(labels.boxes.tolist()) == [[3, 2, 8, 6], [20, 10, 22, 15]]
    assert labels.to_mask().sum() == 20 + 10
    with pytest.raises(InputError, match="mask is 30x20 but its image is 40x20"):
        read_mask(tmp_path / "m.png", 40, 20)


def test_pairing_by_stem_and_unlabelled_images(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "labels").mkdir()
    for name in ("a", "b", "c"):
        cv2.imwrite(str(tmp_path / "images" / f"{name}.png"), np.zeros((20, 20, 3), np.uint8))
    (tmp_path / "labels" / "a.txt").write_text("0 0.5 0.5 0.5 0.5\n")
    (tmp_path / "labels" / "b.svg").write_text('<svg><circle cx="5" cy="5" r="2"/></svg>')
    pairs = load_labelled_images(tmp_path / "images", tmp_path / "labels")
    assert [(p.image_path.name, len(p.labels)) for p in pairs] == [("a.png", 1), ("b.png", 1), ("c.png", 0)]
    (tmp_path / "labels" / "zzz.txt").write_text("0 0.5 0.5 0.5 0.5\n")
    with pytest.raises(InputError, match=r"zzz\.txt: label file has no image named zzz"):
        load_labelled_images(tmp_path / "images", tmp_path / "labels")


@pytest.mark.skipif(not (SHARED / "applebbch81").is_dir(), reason="shared data not present")
def test_reads_the_shared_apple_tiles():
    pairs = load_labelled_images(SHARED / "applebbch81" / "images", SHARED / "applebbch81" / "labels")
    assert len(pairs) == 738
    assert sum(len(p.labels) for p in pairs) > 5000


def test_separated_mask_keeps_touching_fruit_apart():
    from fruitapp.segment.labels import FruitLabels

    boxes = np.array([[0, 0, 20, 20], [19, 0, 39, 20], [60, 0, 80, 20]], dtype=float)
    ellipses = np.stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2,
                         (boxes[:, 2] - boxes[:, 0]) / 2, (boxes[:, 3] - boxes[:, 1]) / 2], 1)
    labels = FruitLabels(width=90, height=20, boxes=boxes, ellipses=ellipses)
    joined, apart = labels.to_mask(), labels.to_mask(separate=True)
    assert cv2.connectedComponents(joined)[0] - 1 == 2
    assert cv2.connectedComponents(apart)[0] - 1 == 3
    assert apart.sum() > 0.93 * joined.sum()
    assert (apart[:, 55:] == joined[:, 55:]).all()  # a lone fruit is untouched


@pytest.mark.parametrize("bbox, why", [("[1e300, 1, 5, 5]", "far outside"), ("[" + "9" * 400 + ", 1, 5, 5]", "numbers"),
                                       ("[1e400, 1, 5, 5]", "> 0"), ("[-5, -5, 1e300, 1e300]", "far outside")])
def test_coco_boxes_with_absurd_numbers_are_named_errors(tmp_path, bbox, why):
    from fruitapp.segment.labels import read_coco

    path = tmp_path / "labels.json"
    path.write_text('{"images":[{"id":1,"file_name":"a.png","width":64,"height":64}],'
                    f'"annotations":[{{"image_id":1,"bbox":{bbox},"category_id":1}}]}}')
    with pytest.raises(InputError, match=why) as error:
        read_coco(path)
    assert len(str(error.value)) < 300
