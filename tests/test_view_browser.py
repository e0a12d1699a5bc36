"""The web viewer in a real headless browser (Debian's Chromium driven by Playwright).

Each test starts ``robot-ik`` as a subprocess, waits for the URL it prints on stdout,
opens the page in Chromium (software WebGL through SwiftShader), and reads the pixels of
screenshots: the robot's colour where the robot should be, a different picture after
scrubbing the timeline, and a live teleop page that changes while frames stream. Every
process is stopped in a ``finally``. ``make test`` installs Chromium (``make browser``);
without it, or without Playwright, the tests skip and say why.

Screenshots are kept in pytest's temporary folder (``--basetemp`` to choose it).
"""

from __future__ import annotations

import contextlib
import io
import os
import queue
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from robot_ik.mocap.synthetic import bundled_clip_path

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
WIDTH, HEIGHT = 1000, 700
PANEL_X = 660  # the control panel covers the right of the page from about here [px]
TIMEOUT = 120.0  # [s] for anything to appear on a loaded machine


def _require_browser() -> Any:
    if CHROMIUM is None:
        pytest.skip("Chromium is not installed (make browser, or apt-get install chromium)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    pytest.importorskip("viser", reason="the viewer needs viser (pip install 'robot-ik[view]')")
    return sync_playwright


@dataclass
class Served:
    """A running ``robot-ik`` command that serves a page."""

    proc: subprocess.Popen[str]
    url: str
    errors: list[str]  # its stderr so far

    def check_alive(self) -> None:
        """Fail, with its stderr, if it has exited."""
        if self.proc.poll() is not None:
            err = "".join(self.errors)[-2000:]
            pytest.fail(f"the server exited with code {self.proc.returncode}; stderr: {err}")


@contextlib.contextmanager
def command(args: list[str]) -> Iterator[Served]:
    """Run ``robot-ik ARGS``; yield it once it printed its URL; stop it after."""
    cmd = [sys.executable, "-m", "robot_ik", *args]
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )  # fmt: skip
    lines: queue.Queue[str] = queue.Queue()
    errors: list[str] = []  # stderr, drained so that a chatty server never blocks on it
    threading.Thread(target=lambda: [lines.put(x) for x in proc.stdout], daemon=True).start()  # type: ignore[union-attr]
    threading.Thread(target=lambda: errors.extend(proc.stderr), daemon=True).start()  # type: ignore[arg-type]
    try:
        try:
            line = lines.get(timeout=TIMEOUT)
        except queue.Empty:
            line = ""
        if not line.startswith("http://"):
            proc.kill()
            proc.wait(timeout=30)
            err = "".join(errors)[-2000:]
            pytest.fail(f"{' '.join(args)} printed {line!r} instead of a URL; stderr: {err}")
        yield Served(proc, line.strip(), errors)
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=30)


@contextlib.contextmanager
def browser_page(served: Served, tmp_path: Path) -> Iterator[Any]:
    """A fresh Chromium (own profile folder) showing the served page once it connected."""
    sync_playwright = _require_browser()
    with sync_playwright() as pw:
        browser = pw.chromium.launch_persistent_context(
            str(tmp_path / "profile"),
            executable_path=CHROMIUM,
            args=CHROMIUM_ARGS,
            headless=True,
            viewport={"width": WIDTH, "height": HEIGHT},
        )
        try:
            page = browser.new_page()
            # every call (goto, screenshot, inner_text) waits as long as the test's waits: a
            # software-WebGL screenshot on a loaded 2-core host once took longer than 30 s
            page.set_default_timeout(TIMEOUT * 1000)
            served.check_alive()
            try:
                page.goto(served.url)
            except Exception:
                served.check_alive()  # say why when the server is gone
                raise
            page.get_by_text("Connected").wait_for(timeout=TIMEOUT * 1000)
            # the "software WebGL" notice covers a corner of the scene: close it
            close = page.locator(".mantine-Notification-closeButton")
            with contextlib.suppress(Exception):
                close.first.click(timeout=10_000)
            yield page
        finally:
            browser.close()


def shot(page: Any, path: Path) -> np.ndarray:
    """Screenshot ``(H, W, 3)`` uint8, also written to ``path``."""
    from PIL import Image

    png = page.screenshot()
    path.write_bytes(png)
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def wait_for(
    page: Any, path: Path, ok: Callable[[np.ndarray], bool], what: str
) -> np.ndarray:  # fmt: skip
    """Take screenshots until ``ok(image)``; fail after ``TIMEOUT`` saying ``what``."""
    end = time.monotonic() + TIMEOUT
    while True:
        img = shot(page, path)
        if ok(img):
            return img
        if time.monotonic() > end:
            pytest.fail(f"the page never showed {what} (last screenshot: {path})")
        page.wait_for_timeout(250)  # the browser's own clock: let it draw a frame


def robot_mask(img: np.ndarray) -> np.ndarray:
    """Pixels of the SO-101's yellow (rgba 1, 0.82, 0.12, shaded), left of the panel."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    yellow = (r > 150) & (g > 110) & (b < 90) & (r - b > 100) & (g - b > 60)
    yellow[:, PANEL_X:] = False
    return yellow


def changed(a: np.ndarray, b: np.ndarray) -> float:
    """Fraction of scene pixels (left of the panel) that differ noticeably."""
    d = np.abs(a[:, :PANEL_X].astype(int) - b[:, :PANEL_X].astype(int)).max(axis=2)
    return float((d > 40).mean())


@pytest.fixture(scope="module")
def arm_trajectory(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from robot_ik.cli import main

    out = tmp_path_factory.mktemp("traj") / "arm.npz"
    clip = str(bundled_clip_path())
    assert main(["retarget", clip, "--robot", "so101", "--out", str(out), "--json"]) == 0
    return out


def set_frame(page: Any, frame: int) -> None:
    """Type a frame number into the timeline's box (what scrubbing the slider sets)."""
    box = page.locator(".mantine-NumberInput-input").first
    box.fill(str(frame))
    box.press("Enter")


def test_trajectory_page_shows_the_robot_and_scrubbing_changes_it(
    arm_trajectory: Path, tmp_path: Path
) -> None:
    _require_browser()
    with command(["view", str(arm_trajectory), "--port", "0"]) as served:
        assert served.url.startswith("http://127.0.0.1:")
        with browser_page(served, tmp_path) as page:
            page.get_by_role("button", name="pause").click()
            set_frame(page, 0)
            first = wait_for(
                page,
                tmp_path / "frame0.png",
                lambda img: robot_mask(img).sum() > 2000,
                "the robot's yellow",
            )
            ys, xs = np.nonzero(robot_mask(first))
            # the robot stands in the middle of the scene, not in a corner
            assert 0.1 * PANEL_X < xs.mean() < 0.9 * PANEL_X
            assert 0.15 * HEIGHT < ys.mean() < 0.85 * HEIGHT
            # and the floor is drawn around it (light grey/white, not a blank black canvas)
            assert first[:, :PANEL_X].mean() > 150
            last = int(np.load(arm_trajectory)["q"].shape[0]) - 1
            set_frame(page, last // 3)
            moved = wait_for(
                page,
                tmp_path / "frame_third.png",
                lambda img: changed(first, img) > 0.005 and robot_mask(img).sum() > 2000,
                "another pose after scrubbing the timeline",
            )
            assert changed(first, moved) > 0.005


def test_trajectory_page_overlays_the_avatar(arm_trajectory: Path, tmp_path: Path) -> None:
    _require_browser()
    clip = str(bundled_clip_path())
    args = ["view", str(arm_trajectory), "--avatar", clip, "--side-by-side", "--port", "0"]
    with command(args) as served, browser_page(served, tmp_path) as page:
        page.get_by_role("button", name="pause").click()

        def skin(img: np.ndarray) -> np.ndarray:  # the avatar's (235, 160, 110), shaded
            r, g, b = (img[..., i].astype(int) for i in range(3))
            m = (r > 150) & (r - g > 30) & (r - g < 110) & (g - b > 20) & (b > 50)
            m[:, PANEL_X:] = False
            return m

        img = wait_for(
            page,
            tmp_path / "avatar.png",
            lambda im: skin(im).sum() > 500 and robot_mask(im).sum() > 800,
            "the robot and the avatar",
        )
        # side by side: the avatar stands left of the robot in this view, not on it
        assert np.nonzero(skin(img))[1].mean() < np.nonzero(robot_mask(img))[1].mean()


def test_live_teleop_page_updates_while_frames_stream(tmp_path: Path) -> None:
    _require_browser()
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        udp = f"udp://127.0.0.1:{s.getsockname()[1]}"
    clip = str(bundled_clip_path())
    teleop = ["teleop", "--robot", "so101", "--bus", "sim", "--source", udp,
              "--calibrate-from", clip, "--view", "--view-port", "0", "--duration", "300",
              "--no-status"]  # fmt: skip
    sender = [sys.executable, "-m", "robot_ik", "stream", clip, "--to", udp, "--rate", "120",
              "--loop", "--codec", "binary"]  # fmt: skip
    with command(teleop) as served:
        stream = subprocess.Popen(sender, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            with browser_page(served, tmp_path) as page:
                page.get_by_text("state track").wait_for(timeout=TIMEOUT * 1000)
                a = wait_for(
                    page, tmp_path / "live_a.png", lambda im: robot_mask(im).sum() > 2000,
                    "the live robot",
                )  # fmt: skip
                status = page.get_by_text("viewer showed")
                before = status.inner_text()
                b = wait_for(
                    page, tmp_path / "live_b.png", lambda im: changed(a, im) > 0.002,
                    "the robot moving while frames stream",
                )  # fmt: skip
                assert status.inner_text() != before  # the numbers on the page moved on
                assert changed(a, b) > 0.002
        finally:
            stream.terminate()
            stream.wait(timeout=30)
