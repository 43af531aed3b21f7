"""reports/index.html: the front page rendered for a browser, read offline in headless Chromium."""

from __future__ import annotations

from pathlib import Path
from urllib.parse import unquote, urlsplit

import pandas as pd
import pytest

from engage.analysis.reproduction import Comparison
from engage.plots import save_figure
from engage.report.html import external_references, render_index_html, write_index_html
from engage.report.index import build_index
from engage.report.tables import record_comparison, save_table


def test_tables_images_and_links_are_rendered_and_raw_html_is_escaped():
    page = render_index_html(
        "# engage report\n\n| Row | Paper |\n|---|---|\n| Days to 50% | < 30 days |\n\n"
        "![fig](figures/a.png)\n\n[html](html/01-x.html) <script>alert(1)</script>\n"
    )
    assert "<table>" in page and "<td>&lt; 30 days</td>" in page
    assert '<img src="figures/a.png" alt="fig"' in page
    assert '<a href="html/01-x.html">html</a>' in page
    assert "<script>" not in page and "&lt;script&gt;" in page
    assert page.startswith("<!DOCTYPE html>") and "<title>engage report</title>" in page


def test_external_references_finds_every_way_out():
    page = ('<img src="https://cdn/x.js"><a href="//host/y">y</a><a href="javascript:f()">z</a>'
            '<img src="data:image/png;base64,AA"><a href="tables/t.md">ok</a>')  # fmt: skip
    assert len(external_references(page)) == 4


def test_a_page_that_would_leave_the_folder_is_not_written(tmp_path):
    (tmp_path / "index.md").write_text("[out](https://example.org)\n")
    with pytest.raises(ValueError, match="would load from outside the report"):
        write_index_html(tmp_path)
    assert not (tmp_path / "index.html").exists()


@pytest.fixture
def report(reports_tmp):
    """A small report as build_index writes it: a comparison, a table, a figure, a notebook."""
    import matplotlib.pyplot as plt

    record_comparison("01-x", [Comparison("random", "Random", "~13%", "13.0%", "reproduced")])
    save_table(pd.DataFrame({"a": [1.0], "b": ["< 2"]}), "04-strategy-comparison")
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    save_figure(fig, "01-some-figure")
    (reports_tmp / "runs").mkdir(parents=True, exist_ok=True)
    (reports_tmp / "runs" / "01-x.json").write_text('{"seconds": 1.0, "smoke": true}')
    for folder, suffix in (("notebooks", "ipynb"), ("html", "html")):
        (reports_tmp / folder).mkdir(parents=True, exist_ok=True)
        (reports_tmp / folder / f"01-x.{suffix}").write_text("{}" if suffix == "ipynb" else "<p>")
    build_index(smoke=True)
    return reports_tmp


def test_build_index_writes_the_same_page_as_html(report):
    page = (report / "index.html").read_text()
    assert "Paper vs engage" in page and "~13%" in page
    assert '<img src="figures/01-some-figure.png"' in page
    assert 'href="html/01-x.html"' in page and 'href="tables/04-strategy-comparison.md"' in page
    assert external_references(page) == []


def test_offline_in_chromium_every_image_loads_every_link_resolves_nothing_leaves(report, chromium):
    requests, problems = [], []
    page = chromium.new_page()
    page.on("request", lambda r: requests.append(r.url))
    page.on("pageerror", lambda err: problems.append(str(err)))
    page.goto((report / "index.html").as_uri())
    page.wait_for_load_state("load")
    images = page.eval_on_selector_all(
        "img", "els => els.map(e => [e.getAttribute('src'), e.complete, e.naturalWidth])"
    )
    links = page.eval_on_selector_all("a", "els => els.map(e => e.href)")
    title = page.title()
    assert title == "engage report" and problems == []
    assert images and all(done and width > 0 for _, done, width in images), images
    assert links
    for url in links:
        parts = urlsplit(url)
        assert parts.scheme == "file", url
        assert Path(unquote(parts.path)).exists(), url
    assert requests and all(urlsplit(u).scheme == "file" for u in requests), requests
