"""compare_targets: candidates judged on the same resampled days."""

from __future__ import annotations

import numpy as np
import pytest

from engage.ope.compare import compare_targets
from engage.system.errors import ConfigError


def test_the_table_ranks_and_sums_to_one(mixed_log, paper_world):
    log = mixed_log[mixed_log.replicate == 0]
    table = compare_targets(log, paper_world, ["random", "oracle", "paper-mixed"], 2, n_boot=300)
    assert list(table["value"]) == sorted(table["value"], reverse=True)
    assert table["p_best"].sum() == pytest.approx(1.0)
    later = log[log.day > 2]
    np.testing.assert_allclose(table["vs_logging"], table["value"] - later.success.mean())
    assert (table["vs_logging_low"] <= table["vs_logging_high"]).all()


def test_refusals(mixed_log, paper_world):
    with pytest.raises(ConfigError, match="at least two"):
        compare_targets(mixed_log, paper_world, ["random"], 2)
    with pytest.raises(ConfigError, match="choose one"):
        compare_targets(mixed_log, paper_world, ["random", "oracle"], 2)
    with pytest.raises(ConfigError, match="estimator = 'x'"):
        compare_targets(mixed_log, paper_world, ["random", "oracle"], 2, estimator="x")
