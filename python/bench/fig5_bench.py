"""How much a Python call costs: `flexarm.simulate('fig5-bench')` against the same run in
Rust (criterion id `fig5/scenario-fig5-bench`) and against scipy's `solve_ivp` on the same
model (an independent numpy right-hand side, RK45 at the scenario's rtol/atol and DOP853).

    cargo bench --bench integrators -- 'fig5/scenario-fig5-bench'   # the Rust figure (optional)
    python python/bench/fig5_bench.py

A benchmark, not a test: it prints timings and asserts nothing. Each figure is given as
the fastest and the median of the repeats; the Python/Rust ratios compare like with like
(criterion's fastest sample per iteration with Python's fastest call, median with median),
so run the two back to back on an otherwise idle machine.
"""

import json
import pathlib
import sys
import time

import numpy as np
from scipy.integrate import solve_ivp

import flexarm

HERE = pathlib.Path(__file__).resolve()
sys.path.insert(0, str(HERE.parents[1] / "tests"))
from reference import Plant  # noqa: E402


def best(f, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def criterion_estimate():
    """The Rust run's (fastest sample, median) per iteration, in seconds, from criterion's
    last run of `fig5/scenario-fig5-bench`; None when it has not been run."""
    root = HERE.parents[2] / "target" / "criterion" / "fig5" / "scenario-fig5-bench" / "new"
    if not (root / "estimates.json").exists():
        return None
    median = json.loads((root / "estimates.json").read_text())["median"]["point_estimate"] * 1e-9
    sample = json.loads((root / "sample.json").read_text())
    fastest = min(t / n for t, n in zip(sample["times"], sample["iters"])) * 1e-9
    return fastest, median


def main():
    s = flexarm.scenario("fig5-bench")
    plant = Plant(s)
    t = flexarm.simulate("fig5-bench").t
    rhs = lambda _, y: plant.rhs(y, plant.torque(y))  # noqa: E731
    it = s["integrator"]

    py_min, py_med = best(lambda: flexarm.simulate("fig5-bench"), 200)
    tiny = dict(s, t_end=s["output_dt"])
    fixed_min, _ = best(lambda: flexarm.simulate(tiny), 500)
    dict_min, _ = best(lambda: flexarm.simulate(s), 200)
    rk45_min, _ = best(lambda: solve_ivp(rhs, (0, s["t_end"]), plant.y0, method="RK45", t_eval=t, rtol=it["rtol"], atol=it["atol"]), 5)
    dop_min, _ = best(lambda: solve_ivp(rhs, (0, s["t_end"]), plant.y0, method="DOP853", t_eval=t, rtol=it["rtol"], atol=it["atol"]), 5)
    rust = criterion_estimate()

    print(f"flexarm.simulate('fig5-bench')     min {py_min * 1e3:8.3f} ms   median {py_med * 1e3:8.3f} ms")
    print(f"flexarm.simulate(dict)             min {dict_min * 1e3:8.3f} ms")
    print(f"fixed cost (one-step scenario)     min {fixed_min * 1e3:8.3f} ms")
    if rust is not None:
        rust_min, rust_med = rust
        print(f"Rust fig5/scenario-fig5-bench      min {rust_min * 1e3:8.3f} ms   median {rust_med * 1e3:8.3f} ms  (criterion)")
        print(f"Python / Rust, fastest             {py_min / rust_min:8.2f} x   (Python - Rust = {(py_min - rust_min) * 1e3:.3f} ms)")
        print(f"Python / Rust, median              {py_med / rust_med:8.2f} x   (Python - Rust = {(py_med - rust_med) * 1e3:.3f} ms)")
    else:
        print("Rust figure: run `cargo bench --bench integrators -- 'fig5/scenario-fig5-bench'` first")
    print(f"scipy solve_ivp RK45 (same tol)    min {rk45_min * 1e3:8.3f} ms   ({rk45_min / py_min:6.1f} x flexarm from Python)")
    print(f"scipy solve_ivp DOP853 (same tol)  min {dop_min * 1e3:8.3f} ms   ({dop_min / py_min:6.1f} x flexarm from Python)")


if __name__ == "__main__":
    main()
