"""magcal over a Dask cluster: the same table as `magcal.calibrate_many`, one task per group of
logs (dask.bag), each calibrated in Rust threads on its worker.

    from dask.distributed import Client
    import magcal.dask
    table = magcal.dask.calibrate_many(paths, client=Client("scheduler:8786"), units="uT")
    table.to_pandas()

The logs must be readable by every worker under the same paths (shared storage, or an object
store mounted alike), and magcal installed on every worker. Needs dask[distributed] and pyarrow.
"""

from __future__ import annotations

import os
from typing import Any, Dict, Iterable, List

import magcal


def _calibrate_part(paths: Iterable[str], options: Dict[str, Any]) -> List[Any]:
    """One partition's logs, as one table (a list of one, as dask.bag partitions are lists)."""
    return [magcal.calibrate_many(list(paths), **options)]


def calibrate_many(paths: Any, *, client: Any = None, logs_per_task: int = 16, **options: Any) -> Any:
    """`magcal.calibrate_many` over a Dask cluster: the paths (files, directories, globs, as
    there) expanded here, cut into tasks of `logs_per_task` logs, calibrated on the workers of
    `client` (default: the current Dask scheduler), and the tables joined in path order: the
    same table, value for value. The options are `calibrate_many`'s."""
    import dask.bag as db
    import pyarrow as pa

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    # The library's own expansion (directories walked, globs), here, before the work is cut.
    listed = magcal._magcal._expand_paths([os.fspath(p) for p in paths])
    if logs_per_task < 1:
        raise ValueError(f"logs_per_task={logs_per_task}: expected 1 or more")
    bag = db.from_sequence(listed, partition_size=logs_per_task)  # type: ignore[no-untyped-call]
    parts = bag.map_partitions(_calibrate_part, options)
    tables = client.compute(parts).result() if client is not None else parts.compute()
    if not tables:
        return magcal.calibrate_many([], **options)
    # The partitions come back in order, each in path order: so is the whole.
    return pa.concat_tables(tables)
