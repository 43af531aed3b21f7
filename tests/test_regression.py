"""Behaviour unchanged, value for value: every strategy's trial log against the fixture.

``tests/fixtures/regression_logs.parquet`` holds the logs written by
``tests/fixtures/make_regression_logs.py`` before the package was re-layered (commit e8d3f0d;
the fast engine's rewritten in issue 16, see that script):
every learning strategy x preset x engine x likelihood (and the position-shared model), and the
two baselines, on the paper's scenario with a fixed seed. A refactoring must reproduce each of
them exactly: every time, position, distance, outcome, propensity and policy branch.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent / "fixtures"))
import make_regression_logs as fixture  # noqa: E402

_REFERENCE = pd.read_parquet(fixture.FIXTURE)


def _plain(frame: pd.DataFrame) -> pd.DataFrame:
    """Categorical columns as plain strings (concatenating logs widens their categories)."""
    return frame.astype(
        {c: str for c in frame.columns if isinstance(frame[c].dtype, pd.CategoricalDtype)}
    )


def test_fixture_holds_every_case():
    assert sorted(_REFERENCE["case"].unique()) == sorted(label for label, _, _ in fixture.cases())


@pytest.mark.parametrize(
    ("label", "name", "settings"), fixture.cases(), ids=[c[0] for c in fixture.cases()]
)
def test_trial_log_unchanged(label, name, settings):
    expected = _REFERENCE[_REFERENCE["case"] == label].drop(columns="case").reset_index(drop=True)
    assert len(expected) > 0
    got = fixture.run_case(name, settings)
    pd.testing.assert_frame_equal(_plain(got), _plain(expected), check_exact=True)
