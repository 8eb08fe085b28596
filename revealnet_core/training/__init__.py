"""
Parts of the training loop of :mod:`revealnet_core.train`.

:mod:`~revealnet_core.training.config` holds :class:`TrainConfig`, the single source of the
training defaults (light: no torch import, so the command line can show them);
:mod:`~revealnet_core.training.callbacks` the per-step callbacks (validation and ``best.pt``,
``log.csv``, progress bar, ``last.pt``) and the SIGINT / SIGTERM stop request.
"""
