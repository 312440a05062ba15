"""The scripts' logging set-up: the library's records on stderr, other packages' kept out."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from pcbf_gym.utils.checks import ConfigError
from pcbf_gym.utils.logs import configure_logging

ROOT = Path(__file__).resolve().parents[1]
LOG_SOME = """
import logging
from pcbf_gym.utils.logs import configure_logging

configure_logging()
logging.getLogger("pcbf_gym.rl.callbacks").info("window closed")
logging.getLogger("agents.sb3").debug("too detailed")
logging.getLogger("some_dependency").info("chatter")
logging.getLogger("some_dependency").warning("a real problem")
print("table row")
"""


def test_library_info_reaches_stderr_and_stdout_stays_for_results():
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    out = subprocess.run(
        [sys.executable, "-c", LOG_SOME], capture_output=True, text=True, timeout=120, env=env
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout == "table row\n"
    assert out.stderr.splitlines() == [
        "INFO pcbf_gym.rl.callbacks: window closed",
        "WARNING some_dependency: a real problem",
    ]


def test_configure_logging_rejects_unknown_levels():
    with pytest.raises(ConfigError, match="level"):
        configure_logging("verbose")
