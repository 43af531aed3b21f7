"""From trial logs to the numbers a researcher reports, each with its 95% interval.

Statistics (bottom): :mod:`engage.analysis.intervals` (``Interval``, the one type a result's
uncertainty travels in, and the Student-t and ratio intervals), :mod:`engage.analysis.resampling`
(the one percentile bootstrap every resampled interval uses). Readings of a run:
:mod:`engage.analysis.summary` (daily rates, regret, learning curves, the Sec. IV summary),
:mod:`engage.analysis.time_constant` (the learning time constant), :mod:`engage.analysis.inspection`
(what a surrogate has learned, on a grid), :mod:`engage.analysis.arrival_rate` (the arrival rate
by time of day, from the people a robot saw). Particular questions: :mod:`engage.analysis.fidelity`
(does the constant-cost engine learn like the exact GP?), :mod:`engage.analysis.fixed_vs_fitted`
(Table I against fitted hyperparameters), :mod:`engage.analysis.reproduction` (verdicts against
the paper, ``Comparison`` rows), :mod:`engage.analysis.sensitivity` (the paper's numbers under
each reading of its open choices), :mod:`engage.analysis.ranking` (strategies ranked across
worlds).
"""
