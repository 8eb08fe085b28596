"""A node never loses the map: an unreadable volume_path is kept, a callback bug is contained."""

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


def test_an_exception_in_a_callback_is_counted_and_contained(ros_env, monkeypatch):
    import rclpy
    from rclpy.parameter import Parameter

    from revealnet_ros.node import RevealNetNode

    for key, value in ros_env.items():
        monkeypatch.setenv(key, value)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = RevealNetNode(
        context=context,
        parameter_overrides=[Parameter('untrained_model', value=True)],
    )
    try:

        def broken(msg):
            raise KeyError('a bug')

        guarded = node._guarded(broken, 'color/image')
        assert guarded(object()) is None  # nothing reaches the executor
        assert guarded(object()) is None
        assert node.session.snapshot().dropped['internal_error'] == 2
        from std_srvs.srv import Trigger

        def broken_service(request, response):
            raise RuntimeError('worse')

        response = node._guarded(broken_service, '~/reset')(Trigger.Request(), Trigger.Response())
        assert not response.success and 'RuntimeError: worse' in response.message
        assert node.session.snapshot().dropped['internal_error'] == 3
        # A timer that fires while the context shuts down: not an internal error, not logged.
        guarded = node._guarded(broken, 'diagnostics timer')
        rclpy.shutdown(context=context)
        assert guarded(object()) is None
        assert node.session.snapshot().dropped['internal_error'] == 3
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
