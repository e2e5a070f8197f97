"""Fig. 5 of Ivanescu et al.: both segments of the 2-segment arm driven to
kappa_d = (-pi/14, -pi/24) by the PD law with feedforward (k1 = 20, k2 = 8).

    python examples/fig5.py            # prints the settling, draws fig5.png if it can

The plot needs matplotlib, which flexarm does not depend on:
    pip install matplotlib             # or: pip install "./python[examples]"
"""

import numpy as np

import flexarm

run = flexarm.simulate("fig5")
target = np.array(flexarm.scenario("fig5")["target"]["kappa"])
final_error = np.abs(run.kappa[-1] - target).max()
print(f"{len(run.t)} samples to t = {run.t[-1]} s; final |kappa - kappa_d| = {final_error:.2e} 1/m")
print(f"tip at t = {run.t[-1]} s: {run.tip[-1]} m; integrator work: {run.stats}")

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    print("matplotlib is not installed (pip install matplotlib): no figure drawn")
else:
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
    for i, ax in enumerate(axes):
        ax.plot(run.t, run.kappa[:, i, 0], label=r"$\kappa_\theta$")
        ax.plot(run.t, run.kappa[:, i, 1], label=r"$\kappa_q$")
        for v in target[i]:
            ax.axhline(v, color="grey", lw=0.6, ls="--")
        ax.set_title(f"segment {i + 1}")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("curvature [1/m]")
        ax.legend()
    fig.suptitle("Fig. 5: PD control with feedforward, k1 = 20, k2 = 8")
    fig.tight_layout()
    fig.savefig("fig5.png", dpi=120)
    print("wrote fig5.png")
