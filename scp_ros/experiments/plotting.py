"""
Paper-style figure of one run (Fig. 8-10 layout).

Angle and setpoint, angle error, both bundle temperatures with T_max, temperature sum against its
target, joint stiffness against the command, and both heating powers. Degrees only here, at the
edge.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .metrics import RunLog


def plot_run(log: RunLog, path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    t = log.t
    fig, ax = plt.subplots(6, 1, figsize=(8, 11), sharex=True)
    ax[0].plot(t, np.degrees(log.theta_ref), 'k--', lw=1, label='setpoint')
    ax[0].plot(t, np.degrees(log.theta), 'C0', lw=1, label='angle (true)')
    ax[0].set_ylabel('angle [deg]')
    ax[0].legend(loc='best', fontsize=8)
    err = np.degrees(log.theta - log.theta_ref)
    ax[1].plot(t, err, 'C3', lw=0.8)
    for a, b in log.steady_windows:
        ax[1].axvspan(a, b, color='0.9', zorder=0)
    ax[1].set_ylabel('error [deg]')
    mask = log.window_mask()
    if np.any(mask):
        lim = 1.3 * float(np.max(np.abs(err[mask])))
        ax[1].set_ylim(-max(lim, 0.05), max(lim, 0.05))
    ax[2].plot(t, log.T1, 'C0', lw=1, label='T1')
    ax[2].plot(t, log.T2, 'C1', lw=1, label='T2')
    ax[2].axhline(log.T_max, color='r', ls=':', lw=1, label='T_max')
    ax[2].set_ylabel('temp. [degC]')
    ax[2].legend(loc='best', fontsize=8, ncol=3)
    ax[3].plot(t, log.T1 + log.T2 - 2 * log.T_amb, 'C2', lw=1, label='dT1 + dT2 (true)')
    ax[3].plot(t, log.T_sum_target, 'k--', lw=1, label='target')
    ax[3].set_ylabel('temp. sum [degC]')
    ax[3].legend(loc='best', fontsize=8)
    ax[4].plot(t, log.stiffness, 'C4', lw=1, label='joint stiffness (true)')
    if np.any(np.isfinite(log.stiffness_cmd)):
        ax[4].plot(t, log.stiffness_cmd, 'k--', lw=1, label='command')
    ax[4].set_ylabel('K [N m/rad]')
    ax[4].legend(loc='best', fontsize=8)
    ax[5].plot(t, log.power[:, 0], 'C0', lw=0.8, label='P1')
    ax[5].plot(t, log.power[:, 1], 'C1', lw=0.8, label='P2')
    ax[5].set_ylabel('power [W]')
    ax[5].set_xlabel('time [s]')
    ax[5].legend(loc='best', fontsize=8)
    fig.suptitle(
        f'{log.name}  (solver {log.solver}, TDE {"on" if log.tde else "off"}, seed {log.seed})'
    )
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)


def plot_comparison(logs: dict[str, RunLog], path, title: str = '') -> None:
    """
    Plot runs side by side (e.g. with and without a feature) over time.

    The panels are the angle error, the stiffness error against the command [%] and the kappa
    the stiffness map used.
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for i, (label, log) in enumerate(logs.items()):
        c = f'C{i}'
        ax[0].plot(log.t, np.degrees(log.theta - log.theta_ref), c, lw=0.8, label=label)
        cmd = log.stiffness_cmd
        with np.errstate(invalid='ignore', divide='ignore'):
            ax[1].plot(log.t, 100.0 * (log.stiffness - cmd) / cmd, c, lw=0.8, label=label)
        if log.kappa is not None:
            ax[2].plot(log.t, log.kappa, c, lw=1.0, label=label)
    first = next(iter(logs.values()))
    for a, b in first.steady_windows:
        for x in ax[:2]:
            x.axvspan(a, b, color='0.92', zorder=0)
    steady = [np.degrees(np.abs(log.theta - log.theta_ref))[log.window_mask()]
              for log in logs.values()]
    steady = np.concatenate(steady)
    if steady.size:                     # the start-up ramp would hide the steady-window errors
        lim = 1.2 * float(np.max(steady))
        ax[0].set_ylim(-lim, lim)
    ax[0].set_ylabel('angle error [deg]')
    ax[1].set_ylabel('stiffness error [%]')
    ax[2].set_ylabel('kappa used [N/(m degC)]')
    ax[2].set_xlabel('t [s]')
    ax[0].legend(loc='best', fontsize=8)
    if title:
        ax[0].set_title(title, fontsize=10)
    for x in ax:
        x.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(Path(path), dpi=90)
    plt.close(fig)
