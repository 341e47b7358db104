"""Weight averaging of finished checkpoints: the uniform mean of several checkpoints of one run.

This is the average that stochastic weight averaging takes during training (Izmailov et al. 2018), and a
"model soup" of one run's epochs (Wortsman et al. 2022). Here it is taken after training, from saved
checkpoint folders such as the ``last/`` copies of a run's final epochs. The folders must hold the same
model: the same safetensors files, with the same tensor names, shapes and dtypes, and the same
``config.json``. Floating-point tensors are averaged in float64 and written back in their own dtype.
Integer tensors are counters, such as BatchNorm's ``num_batches_tracked``, and come from the last
folder.

The first folder's other files are copied: the model config, data and loss configs, and the adapter
config. The ``config.json`` files must agree except in the keys that record how a checkpoint was trained
(:data:`PROVENANCE_KEYS`: a grounding adapter's training data, start, options and history), so that the
adapters of a chain of fine-tunes from one another can be averaged too; the first folder's are kept. Three files are left out: ``trainer_state.pt``, because an average cannot be resumed;
``selection.json``, because it describes one epoch's score; and the ``metrics.json`` of one epoch. An
``averaged.json`` records which folders were averaged. torch's ``swa_utils.AveragedModel`` averages a
live module during training; what is needed here is the same mean over folders that are already
written, so the safetensors files are averaged directly.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from dearllava.errors import CheckpointError
from dearllava.train.checkpoint import TRAINER_STATE_FILE, atomic_write_dir, find_checkpoint

#: Files of a checkpoint folder that describe one epoch or one training state; not copied to an average.
NOT_AVERAGED = (TRAINER_STATE_FILE, "selection.json", "metrics.json")
AVERAGED_FILE = "averaged.json"
#: ``config.json`` keys that say how a checkpoint was trained, not what model it is: they may differ.
PROVENANCE_KEYS = ("train_data", "val_data", "init_from", "train", "epoch", "history")


def _model_config(folder: Path) -> dict:
    config = json.loads((folder / "config.json").read_text())
    return {k: v for k, v in config.items() if k not in PROVENANCE_KEYS}


def _weight_files(folder: Path) -> list[Path]:
    return sorted(p.relative_to(folder) for p in folder.rglob("*.safetensors"))


def average_checkpoints(checkpoints, out) -> Path:
    """Write the uniform weight average of ``checkpoints`` (two or more folders) to ``out``; returns ``out``.

    Raises :class:`CheckpointError` for a folder without a checkpoint, for fewer than two folders, or
    for checkpoints of different models.
    """
    import torch
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    folders = []
    for c in checkpoints:
        found = find_checkpoint(c)
        if found is None:
            raise CheckpointError(f"{c}: no checkpoint there (no config.json)")
        folders.append(Path(found))
    if len(folders) < 2:
        raise CheckpointError(f"averaging needs two or more checkpoints, got {len(folders)}")
    for f in folders:  # weights in another format would be copied from the first folder, not averaged
        other = sorted(str(p.relative_to(f)) for p in f.rglob("*") if p.suffix in (".pt", ".pth", ".bin")
                       and p.name != TRAINER_STATE_FILE)
        if other:
            raise CheckpointError(f"{f}: weights averaging reads safetensors only; {', '.join(other)} would be "
                                  "copied unaveraged")
    first = folders[0]
    files = _weight_files(first)
    if not files:
        raise CheckpointError(f"{first}: no .safetensors weights to average")
    config = _model_config(first)
    for f in folders[1:]:
        if _weight_files(f) != files:
            raise CheckpointError(f"{f}: other weight files than {first} ({[str(p) for p in _weight_files(f)]} "
                                  f"vs {[str(p) for p in files]}): not the same model")
        if _model_config(f) != config:
            raise CheckpointError(f"{f}: its config.json differs from {first}'s: not the same model")

    averaged: dict[Path, dict] = {}
    metadata: dict[Path, dict | None] = {}
    for rel in files:
        with safe_open(str(first / rel), framework="pt") as fh:
            metadata[rel] = fh.metadata()
        tensors = [load_file(str(f / rel)) for f in folders]
        keys = set(tensors[0])
        mean = {}
        for f, t in zip(folders[1:], tensors[1:]):
            if set(t) != keys:
                raise CheckpointError(f"{f / rel}: other tensor names than {first / rel}: not the same model")
        for k in sorted(keys):
            ref = tensors[0][k]
            for f, t in zip(folders[1:], tensors[1:]):
                if t[k].shape != ref.shape or t[k].dtype != ref.dtype:
                    raise CheckpointError(f"{f / rel}: {k} is {tuple(t[k].shape)} {t[k].dtype}, "
                                          f"{first / rel} has {tuple(ref.shape)} {ref.dtype}: not the same model")
            if ref.is_floating_point():
                acc = torch.zeros(ref.shape, dtype=torch.float64)
                for t in tensors:
                    acc += t[k].to(torch.float64)
                mean[k] = (acc / len(tensors)).to(ref.dtype).contiguous()
            else:  # counters (BatchNorm's num_batches_tracked): the last checkpoint's
                mean[k] = tensors[-1][k].clone()
        averaged[rel] = mean

    def write(tmp: Path) -> None:
        for p in sorted(first.rglob("*")):
            rel = p.relative_to(first)
            if p.is_dir() or rel.name in NOT_AVERAGED or rel in averaged:
                continue
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(p, tmp / rel)
        for rel, mean in averaged.items():
            (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
            save_file(mean, str(tmp / rel), metadata=metadata[rel])
        record = {"averaged": [str(f) for f in folders], "weights": "uniform",
                  "files": [str(r) for r in files]}
        (tmp / AVERAGED_FILE).write_text(json.dumps(record, indent=2) + "\n")

    return atomic_write_dir(out, write)
