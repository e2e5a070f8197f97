#!/usr/bin/env python3
"""fig5-bench and the scaling case in scipy's solve_ivp, against flexarm's criterion medians.

Run the criterion benches first, on the same machine, then this:

    cargo bench --bench integrators -- '^(fig5/(dopri5|dop853|exponential)/|floor/|scaling/(dopri5|exponential)/)'
    python3 benches/compare_scipy.py            # prints Markdown tables

Needs numpy and scipy (`pip install numpy scipy`); not part of CI. The right-hand side is
vectorised numpy (one array expression per term), the idiomatic fast form for solve_ivp.
Same problem, same tolerances (rtol 1e-6 / atol 1e-9 and rtol 1e-10 / atol 1e-12) for
RK45, DOP853, LSODA and Radau; LSODA and Radau get the exact (block-diagonal, sparse)
Jacobian.

Two ratios:
- like for like: flexarm dopri5 against RK45 (the same Dormand–Prince pair), same tolerances;
- best for best: the fastest flexarm run that reaches the 1e-6 answer against the fastest
  scipy run that reaches it. The answer is the final κ₁ = (−0.208397863149, −0.121555060172)
  and the whole trajectory at the 0.01 s outputs within 1e-6 (against DOP853 at rtol 1e-13);
  each scipy method runs at the loosest tolerance of a 1-and-3-per-decade grid (atol =
  rtol·1e-3) that reaches it. The flexarm ids in FLEXARM_AT_ANSWER reach it
  (tests/it/integrators.rs checks their settings).

Writes benches/out/scipy_work_precision.csv (method, rtol, final-state error at t = 10 and
t = 1 against the reference, median time) for examples/work_precision.rs.

Options: --max-n N (largest scaling case to run in scipy, default 100000),
         --repeats K (timing repeats for fig5-bench, default 20),
         --criterion DIR (default target/criterion), --csv PATH.
"""

import argparse
import csv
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
from scipy.sparse import diags

# Default plant (docs/theory.md §1) and fig5-bench controller / h-model (docs/theory.md §7.4).
IP, B, C, EI, L = 0.05, 0.5, 0.8, 2.0, 0.5
EI_STAR = EI / L - 0.5 * L * C  # 3.8
C_STAR = L * C / EI  # 0.2
K1, K2 = 20.0, 8.0
A_SIN, MU = -0.3, -0.1
T_END = 10.0
T_MID = 1.0
REFERENCE_KAPPA1 = (-0.208397863149, -0.121555060172)
ANSWER = 1e-6
METHODS = ("RK45", "DOP853", "LSODA", "Radau")
IMPLICIT = ("LSODA", "Radau")
# Criterion ids of flexarm runs whose settings reach the 1e-6 answer.
FLEXARM_AT_ANSWER = ("fig5/dopri5/rtol1e-6", "fig5/exponential/rtol1e-6", "fig5/exponential/answer1e-6")
# The loosest-first tolerance grid of the answer search.
ANSWER_GRID = [m * 10.0**-k for k in range(2, 12) for m in (3.0, 1.0)]


def make_rhs(n):
    """Closed-loop right-hand side for n identical segments, state (kappa, dkappa), and its
    Jacobian (block diagonal: one 2x2 block per component, as a sparse matrix)."""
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

    def jac(_t, y):
        k = y[:n2]
        d_kappa = (-C_STAR * K1 + two_over_l * A_SIN * L * np.cos(L * k) - EI_STAR) * inv_ip
        d_dkappa = np.full(n2, (-C_STAR * K2 + two_over_l * MU - B) * inv_ip)
        return diags([d_kappa, np.concatenate((np.zeros(n2), d_dkappa)), np.ones(n2)], [-n2, 0, n2], format="csc")

    return rhs, jac


def run(n, method, rtol, atol, dense=False):
    rhs, jac = make_rhs(n)
    # Radau takes the sparse Jacobian, LSODA only a dense one.
    extra = {"Radau": {"jac": jac}, "LSODA": {"jac": lambda t, y: jac(t, y).toarray()}}.get(method, {})
    t0 = time.perf_counter()
    sol = solve_ivp(rhs, (0.0, T_END), np.zeros(4 * n), method=method, rtol=rtol, atol=atol,
                    dense_output=dense, **extra)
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


def final_error(sol):
    return max(abs(sol.y[0, -1] - REFERENCE_KAPPA1[0]), abs(sol.y[1, -1] - REFERENCE_KAPPA1[1]))


OUTPUTS = np.linspace(0.0, T_END, int(round(T_END / 0.01)) + 1)


def reference():
    """DOP853 at rtol 1e-13: the states at the 0.01 s outputs, at t = 1 and t = 10."""
    _, sol = run(2, "DOP853", 1e-13, 1e-15, dense=True)
    return sol.sol(OUTPUTS), sol.sol(T_MID), sol.y[:, -1]


def reaches_answer(method, rtol, ref_outputs):
    """Whether `method` at `rtol` (atol = rtol·1e-3) reaches the 1e-6 answer, and the errors."""
    _, sol = run(2, method, rtol, rtol * 1e-3, dense=True)
    traj = float(np.max(np.abs(sol.sol(OUTPUTS) - ref_outputs)))
    fin = final_error(sol)
    return traj <= ANSWER and fin <= ANSWER, traj, fin, sol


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
    ap.add_argument("--csv", default="benches/out/scipy_work_precision.csv")
    args = ap.parse_args()
    medians = criterion_medians(args.criterion)
    if not medians:
        print(f"note: no criterion results under {args.criterion}; run the benches first")

    print(f"machine: {machine()}; load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}\n")
    ratio = lambda a, b: f"{a / b:.0f}×" if a and b else "—"

    # fig5-bench, every method at both tolerances.
    print("fig5-bench, same tolerances (like for like: RK45 / flexarm dopri5):\n")
    print("| case | " + " | ".join(f"scipy {m}" for m in METHODS) + " | flexarm dopri5 | floor (plain Rust) | RK45 / dopri5 | dopri5 / floor |")
    print("|---|" + "---|" * (len(METHODS) + 4))
    fig5 = {}
    for rtol, atol, tag in ((1e-6, 1e-9, "rtol1e-6"), (1e-10, 1e-12, "rtol1e-10")):
        res = {}
        for method in METHODS:
            reps = args.repeats if method not in IMPLICIT or rtol > 1e-8 else max(3, args.repeats // 4)
            t, sol = median_time(2, method, rtol, atol, reps)
            res[method] = (t, sol.nfev, final_error(sol))
        fig5[tag] = res
        ours = medians.get(f"fig5/dopri5/{tag}", (None, None))[0]
        floor = medians.get(f"floor/dopri5-plain/{tag}", (None, None))[0]
        cells = " | ".join(f"{fmt_time(res[m][0])} ({res[m][1]} ev)" for m in METHODS)
        print(f"| {tag} | {cells} | {fmt_time(ours)} | {fmt_time(floor)} | {ratio(res['RK45'][0], ours)} | "
              + (f"{ours / floor:.2f}" if ours and floor else "—") + " |")
    print("\nfinal-κ₁ error vs the reference (−0.208397863149, −0.121555060172):")
    for tag, res in fig5.items():
        print(f"  {tag}: " + ", ".join(f"{m} {res[m][2]:.1e}" for m in METHODS))

    # Best for best at the 1e-6 answer.
    ref_outputs, ref_mid, ref_end = reference()
    print("\nBest for best at the 1e-6 answer (final κ₁ and the trajectory at 0.01 s outputs within 1e-6):\n")
    print("| side | method | loosest rtol reaching it | trajectory error | final-κ₁ error | evaluations | median time |")
    print("|---|---|---|---|---|---|---|")
    best_scipy = None
    for method in METHODS:
        found = None
        for rtol in ANSWER_GRID:
            ok, traj, fin, sol = reaches_answer(method, rtol, ref_outputs)
            if ok:
                found = (rtol, traj, fin, sol.nfev)
                break
        if found is None:
            print(f"| scipy | {method} | none on the grid | | | | |")
            continue
        rtol, traj, fin, nfev = found
        t, _ = median_time(2, method, rtol, rtol * 1e-3, args.repeats)
        print(f"| scipy | {method} | {rtol:.0e} | {traj:.1e} | {fin:.1e} | {nfev} | {fmt_time(t)} |")
        if best_scipy is None or t < best_scipy[1]:
            best_scipy = (method, t)
    best_ours = None
    for bid in FLEXARM_AT_ANSWER:
        t = medians.get(bid, (None, None))[0]
        if t is not None:
            print(f"| flexarm | `{bid}` | | | | | {fmt_time(t)} |")
            if best_ours is None or t < best_ours[1]:
                best_ours = (bid, t)
    rk45 = fig5["rtol1e-6"]["RK45"][0]
    if best_scipy and best_ours:
        print(f"\nbest for best: scipy {best_scipy[0]} {fmt_time(best_scipy[1])} / flexarm `{best_ours[0]}` "
              f"{fmt_time(best_ours[1])} = {best_scipy[1] / best_ours[1]:.0f}×; "
              f"scipy RK45 at rtol 1e-6 / flexarm best = {rk45 / best_ours[1]:.0f}×")

    # Work-precision points for examples/work_precision.rs.
    os.makedirs(os.path.dirname(args.csv) or ".", exist_ok=True)
    with open(args.csv, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "rtol", "error_t10", "error_t1", "time_s", "nfev"])
        for method in METHODS:
            for k in range(3, 13 if method not in IMPLICIT else 11):
                rtol = 10.0**-k
                _, sol = run(2, method, rtol, rtol * 1e-3, dense=True)
                err_end = max(float(np.max(np.abs(sol.y[:, -1] - ref_end))), 1e-16)
                err_mid = max(float(np.max(np.abs(sol.sol(T_MID) - ref_mid))), 1e-16)
                t, _ = median_time(2, method, rtol, rtol * 1e-3, max(3, args.repeats // 4))
                w.writerow([method, f"{rtol:e}", f"{err_end:e}", f"{err_mid:e}", f"{t:e}", sol.nfev])
    print(f"\nwrote {args.csv}")

    # Scaling, rtol 1e-6: the explicit methods (the implicit ones factor a 4N×4N Jacobian).
    rows = []
    for n in (2, 100, 1000, 10_000, 100_000):
        if n > args.max_n:
            continue
        repeats = max(1, min(args.repeats, int(2e4 // n)))
        res = {}
        for method in ("RK45", "DOP853"):
            t, sol = median_time(n, method, 1e-6, 1e-9, repeats)
            res[method] = (t, sol.nfev, final_error(sol))
        rows.append((n, res))
    print("\nScaling, rtol 1e-6 (flexarm per segment-step from the criterion throughput; scipy steps = (nfev − 2)/6):\n")
    print("| N | scipy RK45 | scipy DOP853 | flexarm dopri5 | flexarm exponential | RK45 / dopri5 | RK45 / exponential | ns / segment-step: RK45 · dopri5 · exponential |")
    print("|---|---|---|---|---|---|---|---|")
    for n, res in rows:
        rk, dop = res["RK45"][0], res["DOP853"][0]
        d5, d5e = medians.get(f"scaling/dopri5/{n}", (None, None))
        ex, exe = medians.get(f"scaling/exponential/{n}", (None, None))
        steps = max(1, (res["RK45"][1] - 2) / 6)
        per = lambda t, e: f"{t / e * 1e9:.1f}" if t and e else "—"
        print(f"| {n} | {fmt_time(rk)} | {fmt_time(dop)} | {fmt_time(d5)} | {fmt_time(ex)} | {ratio(rk, d5)} | "
              f"{ratio(rk, ex)} | {rk / (n * steps) * 1e9:.0f} · {per(d5, d5e)} · {per(ex, exe)} |")
    e4, e5 = medians.get("scaling/exponential/10000", (None,))[0], medians.get("scaling/exponential/100000", (None,))[0]
    if e4 and e5:
        print(f"\nexponential time(1e5)/time(1e4) = {e5 / e4:.1f}")


if __name__ == "__main__":
    main()
