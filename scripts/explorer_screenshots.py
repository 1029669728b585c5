"""Screenshots of the explorer page for the docs: ``docs/explorer-k2.png``, ``-k3.png``.

Usage: python scripts/explorer_screenshots.py RUN_K2 RUN_K3 [--front-k2 FILE] [--front-k3 FILE]

Serves each run with ``gpbppo.explorer.app.create_app`` on a free local port, opens it in
Debian's chromium (Playwright, headless), picks a preference and saves the page mid-episode.
"""

from __future__ import annotations

import argparse
import shutil
import socket
import threading
import time

import uvicorn
from playwright.sync_api import sync_playwright

from gpbppo.explorer.app import create_app
from gpbppo.policy import load_policy


def serve(app):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error"))
    threading.Thread(target=server.run, daemon=True).start()
    while not server.started:
        time.sleep(0.05)
    return server, f"http://127.0.0.1:{port}/"


def shoot(run, front, out, k):
    server, url = serve(create_app(load_policy(run), run, front))
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=shutil.which("chromium"), headless=True, args=["--no-sandbox"]
        )
        page = browser.new_page(viewport={"width": 1280, "height": 780})
        page.goto(url)
        page.wait_for_function("Number(document.body.dataset.episode || 0) > 0", timeout=120000)
        if k == 2:
            page.locator("#pref-slider").fill("30")  # w = [0.3, 0.7]
        else:
            box = page.locator("#simplex").bounding_box()
            page.mouse.click(box["x"] + box["width"] * 0.62, box["y"] + box["height"] * 0.62)
        page.wait_for_function("Number(document.body.dataset.episode) > 1", timeout=120000)
        page.click("#play")  # pause, then show step 18
        page.locator("#scrub").fill("18")
        page.screenshot(path=out)
        browser.close()
    server.should_exit = True
    print(f"wrote {out}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_k2")
    parser.add_argument("run_k3")
    parser.add_argument("--front-k2", default=None)
    parser.add_argument("--front-k3", default=None)
    args = parser.parse_args()
    shoot(args.run_k2, args.front_k2, "docs/explorer-k2.png", 2)
    shoot(args.run_k3, args.front_k3, "docs/explorer-k3.png", 3)


if __name__ == "__main__":
    main()
