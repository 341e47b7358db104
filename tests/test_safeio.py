"""dearllava.safeio: contained paths, output folders, safetensors with one-line errors, folder digests."""

from __future__ import annotations

import os

import pytest
import torch
from safetensors.torch import save_file

from dearllava.errors import CheckpointError, ConfigError, DataFormatError
from dearllava.safeio import (
    check_safetensors,
    contained_path,
    folder_digest,
    load_safetensors,
    prepare_output_dir,
    unreadable,
)


@pytest.mark.parametrize("name", ["../x.ply", "a/../../x.ply", "/etc/passwd", "", 3, None])
def test_paths_outside_the_folder_are_refused(tmp_path, name):
    root = tmp_path / "root"
    root.mkdir()
    with pytest.raises(DataFormatError) as err:
        contained_path(root, name, "image", "samples.jsonl:1", DataFormatError)
    assert str(err.value).startswith("samples.jsonl:1: image path") and "\n" not in str(err.value)


def test_symlink_out_of_the_folder_is_refused(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    (tmp_path / "secret.txt").write_text("x")
    (root / "link.txt").symlink_to(tmp_path / "secret.txt")
    with pytest.raises(DataFormatError, match="points outside"):
        contained_path(root, "link.txt", "file", error=DataFormatError)


def test_paths_inside_are_resolved(tmp_path):
    (tmp_path / "sub").mkdir()
    assert contained_path(tmp_path, "sub/../a.ply") == (tmp_path / "a.ply").resolve()
    assert contained_path(tmp_path, "sub/b.ply") == (tmp_path / "sub" / "b.ply").resolve()


def test_one_wording_for_missing_and_unreadable(tmp_path):
    p = tmp_path / "m.ply"
    assert unreadable(p, "mesh file") == f"{p}: cannot read mesh file (not found)"
    assert unreadable(p, "mesh file", PermissionError(13, "Permission denied")) == \
        f"{p}: cannot read mesh file (permission denied)"


def test_output_dir_that_is_a_file_is_refused(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(ConfigError, match="exists and is not a folder"):
        prepare_output_dir(f)
    with pytest.raises(ConfigError, match="parent of it is a file"):
        prepare_output_dir(f / "sub")
    assert prepare_output_dir(tmp_path / "a" / "b").is_dir()


@pytest.mark.parametrize("damage", ["truncated", "garbage", "empty", "missing"])
def test_corrupt_safetensors_is_one_line_checkpoint_error(tmp_path, damage):
    path = tmp_path / "head.safetensors"
    save_file({"w": torch.randn(64, 64)}, str(path))
    data = path.read_bytes()
    if damage == "missing":
        path.unlink()
    else:
        path.write_bytes({"truncated": data[: len(data) // 2], "garbage": b"\xff" * 64, "empty": b""}[damage])
    for fn in (check_safetensors, load_safetensors):
        with pytest.raises(CheckpointError) as err:
            fn(path)
        assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_good_safetensors_load(tmp_path):
    path = tmp_path / "a.safetensors"
    save_file({"w": torch.ones(2)}, str(path))
    assert torch.equal(load_safetensors(path)["w"], torch.ones(2))


def test_folder_digest_follows_content_not_path(tmp_path):
    d = tmp_path / "ckpt"
    (d / "adapter").mkdir(parents=True)
    (d / "config.json").write_text("{}")
    (d / "adapter" / "w.bin").write_bytes(b"one")
    first = folder_digest(d)
    assert folder_digest(d) == first
    (d / "adapter" / "w.bin").write_bytes(b"two")
    assert folder_digest(d) != first
    os.replace(d, tmp_path / "moved")
    (tmp_path / "moved" / "adapter" / "w.bin").write_bytes(b"one")
    assert folder_digest(tmp_path / "moved") == first
