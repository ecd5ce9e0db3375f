"""manami report: a simulated study's HTML, opened in headless Chromium (Debian's), and printed to PDF.

Chromium runs through Playwright with ``executable_path`` (no browser is downloaded), with the flags a
closed network needs and a fresh profile; the PDF's pages are rendered by poppler's ``pdftoppm``.
"""

from __future__ import annotations

import json
import re
from html import unescape
import subprocess
import sys
from pathlib import Path

import pytest

from services.audio.vad import SILERO_VAD
from services.experiments.analysis import analyze
from services.experiments.questionnaire import study_answers
from services.testing import ROOT
from tests.built_once import built_once

#: the module's study runs a robot part on manami up before the report: 15-60 s on 2 loaded cores
pytestmark = [pytest.mark.browser, pytest.mark.timeout(240)]

CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


#: what an audio service with the WAV back-end names in its log (services/common/sensor_service.py)
SENSED_AUDIO = (
    f"WAV file sample.wav (16000 Hz); talk by Silero VAD, speech from probability 0.5 ({SILERO_VAD.describe()})"
)


def manami(*args: str) -> str:
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


def make_study(folder: Path) -> None:
    """Four simulated participants, a session summary with restarts, and the study's report."""
    for participant in ("P01", "P02", "P03", "P04"):
        manami("experiment", "run", participant, "--simulated", "--steps", "25", "--pause", "0", "--study", str(folder))
    summary = {"restarts": {"audio": 2, "learner": 1, "range": 0}, "senses": {"audio": SENSED_AUDIO}}
    (folder / "P02" / "B-q" / "session-summary.json").write_text(json.dumps(summary))
    out = folder / "report.html"
    assert f"wrote {out}" in manami("report", str(folder))


@pytest.fixture(scope="module")
def study(tmp_path_factory) -> Path:
    # one study for the run: the module's tests read it, and those on another xdist worker do too
    return built_once(tmp_path_factory, "report-study", make_study)


@pytest.fixture(scope="module")
def report(study: Path) -> Path:
    return study / "report.html"


def test_the_report_holds_the_design_participants_welch_table_and_health(study: Path, report: Path) -> None:
    html = report.read_text()
    assert "<script" not in html and "http://" not in html and "https://" not in html  # nothing fetched
    images = re.findall(r'<img id="([^"]+)"[^>]* src="data:image/png;base64,', html)
    assert images == ["fig-questionnaire", "fig7", "fig8"]
    for participant in ("P01", "P02", "P03", "P04"):
        assert f"<td>{participant}</td>" in html
    # the design: P01 meets A first (AB), P02 B first (BA)
    assert re.search(r"<td>P01</td><td>AB</td>\s*<td>A</td><td>frac</td><td>\d+</td><td>25 steps</td>", html)
    assert re.search(r"<td>P02</td><td>BA</td>\s*<td>B</td><td>q</td>", html)
    interest = analyze(study_answers(study))[0].test
    row = f"<td>interest</td><td>{interest.mean_a:.2f} ± {interest.sd_a:.2f} (4)</td>"
    assert row in html and f"<td>{interest.cohens_d:.2f}</td>" in html
    assert "<td>P02</td><td>B</td><td>q</td><td>25</td>" in html
    assert "audio 2, learner 1" in html and "not recorded" in html
    # which detector the part on the robot heard talk with, and its model's hash
    assert f"<td>P02</td><td>B</td><td>audio</td><td>{SENSED_AUDIO}</td>" in unescape(html)
    assert '"alpha": 0.9' in unescape(html)  # the config's learner parameters (Table 1)


def test_every_figure_loads_in_chromium_and_the_printed_pdf_has_drawn_pages(report: Path, tmp_path) -> None:
    from matplotlib.image import imread
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        context = playwright.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=CHROMIUM, headless=True, args=FLAGS
        )
        try:
            page = context.new_page()
            page.goto(report.as_uri())
            page.wait_for_load_state("load")
            figures = page.eval_on_selector_all(
                "img", "images => images.map(i => [i.id, i.complete, i.naturalWidth, i.naturalHeight])"
            )
            pdf = tmp_path / "report.pdf"
            page.pdf(path=str(pdf), format="A4", print_background=True)
        finally:
            context.close()
    assert [f[0] for f in figures] == ["fig-questionnaire", "fig7", "fig8"]
    assert all(complete and width > 0 and height > 0 for _, complete, width, height in figures), figures
    assert pdf.read_bytes().startswith(b"%PDF")
    subprocess.run(["pdftoppm", "-png", "-r", "40", str(pdf), str(tmp_path / "page")], check=True, timeout=120)
    pages = sorted(tmp_path.glob("page-*.png"))
    assert len(pages) >= 2
    for page_file in pages:
        pixels = imread(page_file)
        assert pixels.shape[0] > 100 and pixels.std() > 0.01, page_file  # not a blank page


def test_a_folder_without_sessions_is_refused_naming_it(tmp_path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "services.cli", "report", str(tmp_path)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert result.returncode == 2 and str(tmp_path) in result.stderr and "session.json" in result.stderr


@pytest.mark.process
def test_the_config_the_report_shows_has_its_console_token_redacted(study: Path, tmp_path) -> None:
    token = "0badc0ffee" * 3
    config = tmp_path / "manami.toml"
    config.write_text(f'robot = "r-report"\n[web]\ntoken = "{token}"\n')
    out = tmp_path / "report.html"
    assert f"wrote {out}" in manami("report", str(study), "--config", str(config), "--out", str(out))
    html = unescape(out.read_text())
    assert token not in html
    assert '"token": "(redacted)"' in html and '"robot": "r-report"' in html
