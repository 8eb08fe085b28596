"""A node whose volume_path cannot be read starts empty and never overwrites that file."""

import pytest

pytestmark = pytest.mark.slow


def test_unreadable_volume_is_never_overwritten(start_node, node_params, graph, tmp_path):
    path = tmp_path / 'room.npz'
    path.write_bytes(b"not a volume, but maybe the only copy of someone's map")
    before = path.read_bytes()
    process = start_node(dict(node_params, volume_path=str(path)), name='unreadable_volume')
    try:
        assert 'could not resume from' in process.log()
        response, _ = graph.call('save')
        assert not response.success and 'not overwriting' in response.message
        assert path.read_bytes() == before
        assert process.alive()
    finally:
        process.stop()
