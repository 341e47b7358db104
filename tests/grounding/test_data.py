import json

import numpy as np
import pytest

from dearllava.data.grounding import GroundingDataset, GroundingSample, GroundingSampleWriter, read_samples
from dearllava.errors import DataFormatError


def _write(tmp_path):
    w = GroundingSampleWriter(tmp_path)
    rgb = np.zeros((12, 16, 3), dtype=np.uint8)
    rgb[2:6, 4:8] = (200, 40, 40)
    name = w.add_image(rgb)
    w.add(GroundingSample(name, "red box", [0.25, 1 / 6, 0.5, 0.5], level=1, entity_id=3, world="t:0"))
    w.add(GroundingSample(name, "injured person", None, level=2, world="t:0"))
    w.finish({"seed": 1})
    return rgb


def test_roundtrip(tmp_path):
    rgb = _write(tmp_path)
    ds = GroundingDataset(tmp_path)
    assert len(ds) == 2
    item = ds[0]
    np.testing.assert_array_equal(item["rgb"], rgb)
    assert item["query"] == "red box" and item["box"] == pytest.approx([0.25, 1 / 6, 0.5, 0.5])
    assert ds[1]["box"] is None and ds[1]["sample"].is_negative
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["count"] == 2 and meta["images"] == 1 and meta["seed"] == 1


@pytest.mark.parametrize(
    "line,msg",
    [
        ("{not json", "invalid JSON"),
        ('{"image": "images/0.png", "query": "x"}', "missing key 'box'"),
        ('{"image": "images/0.png", "query": "  ", "box": null}', "non-empty"),
        ('{"image": "images/0.png", "query": "x", "box": [0.5, 0.1, 0.2, 0.3]}', "normalised"),
    ],
)
def test_bad_lines_name_file_and_line(tmp_path, line, msg):
    _write(tmp_path)
    with (tmp_path / "samples.jsonl").open("a") as fh:
        fh.write(line + "\n")
    with pytest.raises(DataFormatError, match=rf"samples.jsonl:3: .*{msg}"):
        read_samples(tmp_path)


def test_missing_folder_is_clear(tmp_path):
    with pytest.raises(DataFormatError, match="samples file not found"):
        read_samples(tmp_path / "nope")


@pytest.mark.parametrize("image", ["../outside.png", "images/../../outside.png", "ABS", 7])
def test_sample_images_outside_the_folder_are_refused(tmp_path, image):
    folder = tmp_path / "samples"
    _write(folder)
    outside = tmp_path / "outside.png"
    (folder / "images" / "0.png").replace(outside)  # a real image, just outside the folder
    name = str(outside) if image == "ABS" else image
    with (folder / "samples.jsonl").open("a") as fh:
        fh.write(json.dumps({"image": name, "query": "red box", "box": None}) + "\n")
    with pytest.raises(DataFormatError, match=r"samples.jsonl:3: image path") as err:
        GroundingDataset(folder)
    assert "\n" not in str(err.value)


def test_missing_and_unreadable_images_read_the_same(tmp_path):
    _write(tmp_path)
    ds = GroundingDataset(tmp_path, cache_images=False)
    img = tmp_path / "images" / "0.png"
    img.unlink()
    with pytest.raises(DataFormatError, match=r"0\.png: cannot read image \(not found\)$"):
        ds.image(0)
    img.write_bytes(b"\x89PNG broken")
    with pytest.raises(DataFormatError, match=r"0\.png: cannot read image \("):
        ds.image(0)
