"""Run folders: config, checkpoints and Parquet records, written atomically.

One folder per run (one seed of one condition)::

    seed_0001/
      _config.json        the run's full config, the package version and the folder's
                          format_version (older formats: agents.migrations)
      _checkpoint.json    last checkpointed generation, optimiser state, record files
      _log.jsonl          timings (wall clock lives here, never in the records)
      _progress.json      latest generation and best fitness so far, for progress bars
      _lock               locked by the process running the run
      gen-000001-000050.parquet, gen-000051-000100.parquet, ...

Files starting with ``_`` or ``.`` are skipped by Parquet readers, so a whole
experiment reads in one line: ``pandas.read_parquet("runs/muscle0.5")``.
Nothing here is pickled: JSON and Parquet only.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

CONFIG = "_config.json"
CHECKPOINT = "_checkpoint.json"
LOG = "_log.jsonl"
PROGRESS = "_progress.json"
LOCK = "_lock"              # flock'ed by the process running the run
ADULT_REEVALUATION = "_adult_reevaluation.parquet"   # evo-devo runs: last generations on the adult robot

#: the gait envs' ``info`` keys every member's row records (each robot declares them among its
#: ``gait_info_keys``), with their column types
INFO_COLUMNS = (("revolutions", pa.float64()), ("rolled", pa.bool_()), ("diverged", pa.bool_()))

SCHEMA = pa.schema([
    ("seed", pa.int64()),
    ("generation", pa.int64()),
    ("index", pa.int64()),            # position of the member in its generation
    ("member", pa.int64()),           # unique id of the individual within the run
    ("parent", pa.int64()),           # id of its parent (itself for a surviving parent), -1 for none
    ("fitness", pa.float64()),
    *INFO_COLUMNS,
    ("size", pa.float64()),
    ("stiffness", pa.float64()),
    ("mass", pa.float64()),
    ("gravity", pa.float64()),
    ("genotype", pa.list_(pa.float64())),
])


class RunFolderError(RuntimeError):
    """A run folder that cannot be used as it is (corrupt, or made by another config)."""


@contextlib.contextmanager
def atomic_write(path, mode: str = "w"):
    """Open ``path`` for writing so that a reader (or a crash, ``kill -9`` included) sees
    the old file or the new one, never half: the data goes to ``.NAME.tmp`` beside it,
    is flushed to disk, then renamed over ``path``.  On an exception the old file stays."""
    path = Path(path)
    tmp = path.with_name("." + path.name + ".tmp")
    try:
        with open(tmp, mode) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_json_atomic(path: Path, data) -> None:
    """Write JSON atomically (:func:`atomic_write`)."""
    with atomic_write(path) as f:
        json.dump(data, f, indent=1)


def read_json(path: Path, what: str):
    try:
        with open(path) as f:
            return json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise RunFolderError(f"{path}: the {what} is corrupt ({exc}); delete the run folder to start it over") from None


CHUNK_GLOB = "gen-*.parquet"      # the record files of a run folder (chunk_name's)


def chunk_name(first: int, last: int) -> str:
    """The name of the record file of generations ``first``..``last``: ``gen-000001-000050.parquet``."""
    return f"gen-{first:06d}-{last:06d}.parquet"


def parse_chunk_name(name: str) -> tuple[int, int]:
    """``(first, last)`` from a name :func:`chunk_name` made, or a ValueError for any other name."""
    parts = str(name).removeprefix("gen-").removesuffix(".parquet").split("-")
    try:
        first, last = (int(p) for p in parts)
    except ValueError:
        first = last = None
    if first is None or first < 1 or last < first or chunk_name(first, last) != name:
        raise ValueError(f"{name!r} is not a record file name such as {chunk_name(1, 50)}")
    return first, last


def write_table_atomic(path: Path, rows: dict) -> None:
    """Write records as a Parquet file, atomically."""
    with atomic_write(path, "wb") as f:
        pq.write_table(pa.Table.from_pydict(rows, schema=SCHEMA), f)


def write_chunk(run_dir: Path, rows: dict, first: int, last: int) -> str:
    """Write records of generations first..last as one Parquet file, atomically."""
    name = chunk_name(first, last)
    write_table_atomic(Path(run_dir) / name, rows)
    return name


def check_chunk(run_dir: Path, name: str, first: int, last: int) -> float:
    """Verify a record file is readable and holds generations first..last; returns its best fitness."""
    path = Path(run_dir) / name
    try:
        table = pq.read_table(path, columns=["generation", "fitness"])
    except Exception as exc:  # noqa: BLE001  (pyarrow raises several types for corrupt files)
        raise RunFolderError(f"{path}: the records are unreadable ({exc}); "
                             f"delete the run folder to start it over") from None
    generations = np.asarray(table.column("generation"))
    if len(generations) == 0 or generations.min() != first or generations.max() != last:
        raise RunFolderError(f"{path}: the records do not hold generations {first}-{last}; "
                             f"delete the run folder to start it over")
    return best_of(table.column("fitness"))


def best_of(fitness) -> float:
    """The best finite fitness, or -inf where there is none."""
    fitness = np.asarray(fitness, dtype=np.float64)
    finite = fitness[np.isfinite(fitness)]
    return float(finite.max()) if finite.size else -np.inf


def empty_rows() -> dict:
    return {name: [] for name in SCHEMA.names}


def append_log(run_dir: Path, entry: dict) -> None:
    with open(Path(run_dir) / LOG, "a") as f:
        f.write(json.dumps(entry) + "\n")


#: the columns every record file has had, in every format (agents.migrations)
CORE_COLUMNS = ("seed", "generation", "member", "fitness", "genotype")


def load_records(*paths, adult_reevaluation: bool = False) -> "pandas.DataFrame":  # noqa: F821
    """All records under the given run, condition or experiment folders, as one DataFrame.

    A ``condition`` column names the folder each record came from.  With
    ``adult_reevaluation``, the evo-devo runs' re-evaluations on the adult
    robot are read instead.
    """
    import pandas as pd

    frames = []
    for p in paths:
        p = Path(p)
        if adult_reevaluation:
            files = sorted(p.rglob(ADULT_REEVALUATION))
        else:
            files = sorted(f for f in p.rglob(CHUNK_GLOB) if not f.name.startswith((".", "_")))
        if not files:
            raise FileNotFoundError(f"no records under {p}")
        tables = []
        for f in files:
            try:
                table = pd.read_parquet(f)
            except Exception as exc:  # noqa: BLE001
                raise RunFolderError(f"{f}: the records are unreadable ({exc})") from None
            missing = [c for c in CORE_COLUMNS if c not in table.columns]
            if missing:
                raise RunFolderError(f"{f}: not a run's records (it has no {', '.join(missing)} column)")
            tables.append(table)
        frame = pd.concat(tables, ignore_index=True)
        frame.insert(0, "condition", p.name)
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)
