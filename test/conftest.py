"""Shared fixtures: the shipped config, and small params files written on the fly."""
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / 'config' / 'scp_joint.yaml'


@pytest.fixture
def config_path() -> Path:
    return CONFIG


@pytest.fixture
def write_params(tmp_path):
    """Write a params file: the shipped one with ``changes`` (dotted names) applied under /**."""
    def _write(changes: dict, name: str = 'params.yaml', section: str = '/**') -> Path:
        doc = yaml.safe_load(CONFIG.read_text())
        params = doc.setdefault(section, {}).setdefault('ros__parameters', {})
        for dotted, value in changes.items():
            node = params
            *parents, leaf = dotted.split('.')
            for p in parents:
                node = node.setdefault(p, {})
            node[leaf] = value
        path = tmp_path / name
        path.write_text(yaml.safe_dump(doc))
        return path
    return _write


@pytest.fixture
def graph(tmp_path):
    """Make node graphs (:class:`graph_util.Graph`, one ROS domain each), all stopped after."""
    from graph_util import Graph
    graphs = []

    def make(domain: int):
        g = Graph(tmp_path, domain)
        graphs.append(g)
        return g
    yield make
    for g in graphs:
        g.stop()
