"""Headless Chromium for the console's browser test and its latency measurement.

Debian's ``chromium`` and ``chromium-driver`` (``apt-get install chromium
chromium-driver``), driven by Selenium through the driver's own path, so that
selenium-manager never looks for (or downloads) a browser.
"""

from __future__ import annotations

import shutil

__all__ = ["find_chromium", "headless_chromium"]


def find_chromium() -> tuple[str, str] | None:
    """``(chromium, chromedriver)`` paths on ``PATH``, None when either is missing."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (browser, driver) if browser and driver else None


def headless_chromium(width: int = 1400, height: int = 1000):
    """A Selenium ``webdriver.Chrome`` on headless Chromium (``--no-sandbox``: CI runs as root),
    window ``width`` x ``height`` px. Raises RuntimeError when Chromium is not installed."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    found = find_chromium()
    if found is None:
        raise RuntimeError("chromium and chromedriver not found: apt-get install chromium chromium-driver")
    options = webdriver.ChromeOptions()
    options.binary_location = found[0]
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                f"--window-size={width},{height}"):
        options.add_argument(arg)
    return webdriver.Chrome(service=Service(found[1]), options=options)
