"""
The model, optimizer and learning-rate scheduler of a training run, new or resumed.
"""

from dataclasses import replace
import os

import numpy as np
import torch

from revealnet_core.model.config import ModelConfig
from revealnet_core.training.config import TrainConfig


def load_or_build_model(
    model_config: ModelConfig,
    train_config: TrainConfig,
    paths: list[str],
    last_path: str,
    resume: bool,
    anchors_path: str | None = None,
) -> tuple[torch.nn.Module, np.ndarray, dict | None]:
    """
    ``(model, anchors_vox (A, 3) float32, checkpoint or None)``, the model on the CPU.

    ``resume``: the model, anchors and configuration of the checkpoint ``last_path`` (returned
    too, for the optimizer, scheduler and step). Else a new model of ``model_config`` (seeded by
    ``train_config.seed``) with the anchors of ``anchors_path`` or k-means over the boxes of
    ``paths``; an existing ``last_path`` is a ValueError, so a run is never overwritten. Either
    way ``train_config.completion_iou_loss_weight``, where set, replaces the model's.
    """
    from revealnet_core.model.anchors import (
        box_sizes_from_samples,
        DEFAULT_ANCHORS_VOX,
        kmeans_anchors,
        load_anchors,
    )
    from revealnet_core.model.checkpoint import load_checkpoint, model_from_checkpoint
    from revealnet_core.model.revealnet import build_model

    saved = None
    if resume:
        saved = load_checkpoint(last_path)
        model, anchors = model_from_checkpoint(saved, 'cpu', last_path)
    else:
        if os.path.exists(last_path):
            raise ValueError(f'{last_path} exists: pass resume=True (--resume) or a new --out')
        if anchors_path:
            anchors = load_anchors(anchors_path)
        else:
            try:
                anchors = kmeans_anchors(box_sizes_from_samples(paths), 9, seed=train_config.seed)
            except ValueError:
                anchors = DEFAULT_ANCHORS_VOX
        torch.manual_seed(train_config.seed)
        model = build_model(model_config, anchors)
    if train_config.completion_iou_loss_weight is not None:
        model.config = replace(
            model.config, completion_iou_loss_weight=train_config.completion_iou_loss_weight
        )
    return model, anchors, saved


def build_optimizer(
    model: torch.nn.Module,
    train_config: TrainConfig,
    model_config: ModelConfig,
    saved: dict | None = None,
) -> torch.optim.Optimizer:
    """
    SGD (with ``momentum``) or Adam over ``model``'s parameters, as
    :meth:`TrainConfig.optimizer_name` and :meth:`TrainConfig.learning_rate` say; ``saved``: an
    ``optimizer.state_dict()`` to go on from (moments and the saved learning rates).
    """
    lr = train_config.learning_rate(model_config)
    if train_config.optimizer_name(model_config) == 'sgd':
        optimizer = torch.optim.SGD(
            model.parameters(),
            lr=lr,
            momentum=train_config.momentum,
            weight_decay=train_config.weight_decay,
        )
    else:
        optimizer = torch.optim.Adam(
            model.parameters(), lr=lr, weight_decay=train_config.weight_decay
        )
    if saved is not None:
        optimizer.load_state_dict(saved)
    return optimizer


def build_scheduler(
    optimizer: torch.optim.Optimizer,
    train_config: TrainConfig,
    saved: dict | None = None,
    restart_lr: float | None = None,
) -> torch.optim.lr_scheduler.StepLR:
    """
    Step decay: the learning rate is multiplied by ``lr_decay_gamma`` at every multiple of
    ``lr_decay_steps`` steps (``scheduler.step()`` once per step, after ``optimizer.step()``).

    ``saved`` (a ``scheduler.state_dict()``, on resume): its step count and rate go on, under
    the decay schedule of ``train_config`` (a resumed run may change it). ``restart_lr`` (warm
    restart on resume): every param group goes on at this rate, the step count is the saved one,
    so the next decay comes at the same step as without a restart. The optimizer must hold its
    resumed state already.

    Public scheduler API only. A new ``StepLR``'s implicit first step is step 0, never a decay
    step, so it records the optimizer's rates as they are (``get_last_lr()``); a warm restart
    then takes only ``last_epoch`` from ``saved`` (torch's private counter behind its "step
    order" warning starts anew, the rates do not depend on it). ``StepLR(last_epoch=N)`` is
    not used: its implicit step goes on to step N + 1 and decays when that is a decay step.
    """
    if restart_lr is not None:
        for group in optimizer.param_groups:
            group['lr'] = restart_lr
    scheduler = torch.optim.lr_scheduler.StepLR(
        optimizer, train_config.lr_decay_steps, train_config.lr_decay_gamma
    )
    if restart_lr is not None:
        scheduler.base_lrs = [restart_lr] * len(optimizer.param_groups)
        if saved is not None:
            scheduler.last_epoch = int(saved['last_epoch'])
    elif saved is not None:
        scheduler.load_state_dict(saved)
        scheduler.step_size = train_config.lr_decay_steps
        scheduler.gamma = train_config.lr_decay_gamma
    return scheduler
