"""Long runs release the GIL, and Ctrl-C (SIGINT) interrupts them."""

import signal
import subprocess
import sys
import textwrap
import threading
import time

import flexarm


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
    code = textwrap.dedent(
        f"""
        import sys, time, flexarm
        s = {long_scenario()!r}
        print("start", flush=True)
        t0 = time.perf_counter()
        try:
            flexarm.simulate(s)
        except KeyboardInterrupt:
            print("interrupted", time.perf_counter() - t0, flush=True)
            sys.exit(0)
        print("finished", flush=True)
        sys.exit(1)
        """
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "start"
    time.sleep(0.5)
    sent = time.perf_counter()
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=30)
    reaction = time.perf_counter() - sent
    assert p.returncode == 0, out
    assert out.startswith("interrupted"), out
    assert reaction < 1.0, reaction
