"""Long runs release the GIL, and Ctrl-C (SIGINT) interrupts them."""

import threading
import time

import flexarm
from conftest import assert_sigint_interrupts


def long_scenario():
    # Many segments and a long span: seconds of work.
    s = flexarm.scenario("fig5-bench")
    s["segments"] = 2000
    s["target"]["kappa"] = [s["target"]["kappa"][0]] * 2000
    s["t_end"] = 200.0
    return s


def test_other_python_threads_run_during_a_simulation():
    s = flexarm.scenario("fig5-bench")
    s["segments"] = 200
    s["target"]["kappa"] = [s["target"]["kappa"][0]] * 200
    s["t_end"] = 20.0
    ticks = 0
    done = threading.Event()

    def count():
        nonlocal ticks
        while not done.is_set():
            ticks += 1
            time.sleep(0.001)

    t = threading.Thread(target=count)
    t.start()
    start = time.perf_counter()
    flexarm.simulate(s)
    elapsed = time.perf_counter() - start
    done.set()
    t.join()
    # With the GIL held the counter would not advance at all during the call.
    assert elapsed > 0.05, "the run is too short to tell"
    assert ticks >= 10, (ticks, elapsed)


def test_sigint_interrupts_a_long_run_within_a_second():
    assert_sigint_interrupts(f"s = {long_scenario()!r}", "flexarm.simulate(s)")
