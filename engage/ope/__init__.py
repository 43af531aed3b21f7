"""Off-policy evaluation: how a frozen strategy would have done, estimated from a trial log.

Use :func:`evaluate` (or ``engage ope``) to ask a log gathered by one strategy -- in simulation, or
on a robot (``engage robot export``) -- what success rate another strategy would have had on the
same people, had it learned from the log's first ``D`` days and then been deployed unchanged. The
pieces, bottom to top:

- :mod:`~engage.ope.estimators` -- IPS, self-normalised IPS, doubly robust; mergeable sums;
- :mod:`~engage.ope.smoothing` -- boundary-corrected kernels for deterministic distance choices;
- :mod:`~engage.ope.bootstrap` -- intervals that resample whole days (and the control-variate DR);
- :mod:`~engage.ope.betting` -- finite-sample intervals by betting, for any weights;
- :mod:`~engage.ope.bandwidth` -- the automatic bandwidth (plug-in MSE);
- :mod:`~engage.ope.logdata` -- a log checked for evaluation (propensities, days, world);
- :mod:`~engage.ope.targets` -- a strategy fitted on days ``<= D``, then frozen;
- :mod:`~engage.ope.truth` -- a frozen target's exact value by quadrature;
- :mod:`~engage.ope.reward_model` -- the cross-fitted GP of the doubly robust estimator;
- :mod:`~engage.ope.evaluate` -- weights, estimates, intervals and diagnostics;
- :mod:`~engage.ope.compare` -- several targets on one log: which to deploy, how sure;
- :mod:`~engage.ope.pooled` -- one target over many robots' logs, one interval;
- :mod:`~engage.ope.calibration` -- many simulated logs in a family of worlds, each estimate
  beside its truth, and the warnings' thresholds;
- :mod:`~engage.cli.ope` -- ``engage ope``.
"""

from __future__ import annotations

from engage.ope.betting import betting_interval
from engage.ope.bootstrap import day_bootstrap
from engage.ope.calibration import (
    CalibrationConfig,
    calibration_runs,
    calibration_table,
    calibration_worlds,
    family_calibration,
)
from engage.ope.compare import compare_targets
from engage.ope.estimators import OPESums, doubly_robust, effective_sample_size, ips, snips
from engage.ope.evaluate import Evaluation, evaluate, evaluate_target
from engage.ope.logdata import OPELog, ope_log
from engage.ope.pooled import pool
from engage.ope.reward_model import CrossFitRewardModel
from engage.ope.targets import FrozenTarget, fit_target
from engage.ope.truth import smoothed_value, true_value

__all__ = [
    "CalibrationConfig",
    "CrossFitRewardModel",
    "Evaluation",
    "FrozenTarget",
    "OPELog",
    "OPESums",
    "betting_interval",
    "calibration_runs",
    "calibration_table",
    "calibration_worlds",
    "compare_targets",
    "day_bootstrap",
    "doubly_robust",
    "effective_sample_size",
    "evaluate",
    "evaluate_target",
    "family_calibration",
    "fit_target",
    "ips",
    "ope_log",
    "pool",
    "smoothed_value",
    "snips",
    "true_value",
]
