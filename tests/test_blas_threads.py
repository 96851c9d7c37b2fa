"""The command line defaults the BLAS pools to one thread, keeps a user's setting, and does
nothing once numpy is imported (the pools exist then)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from pamcert.cli.app import BLAS_THREAD_VARIABLES, pin_blas_threads

ROOT = Path(__file__).resolve().parents[1]


def test_defaults_to_one_thread_and_keeps_a_user_setting():
    env = {"OPENBLAS_NUM_THREADS": "4"}
    assert pin_blas_threads(env, modules={"os"})
    assert env["OPENBLAS_NUM_THREADS"] == "4"
    assert all(env[k] == "1" for k in BLAS_THREAD_VARIABLES if k != "OPENBLAS_NUM_THREADS")


def test_does_nothing_after_numpy():
    env: dict[str, str] = {}
    assert not pin_blas_threads(env, modules={"numpy"})
    assert env == {}


def test_a_fresh_command_runs_numpy_with_one_thread():
    code = ("import sys; from pamcert.cli.app import pin_blas_threads; pin_blas_threads(); "
            "import os; print(os.environ['OPENBLAS_NUM_THREADS'])")
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARIABLES}
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "1"
