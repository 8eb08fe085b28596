"""The node's parameter table (derived from the config dataclasses) and config/revealnet.yaml."""

import os

import pytest
import yaml

from revealnet_core.fusion import KeyframeConfig, TSDFConfig
from revealnet_core.inference import InferenceConfig
from revealnet_core.pipeline import SessionConfig
from revealnet_ros.frame_sync import SyncConfig
from revealnet_ros.node_config import (
    help_text,
    NodeConfig,
    parameter_descriptor,
    parameter_table,
    parameters_yaml,
)

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _flatten(tree: dict, prefix: str = '') -> dict:
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f'{prefix}{key}.'))
        else:
            out[prefix + key] = value
    return out


def test_node_config_is_composed_of_the_core_configs():
    config = NodeConfig()
    assert config.session == SessionConfig()
    assert config.session.tsdf == TSDFConfig() and config.session.keyframes == KeyframeConfig()
    assert config.inference == InferenceConfig() and config.sync == SyncConfig()


def test_table_defaults_are_the_dataclass_defaults():
    table = parameter_table()
    names = [p.name for p in table]
    assert len(set(names)) == len(names)
    assert NodeConfig().values() == {p.name: p.default for p in table}
    for p in table:
        assert p.setting.description.strip(), p.name
        assert type(p.default) is p.type, p.name
    # the core's settings appear under their group, the node's at the top level
    assert {'tsdf.voxel_size_m', 'keyframes.max_keyframes', 'sync.slop_s'} <= set(names)
    assert {'inference.score_threshold', 'inference.augmentations', 'world_frame'} <= set(names)


def test_yaml_is_what_the_generator_writes():
    with open(os.path.join(REPO, 'config', 'revealnet.yaml')) as f:
        text = f.read()
    # the shipped file is exactly what the table generates (descriptions included); regenerate
    # it with: python -c "from revealnet_ros.node_config import parameters_yaml; ..."
    assert text == parameters_yaml()
    values = _flatten(yaml.safe_load(text)['/**']['ros__parameters'])
    table = {p.name: p for p in parameter_table()}
    assert list(values) == list(table)
    for name, value in values.items():
        assert value == table[name].default and type(value) is table[name].type, name


def test_from_values_converts_ints_and_rejects_unknown():
    config = NodeConfig.from_values({'tsdf.voxel_size_m': 1, 'queue_size': 3})
    assert config.session.tsdf.voxel_size_m == 1.0
    assert isinstance(config.session.tsdf.voxel_size_m, float)
    assert config.queue_size == 3
    assert config.session.tsdf.max_depth_m == TSDFConfig().max_depth_m  # others: defaults
    assert NodeConfig.from_values({'inference.weights_path': ''}).inference.weights_path is None
    with pytest.raises(ValueError, match='unknown settings'):
        NodeConfig.from_values({'voxel_size_m': 0.05})
    with pytest.raises(ValueError, match='queue_size must be a int'):
        NodeConfig.from_values({'queue_size': 'many'})


@pytest.mark.parametrize(
    'bad, match',
    [
        ({'pose_type': 'tf'}, 'pose_type'),
        ({'input_qos_reliability': 'sometimes'}, 'input_qos_reliability'),
        ({'tsdf.voxel_size_m': 0.0}, 'voxel_size_m'),
        ({'queue_size': 0}, 'queue_size'),
        ({'sync.slop_s': -0.1}, 'slop_s'),
        ({'tsdf.min_depth_m': 5.0}, 'min_depth_m'),
        ({'world_frame': ''}, 'world_frame'),
        ({'inference.augmentations': 3}, 'augmentations must be one of'),
        ({'inference.score_threshold': 1.5}, 'score_threshold must be in'),
    ],
)
def test_invalid_values_raise(bad, match):
    with pytest.raises(ValueError, match=match):
        NodeConfig.from_values(bad)


def test_descriptors_carry_ranges_and_read_only():
    table = {p.name: p for p in parameter_table()}
    voxel = parameter_descriptor(table['tsdf.voxel_size_m'])
    assert voxel.read_only and voxel.description
    assert voxel.floating_point_range[0].from_value == 0.001
    queue = parameter_descriptor(table['queue_size'])
    assert (queue.integer_range[0].from_value, queue.integer_range[0].to_value) == (1, 1000)
    pose = parameter_descriptor(table['pose_type'])
    assert 'transform_stamped' in pose.additional_constraints
    live = [name for name, p in table.items() if p.setting.live]
    assert 'inference.score_threshold' in live and 'tsdf.voxel_size_m' not in live
    assert not parameter_descriptor(table['inference.score_threshold']).read_only
    assert 'tsdf.voxel_size_m (default 0.0469; [0.001, 1], read-only)' in help_text()
