"""Shared fixtures of the Python module's tests (tests/python/test_*.py, run by ctest through pytest
with PYTHONPATH at the build's module folder, SRTC_CLI the built `srtc` binary and SRTC_TEST_WORK a
scratch folder). The reference of every test is the CLI's own output for the same input."""
import os
import shutil
import subprocess

# Every test compares the module's output with the CLI's bit for bit: both processes plan their
# FFTs with FFTW_ESTIMATE (README, "Bit-reproducible runs"), set before the first plan, so that
# neither picks its plan by timing (a loaded machine, ctest -j2, can make them pick different
# plans, which round differently).
os.environ["SRTC_FFT_PLANNING"] = "estimate"

import pytest  # noqa: E402

import srtc  # noqa: E402

# The tiny system of the CLI tests (tests/python/cm_reader_test.py): 16 x 16 subapertures, 168 M4
# actuators, an envelope calibration in seconds.
TINY = ("name: tiny\nwfs:\n  n_subapertures: 16\nm4:\n  pitch_m: 2.8125\n  actuators_per_petal: 28\n"
        "reconstruction:\n  alpha: 0.1\n")


def cli_path():
    path = os.environ.get("SRTC_CLI")
    if not path:
        pytest.skip("SRTC_CLI (the srtc binary) is not set: run through ctest")
    return path


class Cli:
    """Runs the built `srtc` in a work folder; run() fails the test on a non-zero exit unless told."""

    def __init__(self, work):
        self.binary = cli_path()
        self.work = work

    def run(self, *args, check=True):
        r = subprocess.run([self.binary, *args], cwd=self.work, capture_output=True, text=True)
        if check and r.returncode != 0:
            pytest.fail(f"srtc {' '.join(args)} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
        return r

    def path(self, *parts):
        return os.path.join(self.work, *parts)


@pytest.fixture(scope="session")
def work_root(tmp_path_factory):
    root = os.environ.get("SRTC_TEST_WORK")
    if not root:
        return str(tmp_path_factory.mktemp("srtc_python"))
    shutil.rmtree(root, ignore_errors=True)
    os.makedirs(root)
    return root


@pytest.fixture(scope="session")
def cli(work_root):
    c = Cli(work_root)
    with open(c.path("tiny.yaml"), "w") as f:
        f.write(TINY)
    return c


@pytest.fixture(scope="session")
def tiny(cli):
    return srtc.load_config(cli.path("tiny.yaml"))


@pytest.fixture(scope="session")
def calibration(cli):
    """An envelope calibration of the tiny system by `srtc calibrate` (the chain that ships)."""
    cli.run("calibrate", "tiny.yaml", "--out", "cal")
    return cli.path("cal")
