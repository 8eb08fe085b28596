"""
The RevealNet network: colour back-projection, backbone, RPN, RoI pooling, heads and losses.

``build_model(config, anchors_vox)`` assembles a :class:`RevealNet` from its parts; the named
configurations are in :mod:`revealnet_core.model.config`.
"""
