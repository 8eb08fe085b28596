"""
Training of RevealNet: the settings, the builders of a run, the loop and its command.

:mod:`~revealnet_core.training.config` holds :class:`TrainConfig`, the single source of the
training defaults (light: no torch import, so the command line can show them);
:mod:`~revealnet_core.training.data` the crops as tensors (the DataLoader of a rank, the
validation crops); :mod:`~revealnet_core.training.builders` the model, optimizer and scheduler
of a new or resumed run; :mod:`~revealnet_core.training.loop` one optimisation step, the loop
and :func:`~revealnet_core.training.loop.train`;
:mod:`~revealnet_core.training.callbacks` the per-step callbacks (validation and ``best.pt``,
``log.csv``, progress bar, ``last.pt``) and the SIGINT / SIGTERM stop request;
:mod:`~revealnet_core.training.train_cli` the ``revealnet train`` command. Nothing is imported
here, so importing the light modules does not load torch.
"""
