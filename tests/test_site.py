"""flexbench site: the static folder in a real browser (headless Chromium through Selenium).

The pages load from disk without a console error, the leaderboard sorts when a header is clicked,
every link and image resolves to a file of the folder, and nothing is fetched from a network.
CI installs Debian's chromium and chromium-driver (.ci/run).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

from flexbench.cli import main

from test_leaderboard import finished_run  # noqa: F401  (a small real leaderboard run)

SUITE = """
name = "mini"
seeds = 2
controllers = ["pd-gravity", "composite"]
[defaults]
duration = 2.5
plant = { eps = 0.01 }
measurement = { channels = ["theta", "phi"], noise_std = 1e-4 }
[[scenario]]
name = "nominal"
family = "nominal"
[[scenario]]
name = "delay"
family = "delay"
sweep = { delay = [2, 30] }
"""


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("site")
    (tmp / "mini.toml").write_text(SUITE)
    run, ds, out = tmp / "run", tmp / "ds", tmp / "site"
    assert main(["run", str(tmp / "mini.toml"), "--out", str(run), "--jobs", "1", "--no-recording"]) in (0, 3)
    assert main(["leaderboard", str(run)]) == 0
    assert main(["datasheet", str(run), "--pose", "mid", "--period", "10", "--out", str(ds)]) == 0
    assert main(["site", str(run), str(ds), "--out", str(out)]) == 0
    return out


def test_site_files(site):
    for rel in ("index.html", "controllers.html", "scenarios.html", "controller/pd-gravity.html",
                "controller/composite.html", "scenario/nominal.html"):
        assert (site / rel).is_file(), rel
    text = "".join(p.read_text() for p in site.rglob("*.html"))
    assert "http://" not in text and "https://" not in text      # nothing to fetch


@pytest.fixture(scope="module")
def browser():
    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_path = shutil.which("chromedriver")
    if not chrome or not driver_path:
        pytest.fail("Debian's chromium and chromium-driver are needed (apt-get install chromium chromium-driver; "
                    ".ci/run installs them)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--window-size=1280,900"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(driver_path), options=opts)
    yield drv
    drv.quit()


def _check_page(browser, path: Path, site: Path) -> None:
    from selenium.webdriver.common.by import By

    browser.get(path.as_uri())
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, (path, errors)
    for a in browser.find_elements(By.TAG_NAME, "a"):
        href = a.get_attribute("href")
        u = urlparse(href)
        assert u.scheme == "file", (path, href)
        target = Path(unquote(u.path))
        assert target.is_file() and site in target.parents, (path, href)
    for img in browser.find_elements(By.TAG_NAME, "img"):
        assert browser.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", img), \
            (path, img.get_attribute("src"))


def test_every_page_loads_without_errors_and_every_link_and_image_resolves(site, browser):
    pages = sorted(site.rglob("*.html"))
    assert len(pages) >= 7
    for p in pages:
        _check_page(browser, p, site)


def test_the_leaderboard_sorts(site, browser):
    from selenium.webdriver.common.by import By

    browser.get((site / "index.html").as_uri())
    table = browser.find_element(By.ID, "leaderboard")
    heads = table.find_elements(By.TAG_NAME, "th")
    col = [h.text for h in heads].index("performance")

    def column():
        return [float(r.find_elements(By.TAG_NAME, "td")[col].get_attribute("data-value"))
                for r in table.find_elements(By.CSS_SELECTOR, "tbody tr")]

    heads[col].click()
    up = column()
    assert up == sorted(up)
    heads[col].click()
    down = column()
    assert down == sorted(down, reverse=True) and len(down) == 2
    # The intervals are shown: the board's bootstrap intervals (the fixture wrote leaderboard.csv), as brackets.
    assert "[" in table.text and "±" not in table.text


def test_site_bad_input_is_one_line_exit_2(tmp_path, capsys):
    out = tmp_path / "site"
    assert main(["site", str(tmp_path / "nope"), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nope" in err and "flexbench run" in err
    assert not out.exists()


def test_screenshot(site, browser, tmp_path):
    browser.get((site / "index.html").as_uri())
    png = tmp_path / "index.png"
    browser.save_screenshot(str(png))
    assert png.stat().st_size > 10_000


def test_the_site_shows_the_boards_bootstrap_intervals(finished_run, tmp_path):  # noqa: F811
    import csv
    import html

    from flexbench.site.sources import BOOTSTRAP, NORMAL, read_sources

    run = tmp_path / "run"
    shutil.copytree(finished_run, run)
    (run / "leaderboard.csv").unlink(missing_ok=True)
    # Without the board's csv: the normal and Student-t approximations, said so on the page.
    st = read_sources([run])[0][0].standings
    assert st.source == NORMAL
    assert main(["site", str(run), "--out", str(tmp_path / "s0")]) == 0
    assert "normal approximation" in (tmp_path / "s0" / "index.html").read_text()
    assert main(["leaderboard", str(run)]) == 0
    board = {r["controller"]: r for r in csv.DictReader(open(run / "leaderboard.csv"))}
    st = read_sources([run])[0][0].standings
    assert st.source == BOOTSTRAP
    for c, r in board.items():
        assert st.robustness_ci[c] == (float(r["robustness_ci_low"]), float(r["robustness_ci_high"]))
        assert st.performance_ci[c] == (float(r["performance_ci_low"]), float(r["performance_ci_high"]))
    assert main(["site", str(run), "--out", str(tmp_path / "s1")]) == 0
    page = html.unescape((tmp_path / "s1" / "index.html").read_text())
    assert "bootstrap intervals" in page
    for c, r in board.items():
        lo, hi = float(r["robustness_ci_low"]), float(r["robustness_ci_high"])
        assert f"[{lo:.3f}, {hi:.3f}]" in page
    # A board of other results (a score that is not these rows'): not its intervals.
    text = (run / "leaderboard.csv").read_text().splitlines()
    head = text[0].split(",")
    cells = text[1].split(",")
    cells[head.index("robustness_score")] = "0.123456"
    (run / "leaderboard.csv").write_text("\n".join([text[0], ",".join(cells)] + text[2:]) + "\n")
    assert read_sources([run])[0][0].standings.source == NORMAL
