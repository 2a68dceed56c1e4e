"""The recording seen in Rerun's own web viewer, in headless Chromium (skipped without it)."""

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ioc_mujoco

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "screenshot.py"


def _load_script():
    spec = importlib.util.spec_from_file_location("screenshot", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_blank_and_loading_pages_are_not_taken_for_a_recording(tmp_path):
    from PIL import Image

    shot = _load_script()
    blank = tmp_path / "blank.png"
    Image.fromarray(np.full((900, 1600, 3), 14, np.uint8)).save(blank)
    assert not shot.looks_rendered(blank)[0]
    loading = np.full((900, 1600, 3), 14, np.uint8)
    loading[430:470, 600:1000] = (40, 120, 250)  # a progress bar and nothing else
    Image.fromarray(loading).save(tmp_path / "loading.png")
    assert not shot.looks_rendered(tmp_path / "loading.png")[0]


@pytest.mark.slow  # a browser; test_blank_and_loading_pages_are_not_taken_for_a_recording is fast
@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed")
@pytest.mark.skipif(importlib.util.find_spec("playwright") is None, reason="needs playwright")
def test_viewer_renders_the_recording(tmp_path):
    ioc_mujoco.simulate("default", duration=6.0, out=tmp_path, mcap=False)
    png = tmp_path / "shot.png"
    done = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path / "run.rrd"), "-o", str(png)],
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "rendered" in done.stdout and png.stat().st_size > 50_000
