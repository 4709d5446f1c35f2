"""The operator console's latency as a person meets it, in headless Chromium against the sim cell: the page's
first paint, and the time from a click on the target to the mask drawn back (region-grow, with the page's
own polling), over several trials; then SAM's CPU time for one prompt on the same frame size (the ViT-B
image encoder and the mask decoder, built without weights: the same arithmetic as with the published
ones, which this machine cannot download). Prints JSON.

    python benchmarks/console_latency.py [--trials 3] [--seed 3] [--sam vit_b]
"""

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TARGO = [sys.executable, "-m", "targo"]


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium") or "chromium"
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--window-size=1400,1000",
    ):
        options.add_argument(flag)
    return webdriver.Chrome(service=Service(shutil.which("chromedriver") or "chromedriver"), options=options)


def wait_kind(driver, kinds, timeout: float = 120.0) -> tuple[str, float]:
    """(the step kind shown, when) once one of `kinds` is on the page."""
    from selenium.webdriver.common.by import By

    kinds = (kinds,) if isinstance(kinds, str) else kinds
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        kind = driver.find_element(By.ID, "step").get_attribute("data-kind")
        if kind in kinds:
            return kind, time.monotonic()
        time.sleep(0.01)
    raise RuntimeError(f"none of the steps {kinds}")


def console_trials(trials: int, seed: int) -> dict:
    logs = Path(tempfile.mkdtemp(prefix="targo-console-"))
    command = ["run-trial", "--operator", "web", "--port", "0", "--level", "easy", "--seed", str(seed)]
    command += ["--trials", str(trials), "--logs", str(logs), "--no-record"]
    proc = subprocess.Popen([*TARGO, *command], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    url = re.search(r"(http://\S+)", proc.stdout.readline()).group(1)
    driver = browser()
    paints, masks = [], []
    try:
        driver.get(url)
        paint = driver.execute_script(
            "return performance.getEntriesByName('first-contentful-paint').map(e => e.startTime)[0] || null"
        )
        paints.append(paint)
        while len(masks) < trials:
            masks.append(_click_to_mask(driver))
            if len(masks) == trials:
                break
            _stop_at_go(driver)
        proc.kill()  # the last trial waits at its go step: the measurements are taken
    except RuntimeError:
        proc.kill()
        print(proc.stdout.read()[-2000:], file=sys.stderr)  # the run's own lines say where it stopped
        raise
    finally:
        driver.quit()
        if proc.poll() is None:
            proc.kill()
        shutil.rmtree(logs, ignore_errors=True)
    return {
        "first_contentful_paint_ms": paints,
        "click_to_mask_s": [round(m, 3) for m in masks],
        "click_to_mask_s_max": round(max(masks), 3),
    }


def _click_to_mask(driver) -> float:
    """Click the sim's target on the prompt step; seconds until the mask step shows (then accept it)."""
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    wait_kind(driver, "prompt")
    time.sleep(0.3)  # the page's image loaded
    box = driver.find_element(By.ID, "step")
    hint = box.find_element(By.ID, "sim-click")
    img = box.find_element(By.ID, "frame")
    x, y = int(hint.get_attribute("data-x")), int(hint.get_attribute("data-y"))
    r = img.rect
    dx, dy = (x + 0.5) * r["width"] / 640 - r["width"] / 2, (y + 0.5) * r["height"] / 480 - r["height"] / 2
    t0 = time.monotonic()
    ActionChains(driver).move_to_element_with_offset(img, int(dx), int(dy)).click().perform()
    seconds = wait_kind(driver, "mask")[1] - t0
    driver.find_element(By.CSS_SELECTOR, 'button[data-choice="accept"]').click()
    return seconds


def _stop_at_go(driver) -> None:
    """Stop the trial at its go step (a trial without a grasp goes on to the next prompt by itself)."""
    from selenium.webdriver.common.by import By

    kind, _ = wait_kind(driver, ("go", "prompt"))
    if kind != "go":
        return
    stop = 'button[data-choice="stop"]'
    deadline = time.monotonic() + 10
    while not driver.find_elements(By.CSS_SELECTOR, stop) and time.monotonic() < deadline:
        time.sleep(0.05)
    if not driver.find_elements(By.CSS_SELECTOR, stop):
        raise RuntimeError("the go step drew no Stop button")
    driver.find_element(By.CSS_SELECTOR, stop).click()


def sam_cpu_time(model: str, runs: int = 2) -> dict:
    import numpy as np
    import torch

    from targo.models.perception.sam import _torchvision_shim

    _torchvision_shim()
    from segment_anything import SamPredictor, sam_model_registry

    torch.set_num_threads(os.cpu_count() or 1)
    sam = sam_model_registry[model](checkpoint=None).eval()
    predictor = SamPredictor(sam)
    image = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)
    times = []
    for _ in range(runs):
        t = time.process_time(), time.perf_counter()
        with torch.no_grad():
            predictor.set_image(image)
            predictor.predict(point_coords=np.array([[320, 240]]), point_labels=np.array([1]), multimask_output=True)
        times.append((time.process_time() - t[0], time.perf_counter() - t[1]))
    return {
        "model": model,
        "cpu_s": [round(c, 2) for c, _ in times],
        "wall_s": [round(w, 2) for _, w in times],
        "threads": torch.get_num_threads(),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--sam", default="vit_b")
    a = ap.parse_args()
    out = {"benchmark": "console_latency", "trials": a.trials, "seed": a.seed, **console_trials(a.trials, a.seed)}
    out["sam"] = sam_cpu_time(a.sam)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
