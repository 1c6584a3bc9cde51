"""PNG plots of a simulation run (matplotlib, no display needed)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from plant_sim.simulate import SimResult  # noqa: E402

# a fixed legend corner: matplotlib's "best" tests every plotted point against each candidate
# place, about 2 s of the plots of a 1000 s run
LEGEND_LOC = "upper right"
# Samples drawn per line: a panel of these figures is at most about 500 px wide, so a line of
# more samples than BINS min/max pairs draws the same pixels from those pairs (``envelope``);
# a 3-D path keeps PATH_POINTS evenly spaced samples (0.2 s apart in a 1000 s run)
BINS = 2000
PATH_POINTS = 5000


def envelope(t: np.ndarray, y: np.ndarray, bins: int = BINS) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) thinned for drawing: the samples split into ``bins`` runs of equal length (the
    last ones shorter), and of
    each run the sample with the least and the one with the greatest value, in time order,
    with the first and last sample of all; a series of at most 4 ``bins`` samples whole. The
    line through them has the same extremes in every run, so at a run per pixel column or
    finer it covers the same pixels. NaN samples are kept (they break the line)."""
    y = np.asarray(y)
    n = len(y)
    if n <= 4 * bins:
        return t, y
    k = -(-n // bins)                                      # samples per run, the last runs padded
    runs = np.full(k * bins, np.nan)
    runs[:n] = y
    runs = runs.reshape(bins, k)
    start = np.arange(bins) * k
    keep = [start + np.argmin(np.where(np.isnan(runs), np.inf, runs), axis=1),
            start + np.argmax(np.where(np.isnan(runs), -np.inf, runs), axis=1),
            np.flatnonzero(np.isnan(y)), [0, n - 1]]
    idx = np.unique(np.concatenate(keep).astype(np.intp))
    idx = idx[idx < n]
    return t[idx], y[idx]


def thin_path(P: np.ndarray, points: int = PATH_POINTS) -> np.ndarray:
    """The rows of a path (n x 3) evenly spaced to at most ``points``, the last one kept."""
    if len(P) <= points:
        return P
    return P[np.unique(np.linspace(0, len(P) - 1, points).round().astype(np.intp))]


def plot_line(ax, t: np.ndarray, y: np.ndarray, *args, **kwargs):
    """``ax.plot`` of the series y(t), thinned by ``envelope``."""
    return ax.plot(*envelope(t, y), *args, **kwargs)


def plot_run(res: SimResult, out_dir: Path, title: str) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig = plt.figure(figsize=(11, 8))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ax.plot(*thin_path(res.position).T)
    ax.set_xlabel("north [m]"), ax.set_ylabel("east [m]"), ax.set_zlabel("depth [m]")
    _surface_3d(ax, res.position)
    ax.set_title("path")
    ax2 = fig.add_subplot(2, 2, 2)
    for i, n in enumerate(["roll", "pitch", "yaw"]):
        plot_line(ax2, res.t, np.degrees(res.euler[:, i]), label=n)
    ax2.set_ylabel("deg"), ax2.legend(loc=LEGEND_LOC), ax2.set_title("attitude"), ax2.grid(True)
    ax3 = fig.add_subplot(2, 2, 3)
    for i, n in enumerate("uvwpqr"):
        plot_line(ax3, res.t, res.nu[:, i], label=n)
    ax3.set_xlabel("t [s]"), ax3.legend(ncol=3, loc=LEGEND_LOC), ax3.set_title("body velocities"), ax3.grid(True)
    ax4 = fig.add_subplot(2, 2, 4)
    forces = res.thrust if res.thrust.shape[1] else res.tau
    for i in range(forces.shape[1]):
        plot_line(ax4, res.t, forces[:, i], label=f"{i}")
    ax4.set_xlabel("t [s]"), ax4.set_ylabel("N"), ax4.legend(loc=LEGEND_LOC), ax4.grid(True)
    ax4.set_title("thruster forces" if res.thrust.shape[1] else "tau")
    fig.suptitle(title)
    fig.tight_layout()
    p = out_dir / "run.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    paths.append(p)
    return paths


def estimation_series(res) -> dict[str, np.ndarray]:
    """The observer's estimation error (estimate - truth) at the control ticks, from a closed-loop
    result whose log has ``est_eta`` / ``est_nu``: ``t``; ``horizontal`` (m, norm), ``depth`` (m),
    ``roll`` / ``pitch`` / ``yaw`` (rad, wrapped to (-pi, pi], so yaw has no 2 pi jumps),
    ``u`` / ``v`` / ``w`` (m/s) and ``speed`` (m/s, norm of the body-velocity error); and the tick
    times at which beacon fixes were taken (``fix_accepted``) or rejected (``fix_rejected``),
    from the observer's cumulative counters in the log (empty without them)."""
    from auv.vehicle.kinematics import wrap_angle
    sim, log = res.sim, res.log
    tc = log["t"]
    idx = np.clip(np.searchsorted(sim.t, tc - 1e-9), 0, len(sim.t) - 1)
    e_eta = log["est_eta"] - np.hstack([sim.position[idx], sim.euler[idx]])
    e_att = wrap_angle(e_eta[:, 3:])
    e_nu = log["est_nu"][:, :3] - sim.nu[idx, :3]
    out = {"t": tc, "horizontal": np.linalg.norm(e_eta[:, :2], axis=1), "depth": e_eta[:, 2],
           "roll": e_att[:, 0], "pitch": e_att[:, 1], "yaw": e_att[:, 2],
           "u": e_nu[:, 0], "v": e_nu[:, 1], "w": e_nu[:, 2], "speed": np.linalg.norm(e_nu, axis=1)}
    for key, col in (("fix_accepted", "fixes_accepted"), ("fix_rejected", "fixes_rejected")):
        n = log.get(col)
        out[key] = tc[np.flatnonzero(np.diff(n, prepend=0) > 0)] if n is not None else np.zeros(0)
    return out


def plot_estimation(res, out_dir: Path, title: str) -> Path:
    """estimation.png: estimation error against time (horizontal, depth, attitude, velocity),
    beacon fixes taken (green ticks) and rejected (red crosses) on the horizontal panel."""
    e = estimation_series(res)
    t = e["t"]
    fig, axs = plt.subplots(4, 1, figsize=(11, 10), sharex=True)
    ax = axs[0]
    plot_line(ax, t, e["horizontal"], lw=0.8, label="|horizontal error|")
    y0 = np.zeros_like(e["fix_accepted"])
    ax.plot(e["fix_accepted"], y0, "|", color="tab:green", ms=8,
            label=f"fix taken ({len(e['fix_accepted'])})")
    ax.plot(e["fix_rejected"], np.zeros_like(e["fix_rejected"]), "x", color="tab:red", ms=7,
            label=f"fix rejected ({len(e['fix_rejected'])})")
    ax.set_ylabel("m"), ax.set_title("horizontal position error"), ax.legend(fontsize=7, loc=LEGEND_LOC), ax.grid(True)
    plot_line(axs[1], t, e["depth"], lw=0.8)
    axs[1].set_ylabel("m"), axs[1].set_title("depth error (estimate - truth)"), axs[1].grid(True)
    for n in ("roll", "pitch", "yaw"):
        plot_line(axs[2], t, np.degrees(e[n]), lw=0.8, label=n)
    axs[2].set_ylabel("deg"), axs[2].set_title("attitude error (wrapped)"), axs[2].legend(fontsize=7, loc=LEGEND_LOC)
    axs[2].grid(True)
    for n in ("u", "v", "w"):
        plot_line(axs[3], t, e[n], lw=0.8, label=n)
    axs[3].set_ylabel("m/s"), axs[3].set_title("body velocity error"), axs[3].legend(fontsize=7, loc=LEGEND_LOC)
    axs[3].set_xlabel("t [s]"), axs[3].grid(True)
    fig.suptitle(f"{title}: estimation error")
    fig.tight_layout()
    p = out_dir / "estimation.png"
    fig.savefig(p, dpi=85)
    plt.close(fig)
    return p


def _surface_3d(ax, P: np.ndarray) -> None:
    """Depth axis (z, positive down) of a 3-D path plot: inverted, always including the surface
    z = 0, which is drawn as the outline of the plotted area and labelled 'surface'."""
    P = P[np.all(np.isfinite(P), axis=1)]
    if not len(P):
        return
    (n0, e0), (n1, e1) = P[:, :2].min(axis=0), P[:, :2].max(axis=0)
    ax.plot([n0, n1, n1, n0, n0], [e0, e0, e1, e1, e0], [0.0] * 5, color="tab:cyan", lw=1.0,
            label="surface")
    lo, hi = min(float(P[:, 2].min()), 0.0), max(float(P[:, 2].max()), 0.0)
    pad = max(0.05 * (hi - lo), 0.5)
    ax.set_zlim(hi + pad, lo - pad)                     # inverted: depth grows downwards


def plot_closed_loop(res, out_dir: Path, title: str) -> list[Path]:
    """3-D path vs reference (depth positive down, the surface shown), position/attitude
    errors, thrust or tau, shaped Hamiltonian; with an observer, also ``estimation.png``
    (``plot_estimation``). ``title`` (the mission's or scenario's name) titles the figure."""
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = closed_loop_figure(res, title)
    p = out_dir / "closed_loop.png"
    fig.savefig(p, dpi=85)
    plt.close(fig)
    paths = [p]
    if "est_eta" in res.log and "est_nu" in res.log:
        paths.append(plot_estimation(res, out_dir, title))
    return paths


def closed_loop_figure(res, title: str):
    """The figure of ``plot_closed_loop`` (not saved)."""
    from .metrics import position_errors
    from auv.vehicle.kinematics import wrap_angle
    sim, log = res.sim, res.log
    tc, pos_err = position_errors(res)
    idx = np.clip(np.searchsorted(sim.t, tc - 1e-9), 0, len(sim.t) - 1)
    att_err = wrap_angle(sim.euler[idx] - log["eta_d"][:, 3:])
    fig = plt.figure(figsize=(13, 9))
    ax = fig.add_subplot(2, 3, 1, projection="3d")
    ax.plot(*thin_path(log["ref_eta"][:, :3]).T, "k--", lw=1, label="reference")
    ax.plot(*thin_path(sim.position).T, lw=1.2, label="vehicle")
    ax.set_xlabel("north [m]"), ax.set_ylabel("east [m]"), ax.set_zlabel("depth [m]")
    _surface_3d(ax, np.vstack([log["ref_eta"][:, :3], sim.position]))
    ax.legend(loc=LEGEND_LOC), ax.set_title("path")
    ax = fig.add_subplot(2, 3, 2)
    plot_line(ax, tc, pos_err)
    ax.set_ylabel("|p - p_d| [m]"), ax.set_title("position error"), ax.grid(True)
    ax = fig.add_subplot(2, 3, 3)
    for i, n in enumerate(["roll", "pitch", "yaw"]):
        plot_line(ax, tc, np.degrees(att_err[:, i]), label=n)
    ax.set_ylabel("deg"), ax.set_title("attitude error (vs law's desired)"), ax.legend(loc=LEGEND_LOC), ax.grid(True)
    ax = fig.add_subplot(2, 3, 4)
    if sim.thrust.shape[1]:
        for i in range(sim.thrust.shape[1]):
            plot_line(ax, sim.t, sim.thrust[:, i], lw=0.8, label=f"thruster {i}")
        ax.set_title("thruster forces (actual)"), ax.set_ylabel("N")
    else:
        for i, n in enumerate(["X", "Y", "Z", "K", "M", "N"]):
            plot_line(ax, sim.t, sim.tau[:, i], lw=0.8, label=n)
        ax.set_title("tau (ideal actuator)"), ax.set_ylabel("N, N m")
    ax.set_xlabel("t [s]"), ax.legend(fontsize=7, loc=LEGEND_LOC), ax.grid(True)
    ax = fig.add_subplot(2, 3, 5)
    ax.semilogy(*envelope(tc, np.maximum(log["H_s"], 1e-12)))
    ax.set_xlabel("t [s]"), ax.set_title("shaped Hamiltonian H_s"), ax.grid(True)
    ax = fig.add_subplot(2, 3, 6)
    if "theta_hat" in log:
        for i, n in enumerate("uvwpqr"):
            plot_line(ax, tc[: len(log["theta_hat"])], log["theta_hat"][:, i], label=f"theta_{n}")
        ax.set_title("adaptive estimates theta_hat")
    else:
        for i, n in enumerate(["roll", "pitch", "yaw"]):
            ang = np.unwrap(sim.euler[:, i]) if n == "yaw" else sim.euler[:, i]
            plot_line(ax, sim.t, np.degrees(ang), label=n)
        ax.set_title("attitude [deg] (yaw unwrapped)")
    ax.set_xlabel("t [s]"), ax.legend(fontsize=7, loc=LEGEND_LOC), ax.grid(True)
    fig.suptitle(title)
    fig.tight_layout()
    return fig
