"""PNG plots of a simulation run (matplotlib, no display needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from plant_sim.simulate import SimResult  # noqa: E402


def plot_run(res: SimResult, out_dir: Path, title: str) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig = plt.figure(figsize=(11, 8))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ax.plot(res.position[:, 0], res.position[:, 1], -res.position[:, 2])
    ax.set_xlabel("north [m]"), ax.set_ylabel("east [m]"), ax.set_zlabel("up [m]")
    ax.set_title("path")
    ax2 = fig.add_subplot(2, 2, 2)
    for i, n in enumerate(["roll", "pitch", "yaw"]):
        ax2.plot(res.t, np.degrees(res.euler[:, i]), label=n)
    ax2.set_ylabel("deg"), ax2.legend(), ax2.set_title("attitude"), ax2.grid(True)
    ax3 = fig.add_subplot(2, 2, 3)
    for i, n in enumerate("uvwpqr"):
        ax3.plot(res.t, res.nu[:, i], label=n)
    ax3.set_xlabel("t [s]"), ax3.legend(ncol=3), ax3.set_title("body velocities"), ax3.grid(True)
    ax4 = fig.add_subplot(2, 2, 4)
    forces = res.thrust if res.thrust.shape[1] else res.tau
    for i in range(forces.shape[1]):
        ax4.plot(res.t, forces[:, i], label=f"{i}")
    ax4.set_xlabel("t [s]"), ax4.set_ylabel("N"), ax4.legend(), ax4.grid(True)
    ax4.set_title("thruster forces" if res.thrust.shape[1] else "tau")
    fig.suptitle(title)
    fig.tight_layout()
    p = out_dir / "run.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    paths.append(p)
    return paths
