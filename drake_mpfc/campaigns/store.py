"""A campaign's folder: campaign.json, rows as parquet parts, compacted into results.parquet.

Rows are written as runs finish (`ResultStore.append`: one part file
``parts/part-NNNNNN.parquet`` per batch), so a campaign stopped half-way keeps them;
`ResultStore.compact` merges results.parquet and the parts into one results.parquet,
sorted by ``run_id``. `read_results` reads what a folder holds (results.parquet and any
parts left by a stopped campaign).
"""

from __future__ import annotations

import json
from pathlib import Path

RESULTS_FILE = "results.parquet"
SPEC_FILE = "campaign.json"
PARTS_DIR = "parts"

TIMING_COLUMNS = ("wall_time", "solver.deadline_misses", "solver.time_limited")
"""Columns that measure time on the machine (the samples that overran δ, those an SQP's
time limit stopped); `is_timing_column` adds the solver's ``*_ms_*`` statistics."""


def is_timing_column(name: str) -> bool:
    """Whether the column ``name`` is a wall-clock measurement (differs between two runs of
    the same campaign): `TIMING_COLUMNS` and the solver's ``*_ms_*`` statistics. (Under a
    time limit, `SQPOptions.time_limit`, every solver count depends on the machine's speed
    too.)"""
    return name in TIMING_COLUMNS or "_ms_" in name


def _tables(folder: Path):
    import pyarrow.parquet as pq

    paths = ([folder / RESULTS_FILE] if (folder / RESULTS_FILE).exists() else [])
    paths += sorted((folder / PARTS_DIR).glob("part-*.parquet"))
    return [pq.read_table(p) for p in paths]


def _concat(tables):
    import pyarrow as pa

    if not tables:
        return pa.table({"run_id": pa.array([], pa.int64())})
    return pa.concat_tables(tables, promote_options="permissive")


def read_results(folder):
    """The rows a campaign folder holds, as a `pyarrow.Table` sorted by ``run_id`` (one row
    per run; a run recorded twice keeps its latest row)."""
    import pyarrow.compute as pc

    table = _concat(_tables(Path(folder)))
    if table.num_rows:
        ids = table.column("run_id").to_pylist()
        last = {run_id: i for i, run_id in enumerate(ids)}
        if len(last) < len(ids):
            table = table.take(sorted(last.values()))
        table = table.take(pc.sort_indices(table, [("run_id", "ascending")]))
    return table


def columns(table) -> dict:
    """{column name: numpy array} of a results table (nulls as NaN in number columns,
    None in the others)."""
    import numpy as np
    import pyarrow as pa

    out = {}
    for name in table.column_names:
        column = table.column(name)
        if (pa.types.is_integer(column.type) or pa.types.is_floating(column.type)
                or pa.types.is_null(column.type)):
            out[name] = np.array([np.nan if v is None else v for v in column.to_pylist()],
                                 dtype=float)
        else:
            out[name] = np.array(column.to_pylist(), dtype=object)
    return out


class ResultStore:
    """The rows of a campaign in ``folder`` (made if missing)."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self._parts = self.folder / PARTS_DIR
        self._next = 1 + max((int(p.stem.split("-")[1]) for p in
                              self._parts.glob("part-*.parquet")), default=-1)

    def done(self) -> set[int]:
        """run_ids with a row."""
        return set(read_results(self.folder).column("run_id").to_pylist())

    def append(self, rows: list[dict]) -> Path | None:
        """Write ``rows`` as one new part file (atomically: written, then renamed)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        if not rows:
            return None
        self._parts.mkdir(exist_ok=True)
        path = self._parts / f"part-{self._next:06d}.parquet"
        self._next += 1
        tmp = path.with_suffix(".tmp")
        names = list(dict.fromkeys(name for row in rows for name in row))  # every row's
        pq.write_table(pa.table({n: [row.get(n) for row in rows] for n in names}), tmp)
        tmp.replace(path)
        return path

    def compact(self) -> Path:
        """Merge results.parquet and the parts into results.parquet; remove the parts."""
        import pyarrow.parquet as pq

        parts = sorted(self._parts.glob("part-*.parquet"))
        path = self.folder / RESULTS_FILE
        if parts or not path.exists():
            tmp = self.folder / (RESULTS_FILE + ".tmp")
            pq.write_table(read_results(self.folder), tmp)
            tmp.replace(path)
            for part in parts:
                part.unlink()
        return path

    def read_spec(self) -> dict | None:
        path = self.folder / SPEC_FILE
        return json.loads(path.read_text()) if path.exists() else None

    def write_spec(self, spec: dict) -> Path:
        path = self.folder / SPEC_FILE
        path.write_text(json.dumps(spec, indent=2) + "\n")
        return path

    def has_rows(self) -> bool:
        return (self.folder / RESULTS_FILE).exists() or any(self._parts.glob("part-*.parquet"))
