"""Headless Chromium for the viewer tests (tests/viewer): Debian's ``chromium`` driven by
Playwright, a skip (or, with ``LFPLAY_REQUIRE_BROWSER=1``, a failure) where a piece is
missing, and the PSNR the browser's pixels are compared by."""

from __future__ import annotations

import importlib.util
import math
import os

import numpy as np
import pytest

CHROMIUM = "/usr/bin/chromium"
INSTALL = "pip install playwright; apt-get install -y chromium"


def have(mod: str) -> bool:
    return importlib.util.find_spec(mod) is not None


def need(what: str, ok: bool, install: str = INSTALL):
    """Skip unless ``ok`` (fail instead under ``LFPLAY_REQUIRE_BROWSER=1``)."""
    if ok:
        return
    msg = f"{what} is not installed ({install})"
    if os.environ.get("LFPLAY_REQUIRE_BROWSER") == "1":
        pytest.fail(f"LFPLAY_REQUIRE_BROWSER=1 but {msg}")
    pytest.skip(msg)


def chromium(args):
    """A generator for a browser fixture: Chromium launched with ``args``, closed after."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=args)
        yield b
        b.close()


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    d = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float("inf") if d == 0 else 10 * math.log10(255.0 ** 2 / d)


def u8(rgb):
    return (np.clip(rgb, 0, 1) * 255 + 0.5).astype(np.uint8)
