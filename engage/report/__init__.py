"""The report: every notebook executed by papermill, and the front page built from what they saved.

- :mod:`engage.report.runner` -- ``make report`` (``python -m engage.report``): notebooks in
  lanes, each in its own process, timed;
- :mod:`engage.report.tables` -- what a notebook saves: tables and its rows of the "paper vs
  engage" table;
- :mod:`engage.report.index` -- ``reports/index.md``, and :mod:`engage.report.html` the same page
  for a browser, offline;
- :mod:`engage.report.deviations` -- every place where engage interprets or departs from the
  paper.

The paper's own numbers live in :mod:`engage.paper`, below every package.
"""
