"""The operator console: its rules without a browser (one answer per step, the token, the Host, bounded
bodies, a read-only second page), then the page itself driven in headless Chromium (Debian's chromium and
chromium-driver, which `.ci/run` installs) against the sim cell and the replay example with the Robotiq
emulator. With TARGO_SCREENSHOTS=DIR the browser tests save each step's screenshot there (docs/operator.md)."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest
from conftest import REPO, TARGO

from targo.drivers.emulators import free_port
from targo.protocols.console import ConsoleError, ConsoleState, Step, checked_answer, new_token
from targo.protocols.console_server import ConsoleServer

EXAMPLES = REPO / "examples"
CLIENT_A, CLIENT_B = "a" * 16, "b" * 16


# ------------------------------------------------------------------ the rules, without a browser
def test_answers_are_checked_against_their_step_and_the_frame():
    prompt = Step(1, "prompt", {"width": 640, "height": 480})
    assert checked_answer(prompt, {"point": [639, 0]}) == {"point": [639, 0]}
    assert checked_answer(prompt, {"box": [10, 10, 50, 60]}) == {"box": [10, 10, 50, 60]}
    for bad, why in (
        ({"point": [640, 10]}, r"x must be a whole number in \[0, 639\]"),
        ({"point": [1.5, 2]}, "whole number"),
        ({"point": [True, 2]}, "whole number"),
        ({"box": [50, 10, 10, 60]}, "x1 > x0"),
        ({"line": [1, 2]}, "a point or a box"),
        ([1, 2], "JSON object"),
    ):
        with pytest.raises(ConsoleError, match=why):
            checked_answer(prompt, bad)
    go = Step(2, "go", {"choices": ["go", "stop"]})
    with pytest.raises(ConsoleError, match="one of go, stop"):
        checked_answer(go, {"choice": "GO!"})
    judge = Step(3, "judge", {"choices": ["success", "failure"], "reasons": ["dropped", "other"]})
    assert checked_answer(judge, {"choice": "failure", "reason": "dropped"}) == {
        "choice": "failure",
        "reason": "dropped",
    }
    with pytest.raises(ConsoleError, match="reason"):
        checked_answer(judge, {"choice": "failure", "reason": "x" * 500})
    setup = Step(4, "setup", {})
    assert checked_answer(setup, {"objects": [" can ", ""], "target": ""}) == {"objects": ["can"], "target": "target"}
    with pytest.raises(ConsoleError, match="at most 40"):
        checked_answer(setup, {"objects": ["x"] * 41})


def test_one_answer_per_step_from_the_controlling_page_only():
    state = ConsoleState(lease_s=0.3)
    got = {}
    t = threading.Thread(target=lambda: got.update(a=state.ask("go", {"choices": ["go", "stop"]})))
    t.start()
    while state.step is None:
        time.sleep(0.01)
    step = state.step.id
    assert state.view(CLIENT_A)["role"] == "controller"
    assert state.view(CLIENT_B)["role"] == "viewer"  # a second page reads only
    with pytest.raises(ConsoleError, match="read-only"):
        state.answer(CLIENT_B, step, {"choice": "go"})
    with pytest.raises(ConsoleError, match="step is over"):
        state.answer(CLIENT_A, step + 1, {"choice": "go"})
    assert state.answer(CLIENT_A, step, {"choice": "stop"}) == {"choice": "stop"}
    with pytest.raises(ConsoleError, match="step is over|answered already"):
        state.answer(CLIENT_A, step, {"choice": "go"})
    t.join(2)
    assert got["a"] == {"choice": "stop"}
    time.sleep(0.35)  # the controller silent past its lease (a closed tab): another page may take over
    assert state.view(CLIENT_B)["role"] == "controller" and state.view(CLIENT_A)["role"] == "viewer"


def _request(url: str, data: bytes | None = None, headers: dict | None = None) -> tuple[int, str]:
    req = urllib.request.Request(url, data=data, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


def test_the_server_wants_its_token_its_host_and_small_json_answers():
    state = ConsoleState()
    token = new_token()
    server = ConsoleServer(state, token, "127.0.0.1", 0)
    url = server.start()
    base = url.split("/?")[0]
    try:
        assert _request(url)[0] == 200
        assert _request(base + "/")[0] == 403 and _request(base + "/?token=wrong")[0] == 403
        ok = {"X-Targo-Token": token}
        assert _request(f"{base}/api/state?client={CLIENT_A}")[0] == 403  # no token header
        code, body = _request(f"{base}/api/state?client={CLIENT_A}", headers=ok)
        assert code == 200 and json.loads(body)["role"] == "controller"
        assert _request(f"{base}/api/state?client={CLIENT_A}", headers={**ok, "Host": "evil.example:80"})[0] == 403
        post = {**ok, "Content-Type": "application/json"}
        assert _request(base + "/api/answer", b"{}", {**ok, "Content-Type": "text/plain"})[0] == 415
        assert _request(base + "/api/answer", b"x" * 9000, post)[0] == 413
        assert _request(base + "/api/answer", b"not json", post)[0] == 400
        code, body = _request(base + "/api/answer", json.dumps({"client": CLIENT_A, "step": 1}).encode(), post)
        assert code == 409 and "step is over" in body  # nothing is being asked
        assert _request(base + "/static/../../etc/passwd")[0] == 404
        # the viewer opens only a recording the protocol lists, never a path the page names
        code, body = _request(base + "/api/view", json.dumps({"trial": "/etc/passwd"}).encode(), post)
        assert code == 404 and "no recording of that trial" in body
        assert _request(base + "/api/view", b"[" * 9000, post)[0] == 413
        _, page = _request(url)
        assert "cdn" not in page.lower() and "/static/console.js" in page
    finally:
        server.stop(linger_s=0)
    with pytest.raises(Exception, match="IP address"):
        ConsoleServer(state, token, "my laptop", 0)
    # on every interface the address a page uses is not known: any Host, the token still wanted
    wide = ConsoleServer(ConsoleState(), token, "0.0.0.0", 0)
    wide.start()
    try:
        base = f"http://127.0.0.1:{wide.port}"
        assert _request(f"{base}/?token={token}", headers={"Host": f"192.0.2.7:{wide.port}"})[0] == 200
        assert _request(f"{base}/", headers={"Host": f"192.0.2.7:{wide.port}"})[0] == 403
    finally:
        wide.stop(linger_s=0)


# ------------------------------------------------------------------ the page in a real browser
def _browser_paths() -> tuple[str, str] | None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (chromium, driver) if chromium and driver else None


@pytest.fixture
def browser():
    paths = _browser_paths()
    if paths is None:
        pytest.skip("no chromium and chromedriver here (.ci/run installs Debian's chromium and chromium-driver)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = paths[0]
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--window-size=1400,1000",
    ):
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(paths[1]), options=options)
    driver.set_page_load_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()


def _shot(driver, name: str) -> None:
    folder = os.environ.get("TARGO_SCREENSHOTS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(Path(folder) / f"{name}.png"))


def _wait_step(driver, kind: str, timeout: float = 120.0):
    from selenium.webdriver.common.by import By

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        box = driver.find_element(By.ID, "step")
        if box.get_attribute("data-kind") == kind:
            return box
        time.sleep(0.2)
    raise AssertionError(f"the console never showed the {kind} step (it shows {box.get_attribute('data-kind')!r})")


def _click_at(driver, img, x: int, y: int, width: int = 640, height: int = 480) -> None:
    """A real mouse click on the frame at pixel (x, y) of the image."""
    from selenium.webdriver.common.action_chains import ActionChains

    r = img.rect
    dx, dy = (x + 0.5) * r["width"] / width - r["width"] / 2, (y + 0.5) * r["height"] / height - r["height"] / 2
    ActionChains(driver).move_to_element_with_offset(img, int(round(dx)), int(round(dy))).click().perform()


def _press(driver, choice: str, timeout: float = 10.0) -> None:
    """Click the step's button for `choice` once the page has drawn it (and enabled it)."""
    from selenium.webdriver.common.by import By

    css = f'#step button[data-choice="{choice}"]'
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = driver.find_elements(By.CSS_SELECTOR, css)
        if found and found[0].is_enabled():
            found[0].click()
            return
        time.sleep(0.05)
    raise AssertionError(f"the page never offered {choice!r}")


def _start(args: list, tmp_path: Path, env=None) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen(
        [*TARGO, "run-trial", "--operator", "web", "--port", "0", "--logs", tmp_path / "logs", *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    line = proc.stdout.readline()
    m = re.search(r"operator console: (http://127\.0\.0\.1:\d+/\?token=\S+)", line)
    assert m, line + proc.stdout.read()
    return proc, m.group(1)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_the_console_runs_a_sim_trial_a_stop_and_survives_a_reload(browser, tmp_path):
    """The sim cell: the simulator sets the scene; the page shows the frame, a click on the target brings the
    mask back with its score and estimate, a reload at the go step resumes there, a second tab is
    read-only, and Stop records the trial as stopped by the operator, with nothing moved to the grasp."""
    from selenium.webdriver.common.by import By

    proc, url = _start(["--level", "easy", "--seed", "3", "--protocol", "web", "--no-record"], tmp_path)
    try:
        browser.get(url)
        box = _wait_step(browser, "prompt")
        hint = box.find_element(By.ID, "sim-click")
        _shot(browser, "1-prompt")
        _click_at(
            browser,
            box.find_element(By.ID, "frame"),
            int(hint.get_attribute("data-x")),
            int(hint.get_attribute("data-y")),
        )
        box = _wait_step(browser, "mask")
        info = box.find_element(By.ID, "mask-info").text
        assert "mask:" in info and "estimated OL" in info and "the level 0.0-0.3" in info, info
        _shot(browser, "2-mask")
        _press(browser, "accept")
        box = _wait_step(browser, "go")
        assert "grasp: score" in box.find_element(By.ID, "grasp-info").text
        _shot(browser, "3-go")
        browser.get("about:blank")  # the page gone: nothing answers for the operator, the run waits
        time.sleep(1.5)
        assert proc.poll() is None and not _rows(tmp_path / "logs" / "web" / "trials.csv")
        browser.get(url)  # the same tab again: it resumes at the current step, still answering
        box = _wait_step(browser, "go")
        browser.refresh()  # and a reload the same
        box = _wait_step(browser, "go")
        assert browser.find_element(By.ID, "role").text == "you answer"
        first = browser.current_window_handle
        browser.switch_to.new_window("tab")  # a second page: read-only, its buttons disabled
        browser.get(url)
        box = _wait_step(browser, "go")
        time.sleep(0.7)
        assert "read-only" in browser.find_element(By.ID, "role").text
        assert not box.find_element(By.CSS_SELECTOR, 'button[data-choice="go"]').is_enabled()
        browser.close()
        browser.switch_to.window(first)
        _press(browser, "stop")
        assert proc.wait(120) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    (row,) = _rows(tmp_path / "logs" / "web" / "trials.csv")
    assert row["outcome"] == "aborted" and row["failure_reason"] == "stopped by the operator", row
    assert row["gripper_object"] == "" and row["grasp_width"] != ""  # planned, never closed


@pytest.fixture
def emulator():
    port = free_port()
    emu = subprocess.Popen(
        [*TARGO, "drivers", "emulate", "robotiq-2f", "--port", str(port), "--object-at", "0.03"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert "serving robotiq-2f" in emu.stdout.readline()
        yield port
    finally:
        emu.terminate()
        emu.wait(10)


def _open_in_rerun(browser, trial: str) -> None:
    """The page's button opens the trial's recording in rerun's web viewer (served locally), which answers."""
    from selenium.webdriver.common.by import By

    first = browser.current_window_handle
    browser.find_element(By.CSS_SELECTOR, f'button.open[data-trial="{trial}"]').click()
    deadline = time.monotonic() + 30
    link = browser.find_element(By.ID, "viewer-link")
    # The link is set when the console's /api/view answers; until then it is empty or names an earlier trial.
    while time.monotonic() < deadline and not (
        trial in (link.get_attribute("textContent") or "") and "?url=" in (link.get_attribute("href") or "")
    ):
        time.sleep(0.2)
    viewer = link.get_attribute("href") or ""
    assert "?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A" in viewer, viewer
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(viewer.split("?")[0], timeout=2) as r:
                if r.status == 200 and b"rerun" in r.read().lower():
                    break
        except OSError:
            time.sleep(0.5)
    else:
        raise AssertionError(f"rerun's web viewer never answered at {viewer}")
    browser.switch_to.window(first)


def test_the_console_runs_the_replay_example_from_set_up_to_the_verdict(browser, tmp_path, emulator, rerun_env):
    """The replay example with the Robotiq emulator (the rehearsal arm moves nothing): the person names the scene, clicks the
    example's target, accepts the mask, presses go, sees the gripper's object detection and judges; the row
    and the recording are there and the page lists the trial with its rerun commands."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    scene = json.loads((EXAMPLES / "replay-0.7" / "scene.json").read_text())
    text = (EXAMPLES / "replay-0.7.toml").read_text()
    cfg = tmp_path / "replay-0.7.toml"
    cfg.write_text(
        text.replace("port = 5020", f"port = {emulator}").replace('"replay-0.7/', f'"{EXAMPLES}/replay-0.7/')
    )
    proc, url = _start(["--cell", str(cfg), "--protocol", "rehearsal", "--trials", "2"], tmp_path, env=rerun_env)
    try:
        proc.stdin.write("yes\n")  # the terminal's motion question of a real cell
        proc.stdin.flush()
        browser.get(url)
        box = _wait_step(browser, "setup")
        for name in scene["objects"]:
            box.find_element(By.CSS_SELECTOR, f'input[value="{name}"]').click()
        box.find_element(By.ID, "target").send_keys(scene["target"])
        _shot(browser, "0-setup")
        _press(browser, "done")
        box = _wait_step(browser, "prompt")
        _click_at(browser, box.find_element(By.ID, "frame"), *scene["click"])
        box = _wait_step(browser, "mask")
        _press(browser, "accept")
        _wait_step(browser, "go")
        _press(browser, "go")
        box = _wait_step(browser, "judge")
        detected = box.find_element(By.ID, "object-detected").text
        assert detected.startswith("The gripper detects an object: yes"), detected  # the emulator's --object-at
        _shot(browser, "4-judge")
        Select(box.find_element(By.ID, "reason")).select_by_value("dropped")
        _press(browser, "failure")
        _wait_step(browser, "setup")  # the second trial; the first is listed with its recording
        summary = browser.find_element(By.ID, "summary").text
        assert "rerun --web-viewer" in summary and "rehearsal-0001 can: failure (dropped)" in summary, summary
        _shot(browser, "5-protocol")
        _open_in_rerun(browser, "rehearsal-0001")
        proc.send_signal(signal.SIGINT)  # the run stops at the second trial's set-up, which it records
        assert proc.wait(120) == 130, proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
    row, second = _rows(tmp_path / "logs" / "rehearsal" / "trials.csv")
    assert second["outcome"] == "aborted" and second["failure_reason"] == "interrupted", second
    assert row["outcome"] == "failure" and row["failure_reason"] == "dropped", row
    assert row["gripper_object"] == "yes" and row["target"] == scene["target"]
    assert (tmp_path / "logs" / "rehearsal" / row["recording"]).stat().st_size > 10_000


def test_the_terminal_asks_the_same_go_or_stop_after_printing_the_review():
    import numpy as np

    from targo.protocols.terminal_operator import TerminalOperator
    from targo.protocols.trial import GraspReview

    review = GraspReview(
        0.93, 5120, 0.64, (0.6, 0.9), 0.81, 0.052, "targo-net", "", (("approach", (0.4, 0.0, 0.1)),), np.eye(4)
    )
    for answer, go in (("y", True), ("yes", True), ("", False), ("n", False), ("go", False)):
        said: list[str] = []
        person = TerminalOperator(ask=lambda q, a=answer: a, say=said.append)
        assert person.confirm_grasp(None, review) is go
        assert said[0] == "mask: 5120 px, score 0.93; estimated OL 0.64 (level 0.6-0.9)"
        assert said[1].startswith("grasp: score 0.81, width 5.2 cm, planner targo-net")
        assert said[2] == "motion: approach [0.40, 0.00, 0.10], then home"


def test_the_cell_names_its_operator_and_a_wrong_one_is_one_line(tmp_path):
    from targo.core.errors import ConfigError
    from targo.protocols.cell_config import load_config

    cfg = tmp_path / "cell.toml"
    cfg.write_text('[operator]\ntype = "web"\nport = 0\n')
    o = load_config(cfg).operator
    assert (o.type, o.port, o.bind) == ("web", 0, "127.0.0.1")
    assert load_config(None).operator.type == "terminal"
    cfg.write_text('[operator]\ntype = "browser"\n')
    with pytest.raises(ConfigError, match=r"\[operator\] type"):
        load_config(cfg)
    cfg.write_text("[operator]\nport = 70000\n")
    with pytest.raises(ConfigError, match="port"):
        load_config(cfg)
    p = subprocess.run([*TARGO, "run-trial", "--operator", "phone"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "--operator 'phone': terminal or web" in p.stderr and "Traceback" not in p.stderr
