"""The certified decay rate over a (k1, k2) grid for the Fig. 5 arm with uncertainty
(class "both", eta1 = 1, eta2 = 0.3), as a heat map: where the tight certificate holds and
how fast it guarantees V to decay.

    python examples/gain_map.py        # prints a summary, draws gain_map.png if it can

The plot needs matplotlib (pip install matplotlib), which flexarm does not depend on.
"""

import numpy as np

import flexarm

scenario = flexarm.scenario("fig5")
scenario["uncertainty"] = {"class": "both", "eta1": 1.0, "eta2": 0.3}
m = flexarm.gain_map(scenario, k1=(0, 40, 41), k2=(0, 12, 25))
print(
    f"tight certifies {m['tight'].sum()} of {m['tight'].size} grid points, "
    f"corrected {m['corrected'].sum()}; printed (16)-(18) 'hold' at {m['printed'].sum()} (never a guarantee)"
)
i, j = np.unravel_index(np.argmax(m["best_rate"]), m["best_rate"].shape)
print(f"best guaranteed rate {m['best_rate'][i, j]:.3f} 1/s at k1 = {m['k1'][i]}, k2 = {m['k2'][j]}")

try:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
except ImportError:
    print("matplotlib is not installed (pip install matplotlib): no figure drawn")
else:
    fig, ax = plt.subplots(figsize=(7, 5))
    rate = np.where(m["tight"], m["tight_rate"], np.nan)
    im = ax.pcolormesh(m["k2"], m["k1"], rate, shading="nearest", cmap="viridis")
    ax.contour(m["k2"], m["k1"], m["corrected"].astype(float), levels=[0.5], colors="white", linewidths=1)
    fig.colorbar(im, ax=ax, label="tight certified rate of V [1/s] (blank: not certified)")
    ax.set_xlabel("k2")
    ax.set_ylabel("k1")
    ax.set_title("Certified rate; white line: edge of the corrected conditions")
    fig.tight_layout()
    fig.savefig("gain_map.png", dpi=120)
    print("wrote gain_map.png")
