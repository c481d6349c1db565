"""Debian's headless Chromium driven by Selenium through Debian's chromedriver: the browser of the UI's tests, its
screenshots (docs/screenshots/take.py) and `swimopt bench explorer`. Selenium is a test dependency
(`pip install -e '.[test]'`); the browser comes from the system (`apt-get install chromium chromium-driver`), since a
test tool's own browser download fails on machines without internet access."""
from __future__ import annotations

from pathlib import Path

from swimopt.solver.errors import ConfigError

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")
HAVE_BROWSER = CHROMIUM.exists() and CHROMEDRIVER.exists()


def chromium(window: tuple[int, int] = (1400, 1000), downloads: Path | None = None):
    """Headless Chromium (software WebGL) as a Selenium WebDriver; the caller quits it."""
    if not HAVE_BROWSER:
        raise ConfigError("browser", str(CHROMIUM), f"needs Debian's chromium and chromedriver at {CHROMIUM} and "
                          f"{CHROMEDRIVER} (apt-get install chromium chromium-driver)")
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        raise ConfigError("browser", "selenium", "is not installed (pip install -e '.[test]')") from None

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader", "--disable-dev-shm-usage", "--hide-scrollbars",
                "--disable-background-networking", "--disable-component-update", "--no-first-run",
                f"--window-size={window[0]},{window[1]}"):
        options.add_argument(arg)
    if downloads is not None:
        options.add_experimental_option("prefs", {"download.default_directory": str(downloads),
                                                  "download.prompt_for_download": False})
    driver = webdriver.Chrome(options=options, service=Service(str(CHROMEDRIVER)))
    driver.set_window_size(*window)
    return driver
