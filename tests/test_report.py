"""The reporting layer: headline tables a reader takes in at a glance (at most 10 columns, fixed
precision, the protocol once), the full CSVs, the shipped methods' labels and paper numbers,
the README results block and the leaderboard page (generated, never stale), and the page in a
real browser (headless Chromium through selenium)."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from corri2p.eval.results import Entry, load_entries, protocol_of, save_entries, write_run
from corri2p.eval.score import score_file
from corri2p.report import method_display, write_leaderboards
from corri2p.report.page import write_page
from corri2p.report.readme import BEGIN, END, results_block
from corri2p.report.tables import fmt_num, fmt_pm

REPO = Path(__file__).resolve().parents[1]
LB = REPO / "leaderboards"
HEADLINE = ["method", "protocol", "succ. (5 m, 10°)", "acc. (2 m, 5°)", "RTE succ. (m)",
            "RRE succ. (°)", "paper RTE m / RRE °", "median RTE all (m)", "median RRE all (°)",
            "no pose", "network"]


def _md_table(path: Path) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the (first) Markdown table of a file."""
    lines = [ln for ln in path.read_text().splitlines() if ln.startswith("|")]
    cells = [[c.strip() for c in ln.strip("|").split("|")] for ln in lines]
    return cells[0], cells[2:]


def test_shipped_labels_and_paper_numbers():
    shipped = method_display()
    c = shipped["corri2p"]["paper"]
    assert c["kitti"]["rte"] == [0.74, 0.65] and c["nuscenes"]["rre"] == [2.65, 1.93]
    assert c["kitti"]["table4"]["size_mb"] == 141.07
    assert c["kitti"]["table5"]["img"] == [0.783, 0.903, 0.838]
    assert shipped["sampler_sift_iss"]["paper"]["kitti"]["table5"]["pc"] == [0.044, 0.268, 0.076]
    assert shipped["sampler_random_score"]["paper"]["kitti"]["table2"]["rte"] == [0.94, 0.71]
    assert shipped["corri2p_n5120"]["paper"]["kitti"]["table3"]["rre"] == [2.72, 1.91]
    assert shipped["grid_cls_epnp"]["paper"]["kitti"]["table4"]["pose_s"] == 0.04
    from corri2p.methods import load_methods

    assert set(shipped) == set(load_methods())  # every shipped method has a label, no other


def test_fixed_precision():
    assert fmt_num(3.36e15) == "> 1000" and fmt_num(2.084e3) == "> 1000"
    assert fmt_num(12.3456) == "12.35" and fmt_num(float("nan")) == "n/a"
    assert fmt_pm(2.5, 0.41) == "2.50 ± 0.41" and fmt_pm(float("nan"), 1.0) == "n/a"


@pytest.fixture()
def folder(test_file, tmp_path):
    """A leaderboard folder: CorrI2P exact under both protocols, Grid Cls. wild on every pair,
    one submission."""
    from factories import ground_truth

    from corri2p.eval.predictions import test_set_fingerprint, write_predictions

    ids, T = ground_truth(test_file)
    wild = T.copy()
    wild[:, :3, 3] += 3e15
    ts = test_set_fingerprint(test_file)
    lb = tmp_path / "lb"
    entries = []
    for name, est, source in (("corri2p@official", T, "method"), ("corri2p", T, "method"),
                              ("grid_cls_epnp", wild, "method"), ("mine", T, "submission")):
        p = write_predictions(tmp_path / f"{name}.h5", [
            {"pair_id": i, "T_est": t} for i, t in zip(ids, est)], {})
        groups = ("table1", "table4") if source == "method" else ("table1",)
        info = {"network_source": {"network": "zoo" if name == "corri2p" else "trained here"},
                "train_steps": {"network": 4000 if name == "corri2p" else 250}}
        entries.append(Entry(name, "Mine" if source == "submission" else name, source, groups,
                             ts, score_file(p, test_file), {"num_points": 64, "size_mb": 1.5,
                                                            "gflops": 0.25},
                             info=info if source == "method" else {}))
    save_entries(lb, entries)
    write_run(lb, {"protocol": protocol_of(test_file, "unit", "cpu"), "test_set": ts})
    write_leaderboards(lb)
    return lb


def test_headline_table_is_short_and_plain(folder):
    header, rows = _md_table(folder / "table1_registration.md")
    assert header == HEADLINE and len(header) <= 11
    # each method's corrected row, then its official one; the paper's numbers beside the
    # official row only (Grid Cls. has no official row here: beside its corrected one)
    assert [r[:2] for r in rows] == [["CorrI2P", "corrected"], ["CorrI2P", "official"],
                                     ["Grid Cls. + EPnP", "corrected"],
                                     ["Mine [submitted]", "corrected"]]
    text = (folder / "table1_registration.md").read_text()
    assert not re.search(r"\d[eE][+-]?\d", text)  # no scientific notation
    assert text.count("**Protocol**") == 1 and "perturbation" not in header
    assert "per row (`protocol`" in text
    corr, off, grid, _ = rows
    assert corr[2] == "100.0 %" and corr[4] == "0.00 ± 0.00" and corr[6] == ""
    assert off[6] == "0.74 ± 0.65 / 2.07 ± 1.64"
    assert grid[2] == "0.0 %" and grid[4] == "n/a" and grid[7] == "> 1000"
    assert grid[6] == "1.07 ± 0.61 / 6.48 ± 1.66"
    assert corr[9] == "0 / 6"
    # where each row's network came from and how long it trained; none said for a submission
    assert [r[10] for r in rows] == ["zoo, 4000 steps", "trained here, 250 steps",
                                    "trained here, 250 steps", ""]
    csv = pd.read_csv(folder / "table1_registration.csv")
    for col in ("RTE all mean (m)", "succ. rate 95% CI low", "acc. 95% CI high",
                "RRE geodesic all mean (deg)", "perturbation", "method id", "source"):
        assert col in csv.columns, col
    assert csv["RTE all mean (m)"][2] > 1e15  # the CSV keeps the full, machine-readable value
    assert list(csv["protocol"]) == ["corrected", "official", "corrected", "corrected"]
    assert pd.api.types.is_numeric_dtype(csv["succ. rate (5 m, 10°)"])
    t4_header, t4 = _md_table(folder / "table4_efficiency.md")
    assert len(t4_header) <= 10 and t4_header[1] == "protocol"
    assert t4[0][2] == "1.50" and t4[1][2] == "1.50 (141.07)"
    assert "succ." not in (folder / "table4_efficiency.md").read_text()  # its own note
    per_pair = (folder / "per_pair" / "corri2p.csv").read_text()
    assert not re.search(r"\d\.\d{7,}", per_pair)  # 6 significant digits


def test_committed_headline_tables():
    for d in (LB / "synth-kitti", LB / "synth-nuscenes"):
        header, rows = _md_table(d / "table1_registration.md")
        # synthetic KITTI's corrected rows have seed rows: their spread is one more column
        seeds = ["succ. over training seeds"] if d.name == "synth-kitti" else []
        assert header == HEADLINE + seeds and rows
        text = (d / "table1_registration.md").read_text()
        assert not re.search(r"\d[eE][+-]?\d", text), d
        entries = {e.name for e in load_entries(d) if "table1" in e.groups}
        assert len(rows) == len(entries)


def test_readme_results_block_is_generated_and_current():
    readme = (REPO / "README.md").read_text()
    assert readme.count(BEGIN) == 1 and readme.count(END) == 1
    block = readme[readme.index(BEGIN):readme.index(END) + len(END)]
    assert block == results_block(LB), ("README.md's results block is stale: rerun "
                                        "`python -c 'from corri2p.report import publish; "
                                        "publish(\"leaderboards\")'`")


def test_committed_page_is_current(tmp_path):
    copy = tmp_path / "leaderboards"
    shutil.copytree(LB, copy)
    write_page(copy)
    assert (copy / "index.html").read_text() == (LB / "index.html").read_text()


def _browser():
    """A headless Chromium driven by selenium, or a skip naming what is missing."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not chromium or not driver:
        pytest.skip("Chromium cannot be found (Debian packages chromium and chromium-driver, "
                    "which `make test` installs): the browser test needs it")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for a in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
              "--window-size=1400,1000"):
        opts.add_argument(a)
    return webdriver.Chrome(service=Service(driver), options=opts)


def test_page_in_a_browser(tmp_path):
    """The committed leaderboards with a submission added, as a reader opens the page: every
    table renders with its rows, a header click sorts, every image loads."""
    from selenium.webdriver.common.by import By

    copy = tmp_path / "leaderboards"
    shutil.copytree(LB, copy)
    kitti = copy / "synth-kitti"
    entries = load_entries(kitti)
    base = next(e for e in entries if e.name == "corri2p")
    entries.append(Entry("outside", "Outside method", "submission", ("table1",), base.test_set,
                         base.scores))
    save_entries(kitti, entries)
    write_leaderboards(kitti)
    page = write_page(copy)
    expected = {}
    for d in sorted(p for p in copy.iterdir() if (p / "results.json").is_file()):
        for e in load_entries(d):
            for g in e.groups:
                expected.setdefault(f"{d.name}-{g}", set()).add(e.name)
    browser = _browser()
    try:
        browser.get(page.as_uri())
        tables = browser.find_elements(By.CSS_SELECTOR, "table.lb")
        assert len(tables) >= 6
        t1 = browser.find_element(By.ID, "synth-kitti-table1_registration")
        rows = t1.find_elements(By.CSS_SELECTOR, "tbody tr")
        assert len(rows) == len(expected["synth-kitti-table1"])
        assert any("Outside method [submitted]" in r.text for r in rows)
        assert len(t1.find_elements(By.CSS_SELECTOR, "tr.submitted")) == 1
        t1n = browser.find_element(By.ID, "synth-nuscenes-table1_registration")
        assert len(t1n.find_elements(By.CSS_SELECTOR, "tbody tr")) == len(
            expected["synth-nuscenes-table1"])
        t2 = browser.find_element(By.ID, "synth-kitti-table2_sampling")
        assert len(t2.find_elements(By.CSS_SELECTOR, "tbody tr")) == len(
            expected["synth-kitti-table2"])

        def column(table, i: int) -> list[str]:
            return [r.find_elements(By.TAG_NAME, "td")[i].text
                    for r in table.find_elements(By.CSS_SELECTOR, "tbody tr")]

        def key(text: str) -> float:
            if text.startswith(">"):
                return np.inf
            m = re.match(r"-?\d+(\.\d+)?", text)
            return float(m.group(0)) if m else np.nan

        header = t1.find_elements(By.TAG_NAME, "th")
        col = [h.text for h in header].index("median RRE all (°)")
        header[col].click()
        up = [key(t) for t in column(t1, col)]
        assert up == sorted(up) and header[col].get_attribute("aria-sort") == "ascending"
        header[col].click()
        down = [key(t) for t in column(t1, col)]
        assert down == sorted(down, reverse=True)
        header[0].click()  # text column: alphabetical
        names = column(t1, 0)
        assert names == sorted(names, key=str.lower)
        from selenium.webdriver.support.ui import WebDriverWait

        images = browser.find_elements(By.TAG_NAME, "img")
        assert len(images) >= 8
        WebDriverWait(browser, 30).until(lambda b: b.execute_script(
            "return Array.from(document.images).every(i => i.complete);"))
        for img in images:
            ok = browser.execute_script(
                "return arguments[0].complete && arguments[0].naturalWidth > 0;", img)
            assert ok, img.get_attribute("src")
        browser.save_screenshot(str(tmp_path / "page.png"))
        assert (tmp_path / "page.png").stat().st_size > 10_000
    finally:
        browser.quit()
