"""RevealNet core: geometry, TSDF fusion, data, network, training, evaluation, inference."""

__version__ = '0.1.0'
