"""The manual builds as a site (mkdocs.yml, docs/): `mkdocs build --strict` refuses a page outside the nav,
a link to a missing page or anchor and a docstring the API reference cannot read, so `make test` runs it
here (`make docs` builds the same site into site/). The build fetches nothing, and the site works offline:
its search index is built in, and no page's HTML loads a font, script, stylesheet or picture from elsewhere.
(The one thing a reader's browser fetches when online is Mermaid, which the theme's script loads to draw
docs/dataflow.md's graph; offline the page shows the graph's source instead.)"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def protocol_modules() -> list[str]:
    return sorted(path.stem for path in (ROOT / "protocol").glob("*.py") if path.stem != "__init__")


def test_every_protocol_module_has_its_api_page() -> None:
    nav = (ROOT / "mkdocs.yml").read_text()
    for module in protocol_modules():
        page = DOCS / "api" / f"{module}.md"
        assert page.exists(), (
            f"docs/api/{module}.md is missing: a page with `::: protocol.{module}`, in mkdocs.yml's nav"
        )
        assert f"::: protocol.{module}\n" in page.read_text()
        assert f"api/{module}.md" in nav and f"({module}.md)" in (DOCS / "api" / "index.md").read_text()


@pytest.mark.process
@pytest.mark.slow  # 3-4 s of CPU: 5 s on an idle machine, 10-16 s beside a full suite
def test_the_site_builds_strictly_and_works_offline(tmp_path: Path) -> None:
    site = tmp_path / "site"
    environment = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=environment,
        timeout=100,
    )
    assert done.returncode == 0, done.stderr
    # the search box's index, built with the site: every page, the API reference's objects among them
    index = json.loads((site / "search" / "search_index.json").read_text())
    locations = {entry["location"] for entry in index["docs"]}
    pages = [path.relative_to(DOCS).with_suffix("").as_posix() for path in DOCS.rglob("*.md")]
    for page in pages:
        assert (page.removesuffix("index") if page.endswith("index") else page + "/") in locations, page
    assert len(pages) > 25
    assert "api/messages/#protocol.messages.StepRecord" in locations
    assert "robot/#restarts-and-stops" in locations
    # nothing a reader's browser would fetch from elsewhere: no font, script or stylesheet but the site's own
    for html in site.rglob("*.html"):
        text = html.read_text()
        external = re.findall(r"<(?:script|link|img)[^>]+(?:src|href)=\"(https?:[^\"]+)\"", text)
        assert not external, (html.relative_to(site), external)
        assert "fonts.googleapis" not in text


def test_the_readme_is_a_front_page_whose_links_resolve() -> None:
    readme = (ROOT / "README.md").read_text()
    # the manual lives in docs/: a new section goes to its page there (mkdocs.yml's nav), not here
    assert len(readme.splitlines()) <= 250
    assert (
        "```sh\nmake demo   # sets everything up, then runs the robot with a simulated participant\n"
        "make test   # sets everything up, lints (ruff) and type-checks (mypy: make lint), then runs all tests\n```"
    ) in readme
    targets = re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", readme)
    assert len(targets) > 15
    for target in targets:
        assert (ROOT / target).exists(), f"README.md links to {target}, which is not there"
    nav = (ROOT / "mkdocs.yml").read_text()
    for page in {t.removeprefix("docs/") for t in targets if t.startswith("docs/") and t.endswith(".md")}:
        assert f": {page}\n" in nav, f"{page} is linked from the README but not in mkdocs.yml's nav"
