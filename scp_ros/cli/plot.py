"""
``plot BAG [--out DIR] [--without-tde BAG2]``: metrics and a paper-style figure of a recorded run.

A bag of the ROS graph (``recorder``) -> the offline runner's
:class:`scp_ros.experiments.metrics.RunLog`, metrics.json and paper-style figure.

Times are relative to the first sample. Rows are the samples of ``sim/ground_truth`` (true angle,
temperatures, stiffness) joined on the sample time with ``controller/state`` (setpoint, sum
target, stiffness command, powers, solve time, kappa), both read through their
:mod:`scp_ros.layouts`, and built into the log by :meth:`RunLog.from_rows` as the offline runner
does; duties are the controller's (``pwm_cmd``), recovered from its powers with the model
(stamped, so no pairing by arrival order is needed).

A bag of several joints (``joints`` in its recorded parameters) is split per joint
(:func:`scp_ros.layouts.unpack_rows`): each joint's log, with its own parameter values, goes to
``OUT/<joint>/`` (metrics.json and the figure ``<name>_<joint>.png``).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys


from ..config.schema import defaults, for_joint
from ..experiments.metrics import compute_metrics, missing_samples, RunLog, tde_ablation_metrics
from ..experiments.profiles import (named_profile, PAPER_EXPERIMENTS, profile_from_yaml,
                                    ProfileError)
from ..layouts import ControllerState, GroundTruth, LayoutError, unpack_rows


class BagError(ValueError):
    """A bag that does not hold a run of the graph; the message says what is missing."""


def read_bag(path: str | Path) -> tuple[dict[str, list], dict]:
    """``{relative topic: [message, ...]}`` in bag order, and the run's parameter values."""
    from rosbags.rosbag2 import Reader, ReaderError
    from rosbags.typesys import get_typestore, Stores
    typestore = get_typestore(Stores.ROS2_JAZZY)
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path} does not exist')
    topics: dict[str, list] = {}
    try:
        with Reader(path) as reader:
            custom = getattr(reader.storage.metadata, 'custom', None) or {}
            values = {**defaults(), **json.loads(custom.get('scp_ros.values', '{}'))}
            ns = custom.get('scp_ros.namespace', '/').rstrip('/')
            for conn, _, raw in reader.messages():
                name = (conn.topic[len(ns) + 1:] if ns and conn.topic.startswith(ns + '/')
                        else conn.topic.lstrip('/'))
                topics.setdefault(name, []).append(typestore.deserialize_cdr(raw, conn.msgtype))
    except (ReaderError, OSError) as exc:    # not a bag (no metadata.yaml, a file, broken)
        raise BagError(f'{path} is not a readable bag: {exc}') from None
    return topics, values


def joint_rows(messages: list, layout: type, joints: tuple[str, ...], path) -> list[list]:
    """
    Return each joint's rows (message data) of one topic's ``messages``.

    A single-joint bag (``joints`` empty) has one list, the messages' data as recorded (checked
    later); otherwise each message is split by :func:`scp_ros.layouts.unpack_rows`.
    """
    if not joints:
        return [[m.data for m in messages]]
    try:
        per_message = [unpack_rows(layout, [(d.label, int(d.size), int(d.stride))
                                            for d in m.layout.dim], m.data, joints)
                       for m in messages]
    except LayoutError as exc:
        raise BagError(f'{path}: {exc}') from None
    return [[rows[i].to_array() for rows in per_message] for i in range(len(joints))]


def runlogs_from_bag(path: str | Path, name: str | None = None,
                     profile=None) -> dict[str, RunLog]:
    """
    Read the :class:`RunLog` of each joint of a recorded run from its bag, by joint name.

    ``profile`` gives the steady-state windows; by default the one named by the recorder's
    ``recorder.profile``. A joint's log is named ``<name>_<joint>`` when the bag has ``joints``.
    """
    topics, v = read_bag(path)
    joints = tuple(v.get('joints') or ())
    truth = joint_rows(topics.get(GroundTruth.TOPIC, []), GroundTruth, joints, path)
    state = joint_rows(topics.get(ControllerState.TOPIC, []), ControllerState, joints, path)
    label = v.get('recorder.profile') or ''
    if profile is None and label in PAPER_EXPERIMENTS:
        profile = named_profile(label)
    name = name or label or Path(path).name
    if not joints:
        return {v['joint_name']: _runlog(path, truth[0], state[0], v, name, profile)}
    return {j: _runlog(path, truth[i], state[i], for_joint(v, j), f'{name}_{j}', profile)
            for i, j in enumerate(joints)}


def runlog_from_bag(path: str | Path, name: str | None = None, profile=None) -> RunLog:
    """Read the :class:`RunLog` of a recorded single-joint run (:func:`runlogs_from_bag`)."""
    logs = runlogs_from_bag(path, name, profile)
    if len(logs) != 1:
        raise BagError(f'{path}: a run of the joints {list(logs)}; read it per joint '
                       '(runlogs_from_bag)')
    return next(iter(logs.values()))


def _runlog(path, truth: list, state: list, v: dict, name: str, profile) -> RunLog:
    """Join one joint's ground truth and controller states on the sample time into its log."""
    if not truth or not state:
        raise BagError(f'{path}: needs {GroundTruth.TOPIC} and {ControllerState.TOPIC} messages')
    try:
        truth_t = GroundTruth.columns(truth)['t']
        columns = ControllerState.columns(state)
    except LayoutError as exc:
        raise BagError(f'{path}: {exc}') from None
    state_t, reference = columns['t'], columns['theta_ref']
    Ts = 1.0 / v['sample_rate']
    t0 = truth_t[0]            # 0 in lockstep; the start's ROS time in wall-clock runs
    by_sample: dict[int, int] = {}
    for i, t in enumerate(state_t):
        # the step, not a later zero command; a row without a reference (the stop's zero command,
        # a sample refused) has no tracking error to show
        if math.isfinite(reference[i]):
            by_sample.setdefault(int(round((t - t0) / Ts)), i)
    rows = [(j, by_sample[int(round((t - t0) / Ts))]) for j, t in enumerate(truth_t)
            if int(round((t - t0) / Ts)) in by_sample]
    if not rows:
        raise BagError(f'{path}: no controller step matches a ground-truth sample time')
    return RunLog.from_rows([truth[j] for j, _ in rows], [state[i] for _, i in rows], v,
                            name=name, profile=profile, t0=t0)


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
    ap.add_argument('--without-tde', metavar='BAG2',
                    help='tde_ablation: BAG is the run with TDE, BAG2 the one without; '
                    'metrics.json combines both as `experiment tde_ablation` does')
    args = ap.parse_args(argv)
    try:
        profile = profile_from_yaml(args.profile_file) if args.profile_file else None
        logs = runlogs_from_bag(args.bag, args.name, profile)
        without = (runlogs_from_bag(args.without_tde, None, profile) if args.without_tde
                   else None)
        if without is not None and list(without) != list(logs):
            raise BagError(f'{args.without_tde}: the joints {list(without)}, but {args.bag} '
                           f'has {list(logs)}')
    except (BagError, ProfileError) as exc:
        print(f'plot: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path(args.bag).resolve().parent
    for joint, log in logs.items():
        where = out if len(logs) == 1 else out / joint   # a multi-joint bag: a folder per joint
        where.mkdir(parents=True, exist_ok=True)
        metrics = _write_run(log, where)
        other = None
        if without is not None:
            other = without[joint]
            other.name = f'{log.name}_without_tde'
            metrics = tde_ablation_metrics(metrics, _write_run(other, where))
        (where / 'metrics.json').write_text(json.dumps(metrics, indent=2))
        print(json.dumps(metrics, indent=2))
        for run in (log, other):
            gap = None if run is None else missing_samples(run.t)
            if gap:
                print(f'plot: WARNING: {run.name}: the bag misses {gap} of {gap + run.t.size} '
                      'samples (the recorder fell behind?); the metrics cover only the recorded '
                      'ones', file=sys.stderr)
        print(f'plot: {where / "metrics.json"}, {where / (log.name + ".png")}', file=sys.stderr)
    return 0


def _write_run(log: RunLog, out: Path) -> dict:
    """Write the figure and the npz of one run into ``out``; return its metrics."""
    from ..experiments.plotting import plot_run
    plot_run(log, out / f'{log.name}.png')
    log.save_npz(out / f'{log.name}.npz')
    return compute_metrics(log)


if __name__ == '__main__':
    sys.exit(main())
