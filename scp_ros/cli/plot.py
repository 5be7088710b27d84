"""
``plot BAG [--out DIR]``: metrics and a paper-style figure of a bag the recorder wrote.

A bag of the ROS graph (``recorder``) -> the offline runner's
:class:`scp_ros.experiments.metrics.RunLog`, metrics.json and paper-style figure.

Times are relative to the first sample. Rows are the samples of ``sim/ground_truth`` (true angle,
temperatures, stiffness) joined on the sample time with ``controller/state`` (setpoint, sum
target, stiffness command, powers, solve time); duties are the controller's (``pwm_cmd``),
recovered from its powers with the model (stamped, so no pairing by arrival order is needed).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

import numpy as np

from ..config.schema import defaults
from ..control.model import duty_from_power, ModelParams
from ..experiments.metrics import compute_metrics, RunLog
from ..experiments.profiles import (named_profile, PAPER_EXPERIMENTS, profile_from_yaml,
                                    ProfileError)


class BagError(ValueError):
    """A bag that does not hold a run of the graph; the message says what is missing."""


def read_bag(path: str | Path) -> tuple[dict[str, list], dict]:
    """``{relative topic: [message, ...]}`` in bag order, and the run's parameter values."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import get_typestore, Stores
    typestore = get_typestore(Stores.ROS2_JAZZY)
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path} does not exist')
    with Reader(path) as reader:
        custom = getattr(reader.storage.metadata, 'custom', None) or {}
        values = {**defaults(), **json.loads(custom.get('scp_ros.values', '{}'))}
        ns = custom.get('scp_ros.namespace', '/').rstrip('/')
        topics: dict[str, list] = {}
        for conn, _, raw in reader.messages():
            name = (
                conn.topic[len(ns) + 1:]
                if ns and conn.topic.startswith(ns + '/')
                else conn.topic.lstrip('/')
            )
            topics.setdefault(name, []).append(typestore.deserialize_cdr(raw, conn.msgtype))
    return topics, values


def runlog_from_bag(path: str | Path, name: str | None = None, profile=None) -> RunLog:
    """
    Read the :class:`RunLog` of a recorded run from its bag.

    ``profile`` gives the steady-state windows; by default the one named by the recorder's
    ``recorder.profile``.
    """
    topics, v = read_bag(path)
    truth = np.array([m.data for m in topics.get('sim/ground_truth', [])], dtype=float)
    state = np.array([m.data for m in topics.get('controller/state', [])], dtype=float)
    if truth.size == 0 or state.size == 0:
        raise BagError(f'{path}: needs sim/ground_truth and controller/state messages')
    Ts = 1.0 / v['sample_rate']
    t0 = truth[0, 0]            # 0 in lockstep; the start's ROS time in wall-clock runs
    truth[:, 0] -= t0
    state[:, 0] -= t0
    by_sample: dict[int, int] = {}
    for i, row in enumerate(state):
        by_sample.setdefault(int(round(row[0] / Ts)), i)     # the step, not a later zero command
    rows = [(j, by_sample[int(round(t / Ts))]) for j, t in enumerate(truth[:, 0])
            if int(round(t / Ts)) in by_sample]
    if not rows:
        raise BagError(f'{path}: no controller step matches a ground-truth sample time')
    ti, si = (np.array(x) for x in zip(*rows))
    g, s = truth[ti], state[si]
    duty = np.clip(duty_from_power(ModelParams.from_values(v), s[:, 4:6]), 0.0, 1.0)
    label = profile_name = v.get('recorder.profile') or ''
    if profile is None and profile_name in PAPER_EXPERIMENTS:
        profile = named_profile(profile_name)
    length = float(g[-1, 0] - g[0, 0] + Ts)
    windows = []
    if profile is not None:
        windows = [(a, min(b, length)) for a, b in profile.steady_windows() if a < length]
    return RunLog(t=g[:, 0], theta=g[:, 1], theta_ref=s[:, 1], T1=g[:, 3], T2=g[:, 4],
                  T_sum_target=s[:, 2], stiffness=g[:, 5], stiffness_cmd=s[:, 3], duty=duty,
                  power=s[:, 4:6], solve_time_s=s[:, 6], name=name or label or Path(path).name,
                  T_max=v['model.T_max'], T_amb=v['model.T_amb'], steady_windows=windows,
                  solver=v['mpc.solver'], tde=bool(v['mpc.tde']), seed=int(v['plant.seed']),
                  fallback_count=int(np.sum(s[:, 7] == 1)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog='plot', description=__doc__.split('\n\n')[0])
    ap.add_argument('bag', help='bag directory written by the recorder node')
    ap.add_argument('--out', help='output directory (default: the directory holding the bag)')
    ap.add_argument('--name', help='run name for the files (default: the recorded profile name)')
    ap.add_argument(
        '--profile-file',
        help='profile YAML for the steady-state windows '
        "(default: the recorded paper experiment's)",
    )
    args = ap.parse_args(argv)
    try:
        profile = profile_from_yaml(args.profile_file) if args.profile_file else None
        log = runlog_from_bag(args.bag, args.name, profile)
    except (BagError, ProfileError) as exc:
        print(f'plot: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(args.bag).resolve().parent
    out.mkdir(parents=True, exist_ok=True)
    from ..experiments.plotting import plot_run
    metrics = compute_metrics(log)
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2))
    plot_run(log, out / f'{log.name}.png')
    log.save_npz(out / f'{log.name}.npz')
    print(json.dumps(metrics, indent=2))
    print(f'plot: {out / "metrics.json"}, {out / (log.name + ".png")}', file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
