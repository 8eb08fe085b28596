"""The node's parameter table, its frozen config, and config/revealnet.yaml."""

import dataclasses
import os

import pytest
import yaml

from revealnet_ros.node_config import NodeConfig, PARAMETER_NAMES, PARAMETERS, parameters_yaml

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_table_matches_dataclass():
    fields = dataclasses.fields(NodeConfig)
    assert [f.name for f in fields] == list(PARAMETER_NAMES)
    defaults = NodeConfig()
    for name, default, description in PARAMETERS:
        assert getattr(defaults, name) == default
        assert type(getattr(defaults, name)) is type(default), name
        assert description.strip(), name
    assert len(set(PARAMETER_NAMES)) == len(PARAMETER_NAMES)


def test_yaml_matches_declared_table():
    with open(os.path.join(REPO, 'config', 'revealnet.yaml')) as f:
        text = f.read()
    assert text.startswith('/**:\n  ros__parameters:\n')
    values = yaml.safe_load(text)['/**']['ros__parameters']
    assert list(values) == list(PARAMETER_NAMES)
    for name, default, _ in PARAMETERS:
        assert values[name] == default, name
        assert type(values[name]) is type(default), name
    # the shipped file is exactly what the table generates (descriptions included)
    assert text == parameters_yaml()


def test_from_values_converts_ints_and_rejects_unknown():
    config = NodeConfig.from_values({'voxel_size_m': 1, 'queue_size': 3})
    assert config.voxel_size_m == 1.0 and isinstance(config.voxel_size_m, float)
    assert config.queue_size == 3
    with pytest.raises(ValueError, match='unknown parameters'):
        NodeConfig.from_values({'voxel_size': 0.05})


@pytest.mark.parametrize(
    'bad, match',
    [
        ({'pose_type': 'tf'}, 'pose_type'),
        ({'input_qos_reliability': 'sometimes'}, 'input_qos_reliability'),
        ({'voxel_size_m': 0.0}, 'voxel_size_m'),
        ({'queue_size': 0}, 'queue_size'),
        ({'sync_slop_s': -0.1}, 'sync_slop_s'),
        ({'min_depth_m': 5.0}, 'min_depth_m'),
        ({'world_frame': ''}, 'world_frame'),
        ({'augmentations': 3}, 'augmentations must be 1, 2, 4 or 8'),
    ],
)
def test_invalid_values_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        NodeConfig(**bad)
