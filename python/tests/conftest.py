"""Shared helpers: where the repository's frozen CLI outputs and the CLI binary are."""

import os
import pathlib
import shutil

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
GOLDEN = ROOT / "tests" / "golden"


def cli_binary():
    """The `flexarm` CLI built by `cargo test` (or $FLEXARM_CLI), or None."""
    env = os.environ.get("FLEXARM_CLI")
    if env:
        return env
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    for profile in ("debug", "release"):
        exe = target / profile / "flexarm"
        if exe.exists():
            return str(exe)
    return shutil.which("flexarm")


@pytest.fixture
def cli():
    exe = cli_binary()
    if exe is None:
        pytest.skip("the flexarm CLI is not built (cargo build --features cli)")
    return exe
