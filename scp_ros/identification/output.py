"""
What a fit writes: the identified ``model`` keys as a ROS 2 params file, and a figure.

yaml and matplotlib are imported only when writing.
"""
from __future__ import annotations

from pathlib import Path

from .results import FitResult


def params_yaml(result: FitResult) -> str:
    """Return the identified ``model`` keys as a ROS 2 params file (for config/scp_joint.yaml)."""
    import yaml
    lines = [f'# model keys identified by `identify {result.test}` from {", ".join(result.files)}']
    for e in result.estimates:
        if e.name in result.model_keys:
            lines.append(f'#   {e.name} = {e.value:.6g} +- {e.ci95:.3g} {e.unit} (95 %)')
    lines.append('# The safety layer keeps its own copy (safety.R, C_th, lambda, T_amb, ...), '
                 'cross-checked against model.* at start-up: update it deliberately.')
    model = {k: float(f'{v:.6g}') for k, v in result.model_keys.items()}
    body = {'/**': {'ros__parameters': {'model': model}}}
    return '\n'.join(lines) + '\n' + yaml.safe_dump(body, sort_keys=False)


def plot(result: FitResult, path: str | Path) -> Path:
    """Plot data against fit (and residuals) for every trace of ``result``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(result.traces)
    fig, axes = plt.subplots(n, 2, figsize=(10, 2.4 * n + 0.6), squeeze=False,
                             gridspec_kw={'width_ratios': [3, 1.2]})
    for (ax, axr), tr in zip(axes, result.traces):
        every = max(1, tr.t.size // 2500)  # keep the figure small: at most ~2500 points a panel
        t, data, fit = tr.t[::every], tr.data[::every], tr.fit[::every]
        ax.plot(t, data, '.', ms=1.5, color='0.55', label='data')
        if tr.x_label == 'time [s]':
            ax.plot(t, fit, '-', lw=1.0, color='C3', label='fit')
        else:  # not a function of the x axis (rate, temperature): fitted points
            ax.plot(t, fit, '.', ms=0.8, color='C3', label='fit')
        ax.set_ylabel(f'{tr.label}\n[{tr.unit}]', fontsize=8)
        ax.set_xlabel(tr.x_label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc='best')
        axr.plot(t, data - fit, '.', ms=1.0, color='C0')
        axr.set_title('residual (data - fit)', fontsize=8)
        axr.set_xlabel(tr.x_label, fontsize=8)
        axr.tick_params(labelsize=7)
    head = '; '.join(f'{e.name} = {e.value:.4g} +- {e.ci95:.2g} {e.unit}'
                     for e in result.estimates[:3])
    fig.suptitle(f'identify {result.test}: {head}', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
