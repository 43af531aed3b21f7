"""Running robots in a world: Algorithm 1, its trial logs, and studies of many replicates.

- :mod:`engage.runs.simulation` -- Algorithm 1 for a batch of replicates (``simulate``), the
  trial log's columns, the per-replicate random streams;
- :mod:`engage.runs.logs` -- trial logs on disk: written atomically, read back validated (a real
  robot's CSV reads the same way);
- :mod:`engage.runs.study` -- replicates x strategies, seeded, parallel (joblib or Dask),
  persisted to Parquet, resumable; one study per world;
- :mod:`engage.runs.manifest` -- a study folder's typed manifest and its unit files, checked by
  size and SHA-256;
- :mod:`engage.runs.provenance` -- what produced a result: package versions, the lock file, the
  git revision.
"""
