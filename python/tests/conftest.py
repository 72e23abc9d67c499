"""Shared fixtures: the bundled example data, and the Rust binaries the
tests compare against (built by scripts/test: `saqa` and the
`loader_digests` example)."""

import os
import pathlib
import subprocess

import pytest

import saqa

ROOT = pathlib.Path(__file__).resolve().parents[2]


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "slow: ten seconds or more (torchrun, Ray, the VLM example, spawned and killed workers, "
        "stubtest); every run of scripts/test, CI's included, runs them, and "
        "`scripts/test-python -m 'not slow'` leaves them out",
    )


def _binary(env: str, rel: str) -> pathlib.Path:
    p = pathlib.Path(os.environ.get(env, ROOT / rel))
    if not p.is_file():
        pytest.fail(f"{p} is missing: build it first (scripts/test does), or set {env}")
    return p


@pytest.fixture(scope="session")
def saqa_bin() -> pathlib.Path:
    return _binary("SAQA_BIN", "target/debug/saqa")


@pytest.fixture(scope="session")
def digests_bin() -> pathlib.Path:
    return _binary("SAQA_DIGESTS_BIN", "target/debug/loader_digests")


@pytest.fixture(scope="session")
def db() -> saqa.Source:
    return saqa.Source()


def run(args, cwd=None, check=True):
    """Run a command; return (returncode, stdout, stderr)."""
    p = subprocess.run([str(a) for a in args], cwd=cwd, capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError(f"{args} failed ({p.returncode}):\n{p.stdout}\n{p.stderr}")
    return p.returncode, p.stdout, p.stderr
