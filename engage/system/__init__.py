"""What every other package stands on: errors, durable files, signals, threads, memory, paths.

Nothing here knows about robots, worlds or learners; every module imports only the standard
library, NumPy and other modules of this package.

- :mod:`engage.system.errors` -- :class:`~engage.system.errors.EngageError` and its subclasses:
  the one error contract (the field, the value, what is valid; exit status 2 at the command line);
- :mod:`engage.system.validation` -- declarative argument checks (an integer >= k, a number in a
  range, a ``(low, high)`` pair, one of a set): every function that checks an argument uses them;
- :mod:`engage.system.files` -- the one home of durable writes (``atomic_write``) and digests;
- :mod:`engage.system.jsonio` -- JSON written by engage (``--json``, answers, records), with one
  policy for NaN and infinities;
- :mod:`engage.system.clock` -- timestamps, in one form: UTC, ISO 8601;
- :mod:`engage.system.randomness` -- a seed or a generator, and the name-keyed random streams;
- :mod:`engage.system.interrupts` -- SIGINT and SIGTERM as one exception, for work that must stop
  cleanly;
- :mod:`engage.system.threads` -- one thread per process while simulating;
- :mod:`engage.system.heap` -- giving freed heap memory back to the operating system;
- :mod:`engage.system.paths` -- where the report's outputs go.

Role packages such as this one have no public face of their own: import a name from the module
that defines it.
"""
