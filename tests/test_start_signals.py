"""Ctrl-C and SIGTERM at any moment before and during a run's start (imports, the scenario,
the stability verdict's start run): one line, exit 130 or 143, never a traceback."""

import signal
import subprocess
import sys
import time

import pytest


@pytest.mark.slow
@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_start_stops_the_run_in_one_line(sig, code, tmp_path):
    for i in range(8):  # from the imports through the verdict's start run into the loop
        cmd = [sys.executable, "-m", "ioc_mujoco", "run", "--duration", "200", "--no-rrd"]
        p = subprocess.Popen(
            [*cmd, "--no-mcap", "--out", str(tmp_path / f"r{i}")],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        time.sleep(0.3 + 0.15 * i)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
        assert p.returncode == code, err
        assert "Traceback" not in err and "Error" not in err, err
        assert err.strip().splitlines()[-1].startswith("ioc-mujoco: interrupted"), err
