#!/usr/bin/env python3
"""fig5-bench and the scaling case in scipy's solve_ivp, against flexarm's criterion medians.

Run the criterion benches first, on the same machine, then this:

    cargo bench --bench integrators -- 'fig5|scaling/dopri5/'
    python3 benches/compare_scipy.py            # prints a Markdown ratio table

Needs numpy and scipy (`pip install numpy scipy`); not part of CI. The right-hand side is
vectorised numpy (one array expression per term), the idiomatic fast form for solve_ivp.
Same problem, same tolerances (rtol 1e-6 / atol 1e-9 and rtol 1e-10 / atol 1e-12).

Options: --max-n N (largest scaling case to run in scipy, default 100000),
         --repeats K (timing repeats for fig5-bench, default 20),
         --criterion DIR (default target/criterion).
"""

import argparse
import glob
import json
import math
import os
import platform
import statistics
import subprocess
import time

import numpy as np
import scipy
from scipy.integrate import solve_ivp

# Default plant (docs/theory.md §1) and fig5-bench controller / h-model (docs/theory.md §7.4).
IP, B, C, EI, L = 0.05, 0.5, 0.8, 2.0, 0.5
EI_STAR = EI / L - 0.5 * L * C  # 3.8
C_STAR = L * C / EI  # 0.2
K1, K2 = 20.0, 8.0
A_SIN, MU = -0.3, -0.1
T_END = 10.0
REFERENCE_KAPPA1 = (-0.208397863149, -0.121555060172)


def make_rhs(n):
    """Closed-loop right-hand side for n identical segments, state (kappa, dkappa)."""
    n2 = 2 * n
    kd = np.tile([-math.pi / 14.0, -math.pi / 24.0], n)
    tau_d = EI_STAR * kd / C_STAR  # linear feedforward, h ignored
    two_over_l, inv_ip = 2.0 / L, 1.0 / IP

    def rhs(_t, y):
        k, dk = y[:n2], y[n2:]
        h = A_SIN * np.sin(L * k) + MU * dk
        tau = tau_d - K1 * (k - kd) - K2 * dk
        ddk = (C_STAR * tau + two_over_l * h - B * dk - EI_STAR * k) * inv_ip
        return np.concatenate((dk, ddk))

    return rhs


def run(n, method, rtol, atol):
    rhs = make_rhs(n)
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, T_END), np.zeros(4 * n), method=method, rtol=rtol, atol=atol)
    elapsed = time.perf_counter() - t0
    if not sol.success:
        raise RuntimeError(f"solve_ivp {method} N={n} failed: {sol.message}")
    return elapsed, sol


def median_time(n, method, rtol, atol, repeats):
    times, sol = [], None
    for _ in range(repeats):
        t, sol = run(n, method, rtol, atol)
        times.append(t)
    return statistics.median(times), sol


def criterion_medians(root):
    """full_id -> (median in seconds, throughput elements or None), from
    target/criterion/**/new/{benchmark,estimates}.json."""
    out = {}
    for bench in glob.glob(os.path.join(root, "**", "new", "benchmark.json"), recursive=True):
        with open(bench) as f:
            meta = json.load(f)
        with open(os.path.join(os.path.dirname(bench), "estimates.json")) as f:
            median = json.load(f)["median"]["point_estimate"] * 1e-9
        elements = (meta.get("throughput") or {}).get("Elements")
        out[meta["full_id"]] = (median, elements)
    return out


def fmt_time(s):
    if s is None:
        return "—"
    for unit, scale in (("s", 1.0), ("ms", 1e-3), ("µs", 1e-6), ("ns", 1e-9)):
        if s >= scale:
            return f"{s / scale:.3g} {unit}"
    return f"{s:.3g} s"


def machine():
    model, cores = platform.processor() or "unknown", os.cpu_count()
    try:
        lscpu = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in lscpu.splitlines():
            if line.startswith("Model name:"):
                model = line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return f"{model}, {cores} cores; Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--max-n", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--criterion", default="target/criterion")
    args = ap.parse_args()
    medians = criterion_medians(args.criterion)
    if not medians:
        print(f"note: no criterion results under {args.criterion}; run the benches first")

    print(f"machine: {machine()}\n")
    rows, rows_853 = [], []
    # fig5-bench at both tolerances.
    for rtol, atol, tag in ((1e-6, 1e-9, "rtol1e-6"), (1e-10, 1e-12, "rtol1e-10")):
        res = {}
        for method in ("RK45", "DOP853"):
            t, sol = median_time(2, method, rtol, atol, args.repeats)
            err = max(abs(sol.y[0, -1] - REFERENCE_KAPPA1[0]), abs(sol.y[1, -1] - REFERENCE_KAPPA1[1]))
            res[method] = (t, sol.nfev, err)
        ours = medians.get(f"fig5/dopri5/{tag}", (None, None))
        rows.append((f"fig5-bench, {tag}", res, ours, f"fig5/dopri5/{tag}", None))
        dop = medians.get(f"fig5/dop853/{tag}", (None, None))
        rows_853.append((f"fig5-bench, {tag}", res, dop, f"fig5/dop853/{tag}"))
    # Scaling, rtol 1e-6.
    for n in (2, 100, 1000, 10_000, 100_000):
        if n > args.max_n:
            continue
        repeats = max(1, min(args.repeats, int(2e4 // n)))
        res = {}
        for method in ("RK45", "DOP853"):
            t, sol = median_time(n, method, 1e-6, 1e-9, repeats)
            err = max(abs(sol.y[0, -1] - REFERENCE_KAPPA1[0]), abs(sol.y[1, -1] - REFERENCE_KAPPA1[1]))
            res[method] = (t, sol.nfev, err)
        ours = medians.get(f"scaling/dopri5/{n}", (None, None))
        rows.append((f"scaling N = {n}, rtol1e-6", res, ours, f"scaling/dopri5/{n}", n))

    print("| case | scipy RK45 | scipy DOP853 | flexarm dopri5 (criterion id) | RK45 / flexarm | DOP853 / flexarm |")
    print("|---|---|---|---|---|---|")
    for name, res, (ours, _), bid, _ in rows:
        rk, dop = res["RK45"][0], res["DOP853"][0]
        r1 = f"{rk / ours:.0f}×" if ours else "—"
        r2 = f"{dop / ours:.0f}×" if ours else "—"
        print(f"| {name} | {fmt_time(rk)} | {fmt_time(dop)} | {fmt_time(ours)} (`{bid}`) | {r1} | {r2} |")

    print("\nSame method on both sides, Dormand–Prince 8(5,3):")
    print("| case | scipy DOP853 | flexarm dop853 (criterion id) | DOP853 / flexarm |")
    print("|---|---|---|---|")
    for name, res, (ours, _), bid in rows_853:
        dop = res["DOP853"][0]
        ratio = f"{dop / ours:.0f}×" if ours else "—"
        print(f"| {name} | {fmt_time(dop)} | {fmt_time(ours)} (`{bid}`) | {ratio} |")

    print("\nPer segment-step (scaling, rtol 1e-6; scipy steps = (nfev - 2) / 6, flexarm steps from the")
    print("criterion throughput, i.e. accepted + rejected steps × N):")
    print("| N | scipy RK45 ns / segment-step | flexarm ns / segment-step | scipy RK45 final-κ₁ error |")
    print("|---|---|---|---|")
    for name, res, (ours, elements), bid, n in rows:
        if n is None:
            continue
        t, nfev, err = res["RK45"]
        steps = max(1, (nfev - 2) / 6)
        mine = f"{ours / elements * 1e9:.1f}" if ours and elements else "—"
        print(f"| {n} | {t / (n * steps) * 1e9:.0f} | {mine} | {err:.1e} |")
    print("\nfig5-bench final-κ₁ error of scipy vs the reference (−0.208397863149, −0.121555060172):")
    for name, res, *_ in rows[:2]:
        print(f"  {name}: RK45 {res['RK45'][2]:.1e}, DOP853 {res['DOP853'][2]:.1e}")

if __name__ == "__main__":
    main()
