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


def _local_refs(page: Path) -> list[str]:
    """Every href and src of a page (links, images), as written."""
    from html.parser import HTMLParser

    refs: list[str] = []

    class Refs(HTMLParser):
        def handle_starttag(self, tag, attrs):
            refs.extend(v for k, v in attrs if k in ("href", "src") and v)

    Refs().feed(page.read_text(encoding="utf-8"))
    return refs


def _assert_links_resolve(site: Path) -> int:
    """Every link and image of every page is a file inside ``site``; returns how many were checked."""
    n = 0
    for page in site.rglob("*.html"):
        for ref in _local_refs(page):
            if urlparse(ref).scheme == "data":                     # inline (the empty favicon)
                continue
            assert urlparse(ref).scheme == "", (page, ref)          # nothing fetched
            target = (page.parent / unquote(ref.split("#")[0])).resolve()
            assert target.is_file() and site.resolve() in target.parents, (page, ref)
            n += 1
    return n


@pytest.fixture
def run_copy(site, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(site.parent / "run", run)
    return run


def test_report_and_leaderboard_html_write_the_site_into_the_run(run_copy, tmp_path, capsys):
    import json

    assert main(["report", str(run_copy), "--html"]) == 0
    assert f"the site: open {run_copy / 'site' / 'index.html'}" in capsys.readouterr().out
    site = run_copy / "site"
    for rel in ("index.html", "controllers.html", "scenarios.html", "controller/pd-gravity.html",
                "controller/composite.html", "scenario/nominal.html"):
        assert (site / rel).is_file(), rel
    assert _assert_links_resolve(site) > 20
    # the pages of `flexbench site DIR`, not a copy of its code: the same files, the same index
    assert main(["site", str(run_copy), "--out", str(tmp_path / "alone")]) == 0
    alone = tmp_path / "alone"
    rel = sorted(p.relative_to(site).as_posix() for p in site.rglob("*") if p.is_file())
    assert rel == sorted(p.relative_to(alone).as_posix() for p in alone.rglob("*")
                         if p.is_file() and not p.name.startswith(".flexbench"))
    assert (site / "index.html").read_bytes() == (alone / "index.html").read_bytes()
    manifest = json.loads((run_copy / ".flexbench-run.json").read_text())["files"]
    assert {f"site/{r}" for r in rel} <= set(manifest)           # the next run may delete them
    # leaderboard --html: the board's figures on the index, every link still resolves
    assert main(["leaderboard", str(run_copy), "--html"]) == 0
    assert "the site: open" in capsys.readouterr().out
    index = (site / "index.html").read_text()
    assert 'id="leaderboard"' in index and "leaderboard_scores.png" in index
    assert _assert_links_resolve(site) > 20


def test_html_refuses_a_users_file_in_the_site_folder(run_copy, capsys):
    (run_copy / "site").mkdir()
    (run_copy / "site" / "notes.txt").write_text("mine")
    before = {p: p.stat().st_mtime_ns for p in run_copy.rglob("*") if p.is_file()}
    for cmd in ("report", "leaderboard"):
        assert main([cmd, str(run_copy), "--html"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "site/notes.txt is not a file flexbench wrote there" in err[0]
    # refused before anything was written: not the report, not the board, not a page
    assert {p: p.stat().st_mtime_ns for p in run_copy.rglob("*") if p.is_file()} == before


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
