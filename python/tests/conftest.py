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


def assert_sigint_interrupts(setup, call):
    """Runs `setup` then `call` (Python source lines) in a child interpreter, sends SIGINT
    half a second into `call`, and asserts it raised KeyboardInterrupt within a second."""
    import signal
    import subprocess
    import sys
    import time

    # The child restores Python's own SIGINT handler: a shell that starts a job in the
    # background (nohup, `&` without job control) passes SIGINT on as ignored, and Python
    # then installs no KeyboardInterrupt handler at all, which is not what is under test.
    code = "\n".join(
        [
            "import signal, sys, time, flexarm",
            "signal.signal(signal.SIGINT, signal.default_int_handler)",
            setup,
            'print("start", flush=True)',
            "t0 = time.perf_counter()",
            "try:",
            "    " + call,
            "except KeyboardInterrupt:",
            '    print("interrupted", time.perf_counter() - t0, flush=True)',
            "    sys.exit(0)",
            'print("finished", flush=True)',
            "sys.exit(1)",
        ]
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "start"
    time.sleep(0.5)
    sent = time.perf_counter()
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=60)
    reaction = time.perf_counter() - sent
    assert p.returncode == 0, out
    assert out.startswith("interrupted"), out
    assert reaction < 1.0, reaction
