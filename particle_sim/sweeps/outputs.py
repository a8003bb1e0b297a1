"""A sweep's files (SPEC §6): `fates/` (Parquet), `summary.csv`, `thresholds.csv`.

`fates/point-PPPPPP-batch-BBBB.parquet`: one file per task, written by the worker that ran it,
renamed into place only when complete (a reader or a resumed sweep never sees half a file; a
task run twice, after a worker died, writes the same bytes again). Its rows are the `--events`
fields of each particle fate (`EventBatch.to_dicts`: type, id, t, x, y, z, r_over_a, z_over_a,
vx, vy, vz, diameter, density, label, steps, rejected; for a wall contact boundary, outcome,
rebounds, normal_speed, tangential_speed, impact_angle, kinetic_energy, mass and guard, null
where a fate has no such field; rebounds are not fates) with `id` numbered through the point,
then `point` and one column per grid key named as the key. The file's key-value metadata holds
the task's counts (`particle_sim.counts`: injected, every event type, still_live), so a resumed
sweep rebuilds its summary from the files alone. Read the dataset with
`pyarrow.dataset.dataset(DIR / 'fates')` (files starting with '.' are skipped: the temporaries).
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..engine.confinement import confinement_fraction
from ..engine.events import EVENT_TYPES, IMPACT_FIELDS

EVENT_FIELDS = (('type', pa.string()), ('id', pa.int64()), ('t', pa.float64()),
                ('x', pa.float64()), ('y', pa.float64()), ('z', pa.float64()),
                ('r_over_a', pa.float64()), ('z_over_a', pa.float64()),
                ('vx', pa.float64()), ('vy', pa.float64()), ('vz', pa.float64()),
                ('diameter', pa.float64()), ('density', pa.float64()), ('label', pa.string()),
                ('steps', pa.int64()), ('rejected', pa.int64()),
                ('boundary', pa.string()), ('outcome', pa.string()), ('rebounds', pa.int64()),
                *((name, pa.float64()) for name in IMPACT_FIELDS), ('guard', pa.string()))
COUNTS = ('injected', *EVENT_TYPES.values(), 'still_live')
SUMMARY_COUNTS = ('injected', 'wall_impact', 'headwall', 'exit', 'invalid', 'still_live')
THRESHOLD_COLUMNS = ('critical_diameter', 'lower', 'upper', 'evaluations')
COUNTS_KEY = b'particle_sim.counts'
_BATCH_FILE = re.compile(r'\Apoint-(\d+)-batch-(\d+)\.parquet\Z')


def batch_file(fates: Path, point: int, batch: int) -> Path:
    return fates / f'point-{point:06d}-batch-{batch:04d}.parquet'


def cell(value: Any) -> Any:
    """A grid value as one table cell: numbers, strings and booleans as they are, anything else
    (a list, a mapping) as its JSON text."""
    return value if isinstance(value, (bool, int, float, str)) else json.dumps(value)


def grid_type(values: list) -> pa.DataType:
    """The Parquet type of a grid key's column, from all of its values."""
    cells = [cell(v) for v in values]
    if all(isinstance(c, bool) for c in cells):
        return pa.bool_()
    if all(isinstance(c, int) and not isinstance(c, bool) for c in cells):
        return pa.int64()
    if all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in cells):
        return pa.float64()
    return pa.string()


def fates_schema(grid_types: dict[str, pa.DataType]) -> pa.Schema:
    return pa.schema([*EVENT_FIELDS, ('point', pa.int64()), *grid_types.items()])


def write_fates(path: Path, rows: list[dict], point: int, values: dict[str, Any],
                schema: pa.Schema, counts: dict[str, int]) -> None:
    """One task's fate rows (event dicts) with the point's columns, atomically at `path`."""
    columns = {name: [row.get(name) for row in rows] for name, _ in EVENT_FIELDS}
    columns['point'] = [point] * len(rows)
    for key, value in values.items():
        c = cell(value)
        columns[key] = [float(c) if schema.field(key).type == pa.float64() else c] * len(rows)
    table = pa.table(columns, schema=schema.with_metadata({COUNTS_KEY: json.dumps(counts)}))
    tmp = path.with_name(f'.{path.name}.{os.getpid()}.tmp')
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def finished(fates: Path) -> dict[tuple[int, int], dict[str, int]]:
    """{(point, batch): counts} of every complete task file in `fates`."""
    out = {}
    for path in fates.glob('point-*-batch-*.parquet'):
        m = _BATCH_FILE.match(path.name)
        if m and path.is_file():
            meta = pq.read_metadata(path).metadata or {}
            out[int(m[1]), int(m[2])] = json.loads(meta[COUNTS_KEY])
    return out


def write_csv(path: Path, header: list[str], rows: list[list]) -> None:
    """A CSV with a header, written to a temporary and renamed into place."""
    tmp = path.with_name(f'.{path.name}.tmp')
    with tmp.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow(['' if isinstance(v, float) and math.isnan(v) else
                        repr(v) if isinstance(v, float) else
                        str(v).lower() if isinstance(v, bool) else v for v in row])
    os.replace(tmp, path)


def write_summary(path: Path, grid: list[str], points: list[tuple[dict, dict[str, int]]]
                  ) -> None:
    """summary.csv: per point its grid values, counts and `confinement`, the confinement
    fraction (`engine.confinement`: exits among the particles whose fate is known; an empty
    cell while none is known)."""
    rows = [[cell(values[k]) for k in grid] + [counts[k] for k in SUMMARY_COUNTS]
            + [confinement_fraction(counts)] for values, counts in points]
    write_csv(path, [*grid, *SUMMARY_COUNTS, 'confinement'], rows)


def write_thresholds(path: Path, grid: list[str], points: list[tuple[dict, list]]) -> None:
    """thresholds.csv: per point its grid values, critical_diameter, lower, upper (m),
    evaluations; an empty cell where the bracket held no critical diameter."""
    write_csv(path, [*grid, *THRESHOLD_COLUMNS],
              [[cell(values[k]) for k in grid] + list(result) for values, result in points])
