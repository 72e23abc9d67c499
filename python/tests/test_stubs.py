"""The public API's declared types match what the package really has:
mypy's stubtest over the package (saqa, saqa.torch and its fusion model, saqa.eval, saqa.bench,
saqa.harness and the private native module's stub; scripts/test-python installs mypy)."""

import inspect
import os
import subprocess
import sys

import pytest

from conftest import ROOT

import saqa


@pytest.mark.slow
def test_stubtest_finds_no_mismatch():
    pytest.importorskip("mypy", reason="mypy is installed by scripts/test-python")
    config = ROOT / "python" / "pyproject.toml"
    p = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "--ignore-missing-stub", "--mypy-config-file", str(config), "saqa"],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    assert "7 modules" in p.stdout, p.stdout


@pytest.mark.slow
def test_stubtest_fails_a_renamed_reordered_or_redefaulted_native_argument(tmp_path):
    """The native module's stub is checked for real: each edit below makes the
    stub disagree with the built module, and stubtest names the function."""
    pytest.importorskip("mypy", reason="mypy is installed by scripts/test-python")
    stub = (ROOT / "python" / "saqa" / "_saqa.pyi").read_text()
    edits = {
        # renamed
        "eval_grounding": ("*, bench: _Input | None = None", "*, benchmark: _Input | None = None"),
        # reordered
        "eval_planning": ("predictions: _Input, gt: _Input,", "gt: _Input, predictions: _Input,"),
        # another default
        "bench_grounding": ("*, split: str | None = None, seed", '*, split: str = "val", seed'),
        # keyword-only made positional
        "combine": ("out: _Path, *, force: bool = False", "out: _Path, force: bool = False"),
    }
    for name, (old, new) in edits.items():
        assert stub.count(old) == 1, f"{name}: the stub's text changed; update this test"
        stub = stub.replace(old, new)
    package = tmp_path / "saqa"
    package.mkdir()
    (package / "__init__.pyi").write_text("")
    (package / "_saqa.pyi").write_text(stub)
    config = ROOT / "python" / "pyproject.toml"
    p = subprocess.run(
        [sys.executable, "-m", "mypy.stubtest", "--mypy-config-file", str(config), "saqa._saqa"],
        capture_output=True,
        text=True,
        env={**os.environ, "MYPYPATH": str(tmp_path)},
    )
    assert p.returncode != 0, p.stdout + p.stderr
    for name in edits:
        assert f"saqa._saqa.{name}" in p.stdout, f"{name} not reported:\n{p.stdout}"
    assert "saqa._saqa.sample_key" not in p.stdout, p.stdout


def _signature_defaults(f):
    try:
        return inspect.signature(f).parameters.values()
    except (TypeError, ValueError):  # a native without a text signature
        return []


def test_every_option_defaults_to_none_or_a_flag_so_the_library_holds_the_defaults():
    """No front-end signature holds a default of its own but a flag's: every
    other option defaults to None, which the binding turns into the Rust
    config's default (the one `saqa ... --help` shows). A seed, split, count or
    name written into a signature again fails here."""
    import saqa.bench
    import saqa.eval
    import saqa.torch

    native = [getattr(saqa._saqa, n) for n in dir(saqa._saqa) if not n.startswith("_")]
    wrappers = [
        saqa.Source.__init__,
        saqa.SaqaDataset.__init__,
        saqa.torch.TorchDataset.__init__,
        saqa.generate,
        saqa.export,
        saqa.combine,
        saqa.gallery,
        *(getattr(saqa.bench, n) for n in ("grounding", "baseline", "planning")),
        *(getattr(saqa.eval, n) for n in ("grounding", "planning", "language", "qa")),
    ]
    checked, offenders = 0, []
    for f in [*native, *wrappers]:
        if not callable(f):
            continue
        for p in _signature_defaults(f):
            if p.default is inspect.Parameter.empty:
                continue
            checked += 1
            if p.default is not None and not isinstance(p.default, bool):
                offenders.append(f"{getattr(f, '__qualname__', f)}({p.name}={p.default!r})")
    assert checked > 60, checked  # the natives' signatures are read, not skipped
    assert not offenders, offenders
