"""docs/leaderboard.html: offline, every world, and sortable in a real browser (headless Chromium)."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import pytest

from benchmarks.aggregate import normalised_scores
from benchmarks.reports.leaderboard_html import ASSETS, assets_for, copy_assets, render_html
from cdra_gym.envs.presets import WORLDS

REPO = Path(__file__).resolve().parents[1]
DOCS = REPO / "docs"
DATA = json.loads((DOCS / "leaderboard" / "leaderboard.json").read_text())
CHROMIUM, CHROMEDRIVER = shutil.which("chromium"), shutil.which("chromedriver")
REQUIRED = os.environ.get("CDRA_REQUIRE_BROWSER") == "1"
"""Set by .ci/run, which installs Debian's chromium and chromium-driver: the browser test must run there."""


def test_the_page_loads_nothing_from_the_network_and_links_only_files_beside_it():
    page = (DOCS / "leaderboard.html").read_text()
    links = re.findall(r'(?:src|href|data-src)="([^"]*)"', page)
    assert {*ASSETS, "leaderboard/all_rhombus.png"} <= set(links), "the page links its style, script and figures"
    assert not [u for u in links if re.match(r"^(https?:)?//", u)]
    for link in links:
        assert (DOCS / link).is_file(), link
    for text in (page, *((DOCS / name).read_text() for name in ASSETS)):
        assert "@import" not in text and "url(" not in text and "fetch(" not in text


def test_a_page_written_outside_docs_gets_its_style_and_script_beside_it(tmp_path):
    copy_assets(tmp_path)
    assert [(tmp_path / name).read_bytes() for name in ASSETS] == [(DOCS / name).read_bytes() for name in ASSETS]
    assert assets_for(DOCS) == {}


def test_every_world_has_a_table_with_every_agent_that_ran_there():
    page = render_html(DATA)
    for wid in ("paper", *(w.lower() for w in WORLDS)):
        assert f'id="board-{wid}"' in page
    for agent in {c["agent"] for c in DATA["cells"]}:
        assert f">{agent}</button>" in page


def test_the_normalised_score_is_zero_for_hold_and_one_for_the_best_reference():
    scores = normalised_scores(
        [
            {"agent": "hold", "task": "t", "mean": 1e-2},
            {"agent": "ik-bc", "task": "t", "mean": 1e-4},
            {"agent": "nn-mpc", "task": "t", "mean": 1e-6},
            {"agent": "mine", "task": "t", "mean": 1e-4},
            {"agent": "worse", "task": "t", "mean": 1e-1},
            {"agent": "hold", "task": "u", "mean": 1e-2},
            {"agent": "other", "task": "u", "mean": 1e-3},
        ]
    )
    assert scores[("hold", "t")] == 0.0 and scores[("nn-mpc", "t")] == 1.0
    assert scores[("mine", "t")] == pytest.approx(0.5) and scores[("ik-bc", "t")] == pytest.approx(0.5)
    assert scores[("worse", "t")] == pytest.approx(-0.25)
    assert scores[("other", "u")] is None  # no reference controller ran on u: no scale


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if not (CHROMIUM and CHROMEDRIVER):
        if REQUIRED:
            pytest.fail("CDRA_REQUIRE_BROWSER=1 but chromium / chromedriver are not on PATH")
        pytest.skip("Debian's chromium and chromium-driver are not installed (.ci/run installs them)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in (
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        f"--user-data-dir={tmp_path_factory.mktemp('chromium')}",
    ):
        opts.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    yield driver
    driver.quit()


def _agents(browser, table) -> list[str]:
    return [r.text for r in browser.find_elements("css selector", f"#{table} tbody td.agent button")]


def test_the_published_page_sorts_a_column_in_a_browser_and_opens_an_agents_figures(browser):
    browser.get((DOCS / "leaderboard.html").as_uri())
    assert browser.title.startswith("cdra-gym leaderboard")
    tables = [t.get_attribute("id") for t in browser.find_elements("css selector", "table.board")]
    assert tables == ["board-paper", *(f"board-{w.lower()}" for w in WORLDS)]
    mse = {c["agent"]: c["mean"] for c in DATA["cells"] if c["task"] == "rhombus"}
    shown = _agents(browser, "board-paper")
    header = browser.find_element("css selector", '#board-paper th[data-col="mse:rhombus"]')
    header.click()
    ascending = _agents(browser, "board-paper")
    assert ascending == sorted(shown, key=lambda a: (a not in mse, mse.get(a, 0.0)))
    assert ascending != shown
    header.click()
    descending = _agents(browser, "board-paper")
    with_mse = [a for a in ascending if a in mse]
    # agents with equal MSE (sac:world is sac in the paper's world) keep their order in either direction
    assert sorted(descending[: len(with_mse)]) == sorted(with_mse)
    assert [mse[a] for a in descending[: len(with_mse)]] == sorted((mse[a] for a in with_mse), reverse=True)
    # the figures are a click away, and every resource the page loaded came from the disk
    button = browser.find_element("css selector", "#board-paper button.figs")
    button.click()
    dialog = browser.find_element("id", button.get_attribute("data-dialog"))
    assert dialog.get_attribute("open") is not None
    from selenium.webdriver.support.ui import WebDriverWait

    script = "return Array.from(arguments[0].querySelectorAll('img')).map(i => i.complete ? i.naturalWidth : -1)"
    WebDriverWait(browser, 30).until(lambda b: all(s >= 0 for s in b.execute_script(script, dialog)))
    sizes = browser.execute_script(script, dialog)
    assert sizes and all(s > 0 for s in sizes), sizes
    urls = browser.execute_script(
        "return Array.from(document.querySelectorAll('[src], [href]')).map(e => e.src || e.href)"
        ".concat(performance.getEntriesByType('resource').map(e => e.name))"
    )
    assert urls and all(u.startswith("file://") for u in urls), urls
