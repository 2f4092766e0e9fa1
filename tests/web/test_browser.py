"""The dashboard in a real browser (headless Chromium + chromedriver, Debian's packages; .ci/run installs
them) against `pneud --hal sim` in real time and `pneu-web`: plan sample:cuboid on the page, print it, see
PRINTING and the progress advance, pause and resume, press E-STOP and see ESTOP with the valves centred
in `pneuctl status`. Any JavaScript console error fails the test. Screenshots: out/test-web/."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from pneud_process import REPO

CHROMEDRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SHOTS = REPO / "out" / "test-web"

if not (CHROMIUM and os.path.exists(CHROMEDRIVER)):
    if os.environ.get("CI"):
        raise RuntimeError("CI: chromium and chromium-driver are missing (.ci/run installs them)")
    pytest.skip("headless Chromium not installed (apt-get install chromium chromium-driver)", allow_module_level=True)

webdriver = pytest.importorskip("selenium.webdriver")
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.support.ui import Select, WebDriverWait  # noqa: E402


@pytest.fixture
def browser(tmp_path):
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    # root on a CI machine: no sandbox; no GPU (SwiftShader's software WebGL draws the 3D view); nothing
    # that reaches out of the machine (the page must work offline: its libraries are vendored)
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--enable-unsafe-swiftshader", "--window-size=1600,1200", f"--user-data-dir={tmp_path / 'chrome'}"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    drv.set_page_load_timeout(30)
    yield drv
    drv.quit()


def _console_errors(drv) -> list[str]:
    return [e["message"] for e in drv.get_log("browser") if e["level"] == "SEVERE"]


def _shot(drv, name: str) -> None:
    SHOTS.mkdir(parents=True, exist_ok=True)
    drv.save_screenshot(str(SHOTS / f"{name}.png"))


def _state(drv) -> str:
    return drv.find_element(By.ID, "state").get_attribute("data-state")


def _percent(drv) -> float:
    return float(drv.find_element(By.ID, "progress").get_attribute("data-percent") or 0)


def _confirm(drv, wait) -> None:
    wait.until(lambda d: d.find_element(By.ID, "confirm").get_attribute("open") is not None)
    drv.find_element(By.ID, "confirm-ok").click()


def _pneuctl_status(endpoint: str) -> dict:
    out = subprocess.run([sys.executable, "-m", "pneu.cli.main", "status", "--json", "--endpoint", endpoint],
                         capture_output=True, text=True, timeout=30, cwd=REPO)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_print_pause_resume_estop_in_a_browser(sim_pneud, web, browser, tmp_path):
    w = web(["--runtime-dir", str(tmp_path)])
    try:
        _scenario(browser, w, sim_pneud)
    except Exception:
        _shot(browser, "failed")
        print("pneud log:\n" + sim_pneud.log_text()[-3000:] + "\npneu-web log:\n" + w.log_path.read_text()[-3000:])
        raise


def _scenario(drv, w, sim_pneud):
    wait = WebDriverWait(drv, 60, poll_frequency=0.1)
    drv.get(w.url + "/")
    wait.until(lambda d: _state(d) == "SAFE")
    # live plots: decimated points arrive at the server's rate
    wait.until(lambda d: d.execute_script("return window.__pneu.pts.t_s.length") > 20)
    rate = drv.execute_script("return window.__pneu.session.rate_hz")
    assert 20 <= rate <= 50

    # home first (motion: confirmed), and plan while the rig homes (~40 s of real time on the simulated rig)
    drv.find_element(By.CSS_SELECTOR, 'button[data-cmd="home"]').click()
    _confirm(drv, wait)
    wait.until(lambda d: _state(d) == "HOMING")
    # plan sample:cuboid on the server, with the thesis optimizer (2/1/2 sub-paths, thesis 6.1.3)
    Select(drv.find_element(By.ID, "sample")).select_by_value("cuboid")
    Select(drv.find_element(By.ID, "optimizer")).select_by_value("thesis")
    drv.find_element(By.ID, "plan").click()
    plan = wait.until(lambda d: d.find_element(By.CSS_SELECTOR, '#plans .plan[data-state="ready"]'))
    assert "points" in plan.text and "3 layers" in plan.text
    plan.find_element(By.CSS_SELECTOR, "[data-preview]").click()
    wait.until(lambda d: "preview: cuboid" in d.find_element(By.ID, "pathinfo").text)
    _shot(drv, "1-planned")
    WebDriverWait(drv, 120, poll_frequency=0.2).until(lambda d: _state(d) == "READY")

    # print it: confirmation first
    drv.find_element(By.CSS_SELECTOR, '#plans .plan[data-state="ready"] [data-submit]').click()
    _confirm(drv, wait)
    wait.until(lambda d: _state(d) == "PRINTING")
    p0 = _percent(drv)
    wait.until(lambda d: _percent(d) > p0 + 2.0)
    assert drv.find_element(By.ID, "jobname").text.endswith("cuboid")
    assert drv.find_element(By.ID, "layer").text.endswith("/3")
    # the path view follows the job: some segments are already printed
    wait.until(lambda d: d.execute_script("return window.__pneu.pathJob") is not None
               and d.execute_script("return window.__pneu.doneSeg") >= 0)
    _shot(drv, "2-printing")

    drv.find_element(By.CSS_SELECTOR, 'button[data-cmd="pause"]').click()
    wait.until(lambda d: _state(d) == "PAUSED")
    time.sleep(1.0)  # the pause ramp (motion.pause_ramp_s) has ended: progress holds
    held = _percent(drv)
    time.sleep(1.0)
    assert _percent(drv) == held
    _shot(drv, "3-paused")

    drv.find_element(By.CSS_SELECTOR, 'button[data-cmd="resume"]').click()
    _confirm(drv, wait)
    wait.until(lambda d: _state(d) == "PRINTING")
    wait.until(lambda d: _percent(d) > held + 1.0)

    drv.find_element(By.ID, "estop").click()
    wait.until(lambda d: _state(d) == "ESTOP")
    _shot(drv, "4-estop")
    st = _pneuctl_status(sim_pneud.endpoint)
    assert st["state"] == "ESTOP"
    assert all(abs(v - 5.0) < 0.01 for v in st["valves_v"]), st["valves_v"]  # centred (code 2048)
    # the job ended as failed by the e-stop, and the page's history says so
    wait.until(lambda d: "emergency stop" in d.find_element(By.ID, "history").text)
    errors = _console_errors(drv)
    assert errors == [], errors
