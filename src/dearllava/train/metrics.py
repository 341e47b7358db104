"""Epoch metrics: ``metrics.csv`` (one row per epoch) and TensorBoard scalars."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path


class MetricsLogger:
    """Appends epoch rows to ``out/metrics.csv`` and writes TensorBoard events to ``out/tb``.

    The CSV header is fixed by the first row written (on resume the existing header is kept and
    rows are appended with those columns).
    """

    def __init__(self, out_dir: str | os.PathLike, tensorboard: bool = True):
        self.out_dir = Path(out_dir)
        self.csv_path = self.out_dir / "metrics.csv"
        self._columns: list[str] | None = None
        if self.csv_path.is_file():
            with open(self.csv_path, newline="", encoding="utf-8") as f:
                header = next(csv.reader(f), None)
            self._columns = header or None
        self._tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                self._tb = SummaryWriter(str(self.out_dir / "tb"))
            except ImportError:  # tensorboard is a declared dependency; keep training if it is absent
                self._tb = None

    def scalar(self, tag: str, value: float, step: int) -> None:
        if self._tb is not None:
            self._tb.add_scalar(tag, value, step)

    def epoch(self, row: dict[str, float]) -> None:
        """Write one epoch row (CSV + TensorBoard ``epoch/<key>`` at step ``row['epoch']``; NaN values,
        e.g. selection metrics of epochs without a selection, are left out of TensorBoard)."""
        new = self._columns is None
        if new:
            self._columns = list(row)
        with open(self.csv_path, "a", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=self._columns, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow({k: row.get(k, "") for k in self._columns})
        for k, v in row.items():
            if k != "epoch" and not math.isnan(float(v)):  # NaN = not measured this epoch (CSV keeps it)
                self.scalar(f"epoch/{k}", float(v), int(row["epoch"]))
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
