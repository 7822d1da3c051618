"""Drives the ground station's page in headless Chromium (Selenium from PyPI) for a station
with several vehicles: the vehicle list names them all, choosing one shows that vehicle's live
health, and a vehicle that is off shows as unreachable. Every check raises on failure; the last
line printed is a JSON summary.

usage: fleet_page_check.py URL VEHICLE OFF_VEHICLE
"""
import json
import sys

from browser import chromium
from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import Select, WebDriverWait

url, vehicle, off = sys.argv[1], sys.argv[2], sys.argv[3]
driver = chromium()
try:
    driver.get(url)
    wait = WebDriverWait(driver, 30, poll_frequency=0.2)
    text = lambda id: driver.find_element(By.ID, id).text  # noqa: E731
    select = lambda: Select(driver.find_element(By.ID, "vehicle"))  # noqa: E731
    wait.until(lambda d: len(select().options) == 3)
    listed = [o.get_attribute("value") for o in select().options]
    select().select_by_value(vehicle)
    wait.until(lambda d: f"vehicle={vehicle}" in d.current_url)
    wait.until(lambda d: text("link") == "live" and "gateway" in text("services"))
    abort_all = driver.find_element(By.ID, "abort-all").is_displayed()
    select().select_by_value(off)
    wait.until(lambda d: text("link") == "unreachable")
    summary = {
        "listed": listed,
        "chosen_link": "live",
        "off_link": text("link"),
        "off_services": len(driver.find_elements(By.CSS_SELECTOR, "#services tr")) - 1,
        "abort_all_shown": abort_all,
    }
finally:
    driver.quit()
print(json.dumps(summary), flush=True)
