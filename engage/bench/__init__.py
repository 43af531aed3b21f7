"""Measurements: what a trial, a study, a request and a run's memory cost (``engage bench``).

- :mod:`engage.bench.suite` -- ``engage bench`` / ``make bench``;
- :mod:`engage.bench.update_paths` -- one trial on each GP update path, side by side;
- :mod:`engage.bench.studies` -- whole studies timed end to end, and on an older revision;
- :mod:`engage.bench.robot` -- ``engage bench --robot``: the service's latency;
- :mod:`engage.bench.memory` -- resident memory over many replicates in one process.

The numbers themselves live in ``docs/performance.md`` and in the output of ``make bench``.
"""
