"""The leaderboard's static site: deterministic, escaped, best values marked, and working in a real browser."""

from __future__ import annotations

import copy
import functools
import hashlib
import http.server
import json
import os
import re
import threading
from pathlib import Path

import pytest

from dogma_bench.cli import main
from dogma_bench.leaderboard.entries import BENCHMARK_SMALL_FINGERPRINT
from dogma_bench.leaderboard.site import build_site
from dogma_bench.protocol import PROTOCOL_VERSION

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
EVIL_NAME = "<script>alert(1)</script>"


def _entry(model: str, team: str, ap: float, auc: float, position: float, ms: float, baseline: bool = False,
           code: str = "https://example.org/code", occluded_recall: float | None = 0.1) -> dict:
    """An entry shaped like ``leaderboard/entries/*.json`` (as ``add_entry`` writes it)."""
    recall = [i / 20 for i in range(21)]
    return {
        "model": model, "team": team, "date": "2026-12-01", "code": code, "checkpoint_sha256": "c" * 64,
        "hardware": "x86_64 CPU", "ms_per_frame": ms, "data_fingerprint": BENCHMARK_SMALL_FINGERPRINT, "split": "test",
        "against": "truth", "baseline": baseline, "predictions_sha256": "p" * 64, "protocol_version": PROTOCOL_VERSION,
        "metrics": {
            "ap": ap, "auc": auc, "occluded_recall": occluded_recall,
            "rmse": {"width": 0.3, "length": 0.4, "position": position, "orientation_deg": 2.0},
            "by_class": {"car": {"ap": ap, "recall": 0.5, "truth_boxes": 10,
                                 "rmse": {"width": 0.3, "length": 0.4, "position": position, "orientation_deg": 2.0}}},
            "by_range": {"0-10 m": {"ap": ap, "recall": 0.5, "truth_boxes": 10}},
            "by_visibility": {"0.0-0.3": {"recall": 0.0, "truth_boxes": 3}},
            "tracks": {"occluded_frames": 3, "tracks_matched_5_frames": 2},
            "truth_boxes": 10, "predicted_boxes": 12,
        },
        "curves": {"pr": {"x": recall, "y": [1 - 0.5 * r for r in recall]},
                   "roc": {"x": recall, "y": [min(1.0, 2 * r) for r in recall]}},
    }


ENTRIES = [
    _entry("naive-velocity", "dogma-bench", ap=0.10, auc=0.84, position=0.25, ms=4.5, baseline=True),
    _entry("convlstm", "lab a", ap=0.60, auc=0.95, position=0.15, ms=30.0),
    _entry(EVIL_NAME, "mallory", ap=0.30, auc=0.90, position=0.35, ms=12.0, code="javascript:alert(1)",
           occluded_recall=None),
]


def _write_board(folder: Path, entries: list[dict]) -> Path:
    (folder / "entries").mkdir(parents=True)
    for i, e in enumerate(entries):
        (folder / "entries" / f"entry-{i}.json").write_text(json.dumps(e, indent=2, sort_keys=True) + "\n")
    return folder


@pytest.fixture
def board(tmp_path) -> Path:
    return _write_board(tmp_path / "board", copy.deepcopy(ENTRIES))


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ---------------------------------------------------------------- without a browser

def test_site_has_every_page(board, tmp_path):
    out = build_site(board, tmp_path / "site")
    files = _files(out)
    assert {"index.html", "compare.html", "dataset.html"} <= set(files)
    assert len([f for f in files if f.startswith("entries/") and f.endswith(".html")]) == 3
    index = files["index.html"].decode()
    assert index.count("<tr>") == 1 + 3  # the header and a row per entry
    assert 'href="entries/dogma-bench--naive-velocity.html"' in index
    assert 'class="tag">baseline' in index
    page = files["entries/lab-a--convlstm.html"].decode()
    assert "<svg" in page and "<polyline" in page
    for needle in ("By class", "By range", "By visibility", "p" * 64, "c" * 64,
                   "dogma-bench build datasets/benchmark-small.toml --out benchmark-small.zarr",
                   "dogma-bench evaluate PRED --data benchmark-small.zarr --split test --out report/",
                   "dogma-bench leaderboard add PRED --data benchmark-small.zarr"):
        assert needle in page
    assert "leaderboard site --out SITE/ --data benchmark-small.zarr" in files["dataset.html"].decode()


def test_entries_not_comparable_are_listed_apart_and_never_ranked(tmp_path):
    older_data = dict(copy.deepcopy(ENTRIES[1]), model="convlstm-old", data_fingerprint="f" * 64)
    older_data["metrics"]["ap"] = 0.99  # would top the ranking and take its best value
    older_protocol = dict(copy.deepcopy(ENTRIES[0]), model="naive-old-protocol", protocol_version=PROTOCOL_VERSION - 1)
    board = _write_board(tmp_path / "board", [*ENTRIES, older_data, older_protocol])
    index = (build_site(board, tmp_path / "site") / "index.html").read_text()
    ranked, older = index.split('<h2 id="older-versions">')
    assert ranked.count("<tr>") == 1 + 3 and "convlstm-old" not in ranked and "naive-old-protocol" not in ranked
    assert older.count("<tr>") == 1 + 2 and 'id="older"' in older and 'class="num best"' not in older
    assert "ffffffffffff\u2026" in older and f'title="{"f" * 64}"' in older  # shortened fingerprint, full in title
    assert '<td class="num best" data-value="0.6"><strong>' in ranked  # the best AP among the ranked entries
    assert len(list((tmp_path / "site" / "entries").glob("*.html"))) == 5  # every entry keeps its page
    only_older = _write_board(tmp_path / "board-old", [older_data])
    index = (build_site(only_older, tmp_path / "site-old") / "index.html").read_text()
    assert 'id="leaderboard"' not in index and "leaderboard rescore" in index and 'id="older"' in index


def test_site_is_deterministic(board, tmp_path):
    first = _files(build_site(board, tmp_path / "a"))
    second = _files(build_site(board, tmp_path / "b"))
    assert first == second
    again = _files(build_site(board, tmp_path / "a"))  # rebuilt in place
    assert again == first


def test_submitted_text_cannot_inject_markup(board, tmp_path):
    files = _files(build_site(board, tmp_path / "site"))
    for name, content in files.items():
        text = content.decode()
        assert "<script>alert" not in text, name
        assert not re.search(r'href\s*=\s*["\']?\s*javascript:', text, re.I), name
    page = files["entries/mallory--script-alert-1-script.html"].decode()
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "javascript:alert(1)" in page  # shown as text, not as a link
    compare = files["compare.html"].decode()
    data = re.search(r'<script type="application/json" id="entries-data">(.*?)</script>', compare, re.S).group(1)
    assert EVIL_NAME in [e["model"] for e in json.loads(data)["entries"]]  # intact once parsed


def test_best_value_per_column_is_marked(board, tmp_path):
    index = (build_site(board, tmp_path / "site") / "index.html").read_text()
    best = re.findall(r'<td class="num best" data-value="([^"]*)"><strong>', index)
    # AP 0.6, AUC 0.95 (highest); width/length/orientation tie for all three; position 0.15, ms 4.5 (lowest);
    # occluded recall 0.1 shared by the two entries that report it
    assert sorted(best) == sorted(["0.6", "0.95", "0.3", "0.3", "0.3", "0.4", "0.4", "0.4", "0.15",
                                   "2.0", "2.0", "2.0", "0.1", "0.1", "4.5"])


def test_dataset_page_uses_data_info(board, tmp_path):
    picture = tmp_path / "frame.png"
    picture.write_bytes(b"\x89PNG\r\n\x1a\nnot really")
    info = {"name": "benchmark-small", "fingerprint": "e" * 64, "splits": {"train": 8, "test": 2}, "frames": 900,
            "classes": {"car": {"tracks": 4, "boxes": 400}}, "picture_png": str(picture)}
    out = build_site(board, tmp_path / "site", data_info=info)
    page = (out / "dataset.html").read_text()
    assert "benchmark-small" in page and "e" * 64 in page and 'src="dataset-frame.png"' in page
    assert (out / "dataset-frame.png").read_bytes() == picture.read_bytes()


def test_cli_site_and_bad_board(board, tmp_path, capsys):
    assert main(["leaderboard", "site", "--out", str(tmp_path / "site"), "--board", str(board)]) == 0
    assert (tmp_path / "site" / "index.html").is_file()
    assert main(["leaderboard", "site", "--out", str(tmp_path / "x"), "--board", str(tmp_path / "missing")]) == 2
    assert "no leaderboard" in capsys.readouterr().err


def test_serve_refuses_a_port_in_use(board):
    from dogma_bench.errors import DogmaBenchError
    from dogma_bench.leaderboard.site_serve import serve_site

    with http.server.ThreadingHTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler) as busy:
        with pytest.raises(DogmaBenchError, match="in use"):
            serve_site(board, port=busy.server_address[1])


# ---------------------------------------------------------------- in headless Chromium

@pytest.fixture(scope="module")
def served_site(tmp_path_factory):
    """The site of the three test entries, served on 127.0.0.1 by an http.server thread."""
    root = tmp_path_factory.mktemp("served")
    site = build_site(_write_board(root / "board", copy.deepcopy(ENTRIES)), root / "site")
    handler = functools.partial(_QuietHandler, directory=str(site))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()
    server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # keep the test output clean
        pass


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    if not CHROMIUM.exists() or not CHROMEDRIVER.exists():
        pytest.skip(f"browser tests need {CHROMIUM} and {CHROMEDRIVER} (apt-get install chromium chromium-driver)")
    webdriver = pytest.importorskip("selenium.webdriver", reason="browser tests need selenium (pip install selenium)")
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
                "--window-size=1400,900"):
        options.add_argument(arg)
    options.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    options.binary_location = str(CHROMIUM)
    driver = webdriver.Chrome(options=options, service=Service(str(CHROMEDRIVER)))
    driver.implicitly_wait(5)
    yield driver
    driver.quit()


def _models_in_order(browser) -> list[str]:
    return [row.find_element("css selector", "td a").text
            for row in browser.find_elements("css selector", "#leaderboard tbody tr")]


def test_browser_table_loads_with_every_entry(browser, served_site):
    browser.get(served_site + "index.html")
    assert _models_in_order(browser) == ["convlstm", EVIL_NAME, "naive-velocity"]  # best AP first


def test_browser_click_sorts_and_reverses(browser, served_site):
    browser.get(served_site + "index.html")
    header = browser.find_element("css selector", '#leaderboard th[data-key="ms_per_frame"]')
    header.click()  # lower is better: fastest first
    assert _models_in_order(browser) == ["naive-velocity", EVIL_NAME, "convlstm"]
    header.click()
    assert _models_in_order(browser) == ["convlstm", EVIL_NAME, "naive-velocity"]
    recall = browser.find_element("css selector", '#leaderboard th[data-key="occluded_recall"]')
    recall.click()
    assert _models_in_order(browser)[-1] == EVIL_NAME  # a missing value sorts last, either way
    recall.click()
    assert _models_in_order(browser)[-1] == EVIL_NAME
    browser.find_element("css selector", '#leaderboard th[data-key="team"]').click()
    assert _models_in_order(browser) == ["naive-velocity", "convlstm", EVIL_NAME]  # dogma-bench, lab a, mallory


def test_browser_entry_link_opens_its_page_with_curves(browser, served_site):
    browser.get(served_site + "index.html")
    browser.find_element("link text", "convlstm").click()
    assert browser.current_url.endswith("/entries/lab-a--convlstm.html")
    assert browser.find_element("tag name", "h1").text.startswith("convlstm")
    assert len(browser.find_elements("css selector", "svg polyline")) >= 2


def test_browser_shows_a_script_name_as_text(browser, served_site):
    browser.get(served_site + "index.html")
    assert EVIL_NAME in _models_in_order(browser)
    browser.find_element("link text", EVIL_NAME).click()
    assert browser.find_element("tag name", "h1").text.startswith(EVIL_NAME)
    assert "javascript:alert(1)" in browser.page_source
    assert not browser.find_elements("css selector", 'a[href^="javascript"]')


def test_browser_compare_page_draws_two_entries(browser, served_site):
    from selenium.webdriver.support.ui import Select

    browser.get(served_site + "compare.html")
    assert len(browser.find_elements("css selector", "#plot-pr .entry-curve")) == 2
    assert len(browser.find_elements("css selector", "#plot-roc .entry-curve")) == 2

    def ap_delta() -> str:
        rows = browser.find_elements("css selector", "#deltas tbody tr")
        ap = [r for r in rows if r.find_elements("tag name", "td")[0].text == "AP"][0]
        return ap.find_elements("tag name", "td")[3].text

    assert browser.find_element("id", "name-1").text == f"{EVIL_NAME} (mallory)"  # A: best AP, B: the second
    assert ap_delta() == "-0.300"  # 0.30 - 0.60 (AP to 3 decimals since the intervals came)
    # these hand-made entries carry no bootstrap replicates: nothing to pair
    assert "No paired bootstrap" in browser.find_element("id", "paired").text
    Select(browser.find_element("id", "pick-b")).select_by_visible_text("naive-velocity (dogma-bench)")
    assert browser.find_element("id", "name-1").text == "naive-velocity (dogma-bench)"
    assert ap_delta() == "-0.500"  # 0.10 - 0.60


def test_browser_compare_page_says_which_baseline_is_better(browser, tmp_path):
    # the shipped leaderboard: entries with bootstrap replicates on the same resamples
    from selenium.webdriver.support.ui import Select

    board = Path(__file__).resolve().parents[1] / "leaderboard"
    site = build_site(board, tmp_path / "site")
    browser.get((site / "compare.html").as_uri())
    names = [o.text for o in Select(browser.find_element("id", "pick-a")).options]
    Select(browser.find_element("id", "pick-a")).select_by_visible_text(names[names.index("cnn (dogma-bench)")])
    Select(browser.find_element("id", "pick-b")).select_by_visible_text("convlstm (dogma-bench)")
    text = browser.find_element("id", "paired").text
    assert "Paired bootstrap over the 10 test sequences" in text and "B has the higher AP in" in text
    share = float(text.split("B has the higher AP in ")[1].split(" %")[0])
    assert 0.0 <= share <= 100.0


def test_committed_site_rebuilds_byte_for_byte(tmp_path):
    """``leaderboard/site/`` is what ``build_site`` makes of ``leaderboard/entries/`` in any clone.

    Nothing outside the repository is read: the paper's curves come from the package
    (``dogma_bench/paper``). ``add_entry`` builds the committed site without data set facts, as here.
    """
    repo = Path(__file__).resolve().parents[1]
    committed = repo / "leaderboard" / "site"
    rebuilt = _files(build_site(repo / "leaderboard", tmp_path / "site"))
    assert rebuilt, "the rebuilt site is empty"
    assert sorted(rebuilt) == sorted(_files(committed))
    for name, data in rebuilt.items():
        assert data == (committed / name).read_bytes(), f"{name} differs from the committed leaderboard/site/{name}"


# ---------------------------------------------------------------- the README's picture of the site

PICTURE = Path(__file__).resolve().parents[1] / "docs" / "leaderboard.png"
PICTURE_SOURCE = PICTURE.with_name("leaderboard.png.sha256")  # sha256 of the index.html the picture shows
WRITE_PICTURE = "DOGMA_BENCH_WRITE_PICTURES"


def _shipped_index(tmp_path) -> Path:
    repo = Path(__file__).resolve().parents[1]
    return build_site(repo / "leaderboard", tmp_path / "shipped-site") / "index.html"


def test_readme_picture_is_of_the_current_site(tmp_path):
    """``docs/leaderboard.png`` shows the site of the shipped entries as it is now.

    Pixels differ between Chromium builds and fonts, so the picture is not compared; the page it
    was taken of is: the sha256 of that ``index.html`` (byte-identical for the same entries and
    code) is stored beside the picture. A change of the site's entries, columns or styles makes
    this fail until the picture is retaken: ``DOGMA_BENCH_WRITE_PICTURES=1 python -m pytest
    tests/test_leaderboard_site.py -k picture`` (needs headless Chromium).
    """
    digest = hashlib.sha256(_shipped_index(tmp_path).read_bytes()).hexdigest()
    assert PICTURE.is_file() and PICTURE.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    stored = PICTURE_SOURCE.read_text().split()[0] if PICTURE_SOURCE.is_file() else None
    if os.environ.get(WRITE_PICTURE) != "1":
        assert stored == digest, (f"docs/leaderboard.png shows another site than the current one; retake it with "
                                  f"{WRITE_PICTURE}=1 python -m pytest tests/test_leaderboard_site.py -k picture")


def test_readme_picture_retaken_in_chromium(browser, tmp_path):
    """With ``DOGMA_BENCH_WRITE_PICTURES=1``: the shipped site's table, screenshot in headless Chromium."""
    if os.environ.get(WRITE_PICTURE) != "1":
        pytest.skip(f"{WRITE_PICTURE}=1 retakes docs/leaderboard.png")
    index = _shipped_index(tmp_path)
    browser.set_window_size(1600, 1000)
    browser.get(index.as_uri())
    rows = browser.find_elements("css selector", "#leaderboard tbody tr, #older tbody tr")
    assert len(rows) == len(list((index.parents[1] / "shipped-site").glob("entries/*.html")))
    png = browser.find_element("tag name", "main").screenshot_as_png
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    PICTURE.write_bytes(png)
    PICTURE_SOURCE.write_text(f"{hashlib.sha256(index.read_bytes()).hexdigest()}  index.html of the site "
                              "docs/leaderboard.png shows (tests/test_leaderboard_site.py)\n")
