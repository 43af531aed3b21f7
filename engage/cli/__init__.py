"""The ``engage`` command line: parsing, exit codes and printing, nothing else.

- :mod:`engage.cli.main` -- ``engage`` and its sub-commands (the console script);
- :mod:`engage.cli.robot` -- ``engage robot ...``; :mod:`engage.cli.ope` -- ``engage ope``;
- :mod:`engage.cli.argtypes` -- every argparse value type the commands use.

Each sub-command calls the library; every user error is one line ``engage: error: ...`` and exit
status 2.
"""
