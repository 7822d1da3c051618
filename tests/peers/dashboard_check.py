"""Drives the ground station's page in headless Chromium through chromedriver with Selenium
(PyPI), as an operator would: waits for live data and a confirmed target, clicks Authorize,
and waits for the station's answer. Saves a screenshot. Every check raises on failure; the last
line printed is a JSON summary.

usage: dashboard_check.py URL SCREENSHOT.png
"""
import json
import sys

from browser import chromium
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait

url, screenshot = sys.argv[1], sys.argv[2]
driver = chromium()
try:
    driver.get(url)
    wait = WebDriverWait(driver, 40, poll_frequency=0.2)
    text = lambda id: driver.find_element(By.ID, id).text  # noqa: E731
    wait.until(lambda d: text("link") == "live")
    wait.until(lambda d: "Confirmed" in text("target"))
    services = len(driver.find_elements(By.CSS_SELECTOR, "#services tr")) - 1
    # The camera thumbnail has loaded: a decoded image of its natural size.
    wait.until(lambda d: d.execute_script(
        "const i = document.getElementById('thumbnail'); return i.complete && i.naturalWidth;"))
    thumbnail = driver.execute_script(
        "const i = document.getElementById('thumbnail'); return [i.naturalWidth, i.naturalHeight];")
    drawn = {
        "uav": len(driver.find_elements(By.ID, "uav-icon")),
        "target": len(driver.find_elements(By.ID, "target-dot")),
    }
    button = driver.find_element(By.ID, "authorize")
    wait.until(lambda d: button.is_enabled())
    button.click()
    wait.until(lambda d: "authorization sent" in text("operator"))
    summary = {
        "link": text("link"),
        "target": text("target"),
        "planner": text("planner-state"),
        "operator": text("operator"),
        "services": services,
        "thumbnail": thumbnail,
        "drawn": drawn,
    }
    driver.save_screenshot(screenshot)
finally:
    driver.quit()
print(json.dumps(summary), flush=True)
