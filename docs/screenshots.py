"""Regenerate the README's screenshots of the labeling app (docs/images/*.png).

Starts ``alignpref serve`` on a temporary database, creates a feeding session and a text
session (the ``shp`` domain on the Stack Exchange data shipped in the package, as
``configs/shp-stackexchange.toml`` names it) on the operator page, answers a few queries, and
photographs the annotator and operator pages with Playwright in Debian's Chromium::

    python docs/screenshots.py     # from any directory: nothing outside the repository is read

Needs the web, feeding and nlp extras, the test extra (Playwright), ``/usr/bin/chromium`` and
OSMesa or EGL for the robot's animations on the feeding page (Debian: ``libosmesa6``).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from playwright.sync_api import Page, expect, sync_playwright

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"
TOKEN = "screenshot-operator-token"
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
TEXT_DOMAIN = "shp"
ANIMATION_PHOTO_DELAY_MS = 2400
"""How long after the animations start the feeding page is photographed: the arm is on its way, its trail drawn."""


def create_session(page: Page, base: str, name: str, domain: str, policy: str, budget: int, annotators: str) -> str:
    """Create a session on the operator page; return the first annotator's link."""
    page.goto(f"{base}/operator")
    page.fill("input[name=name]", name)
    page.select_option("select[name=domain]", domain)
    page.select_option("select[name=policy]", policy)
    page.fill("input[name=budget]", str(budget))
    page.fill("textarea[name=annotators]", annotators)
    page.click("text=Create session and links")
    return page.locator("code.link-url").first.inner_text()


def main() -> None:
    IMAGES.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as folder:
        env = dict(
            os.environ,
            ALIGNPREF_OPERATOR_TOKEN=TOKEN,
            ALIGNPREF_SHP_CONFIG=str(ROOT / "configs" / "shp-stackexchange.toml"),
        )
        command = [
            str(Path(sys.executable).with_name("alignpref")),
            "serve",
            "--port",
            "0",
            "--db",
            f"{folder}/labels.sqlite",
            "--domain",
            "feeding",
            "--domain",
            TEXT_DOMAIN,
        ]
        server = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, text=True, cwd=ROOT)
        try:
            assert server.stdout is not None
            base = re.search(r"on (http://\S+) from", server.stdout.readline()).group(1)  # type: ignore[union-attr]
            with sync_playwright() as playwright:
                browser = playwright.chromium.launch(executable_path="/usr/bin/chromium", args=CHROMIUM_FLAGS)
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                page.goto(f"{base}/operator/login?token={TOKEN}")
                feeding = create_session(page, base, "feeding-pilot", "feeding", "loglikelihood", 20, "ada\nbo")
                text = create_session(page, base, "comments-pilot", TEXT_DOMAIN, "mutual_information", 6, "cy")
                page.goto(feeding)
                # Seven answers; the last one is undone and given again (the operator page shows the undo).
                for key, number in zip("1212112u1", [2, 3, 4, 5, 6, 7, 8, 7, 8], strict=True):
                    page.keyboard.press(key)
                    expect(page.locator(".progress")).to_contain_text(f"Query {number} of 20")
                    page.wait_for_load_state()  # the keyboard script of the new page has run
                page.locator("img.trajectories").evaluate("image => image.decode()")
                # The robot's animations (rendered on first view), photographed mid-motion.
                expect(page.locator(".animations")).to_have_attribute("data-plays", "1", timeout=600_000)
                page.wait_for_timeout(ANIMATION_PHOTO_DELAY_MS)
                page.screenshot(path=str(IMAGES / "annotator-feeding.png"), full_page=True)
                page.goto(text)
                page.wait_for_load_state()
                page.keyboard.press("1")
                expect(page.locator(".progress")).to_contain_text("Query 2 of 6")
                page.screenshot(path=str(IMAGES / "annotator-text.png"), full_page=True)
                page.goto(f"{base}/operator")
                page.click("text=feeding-pilot")
                page.screenshot(path=str(IMAGES / "operator-session.png"), full_page=True)
                browser.close()
        finally:
            server.kill()
            server.wait()


if __name__ == "__main__":
    main()
