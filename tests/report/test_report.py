import pandas as pd

from engage.analysis.reproduction import Comparison
from engage.plots import save_figure
from engage.report.deviations import DEVIATIONS
from engage.report.index import build_index
from engage.report.tables import record_comparison, save_table


def test_index_collects_comparisons_deviations_tables_and_figures(reports_tmp):
    import matplotlib.pyplot as plt

    record_comparison("01-x", [Comparison("random", "Random", "~13%", "13.0%", "reproduced")])
    save_table(pd.DataFrame({"a": [1.0]}), "01-some-table")
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    save_figure(fig, "01-some-figure")
    text = build_index().read_text()
    assert "| Random" in text and "~13%" in text and "reproduced" in text
    for dev in DEVIATIONS:
        assert dev.topic in text
    assert "tables/01-some-table.md" in text
    assert "figures/01-some-figure.png" in text
    assert "git revision" in text and "botorch" in text


def test_provenance_names_the_revision_or_says_unknown(tmp_path, monkeypatch):
    import re

    import engage.runs.provenance as report

    revision = report.run_provenance()["git revision"]
    assert re.fullmatch(r"[0-9a-f]{4,40}( \(with uncommitted changes\))?", revision)
    monkeypatch.setattr(report, "project_root", lambda: tmp_path)  # not a git checkout
    assert report.run_provenance()["git revision"] == "unknown"
