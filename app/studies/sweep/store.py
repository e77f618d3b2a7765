"""A sweep's rows on disk: `DIR/runs.jsonl`, one JSON object a line, appended and flushed per run.

Resume reads the file back: a process killed mid-write leaves at most a partial last line, which `load`
cuts off (the run it described is simply run again). Flushing hands each line to the operating system, so a
killed sweep (SIGKILL, OOM) loses nothing that finished; a power cut may lose the last few. `export_parquet`
writes `DIR/runs.parquet`, one column per field seen in any row (a column whose values pyarrow cannot type
as one kind is stored as JSON text).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import IO, Any

ROWS = "runs.jsonl"
PARQUET = "runs.parquet"


class RunStore:
    """Append-only rows of one sweep directory."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self.path = self.directory / ROWS
        self._file: IO[str] | None = None

    def load(self) -> list[dict[str, Any]]:
        """Every complete row already written (a partial last line is cut off the file)."""
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            with open(self.path, "r+b") as f:
                f.truncate(end)
        rows = []
        for line in data[:end].splitlines():
            if line.strip():
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError:  # a line cut off by a crash in an older version: skip it
                    continue
        return rows

    def rewrite(self, rows: list[dict[str, Any]]) -> None:
        """Replace the file's rows with `rows` (atomically: a new file renamed over the old one)."""
        self.close()
        tmp = self.path.with_suffix(".jsonl.tmp")
        tmp.write_text("".join(json.dumps(row, allow_nan=False) + "\n" for row in rows), encoding="utf-8")
        os.replace(tmp, self.path)

    def append(self, row: dict[str, Any]) -> None:
        """Write one row and flush it to the operating system."""
        if self._file is None:
            self.directory.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "a", encoding="utf-8")
        self._file.write(json.dumps(row, allow_nan=False) + "\n")
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def export_parquet(self, rows: list[dict[str, Any]]) -> Path:
        """Write `rows` to DIR/runs.parquet (replacing it atomically) and return its path."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        names: dict[str, None] = {}
        for row in rows:
            names.update(dict.fromkeys(row))
        columns = {}
        for name in names:
            values = [row.get(name) for row in rows]
            try:
                columns[name] = pa.array(values)
            except (pa.ArrowInvalid, pa.ArrowTypeError, OverflowError):
                columns[name] = pa.array([None if v is None else json.dumps(v) for v in values], pa.string())
        path = self.directory / PARQUET
        tmp = path.with_suffix(".parquet.tmp")
        pq.write_table(pa.table(columns) if columns else pa.table({}), tmp)
        os.replace(tmp, path)
        return path
