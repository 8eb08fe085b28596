"""
RevealNet checkpoints: plain tensors and primitive containers, loaded with ``weights_only=True``.

A checkpoint is a dict with ``format == 'revealnet-checkpoint'``, ``version``, ``model`` (state
dict), ``config`` (:meth:`ModelConfig.to_dict`), ``anchors_vox`` ``(A, 3)`` float32 tensor,
``class_names`` and, for training checkpoints, ``optimizer``, ``scheduler``, ``step``,
``train_config`` and ``rng`` (torch RNG state). Nothing in it is unpickled as an object, so a
weights file from elsewhere cannot run code.
"""

import os

import numpy as np
import torch

from revealnet_core.classes import CLASS_NAMES
from revealnet_core.io.atomic import atomic_write
from revealnet_core.model.config import ModelConfig
from revealnet_core.model.revealnet import build_model, RevealNet

FORMAT = 'revealnet-checkpoint'
VERSION = 1


def _write_state(path: str, state: dict) -> None:
    """``torch.save`` ``state`` to ``path`` whole or not at all, creating its folder."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_write(path) as f:
        torch.save(state, f)


def save_checkpoint(
    path: str,
    model: RevealNet,
    anchors_vox,
    optimizer=None,
    scheduler=None,
    step: int = 0,
    train_config: dict | None = None,
    extra: dict | None = None,
) -> None:
    """
    Write a checkpoint atomically (temporary file + rename, so an interrupted save never leaves
    a truncated file behind). ``model`` may be wrapped in DDP.
    """
    model = getattr(model, 'module', model)
    state = {
        'format': FORMAT,
        'version': VERSION,
        'model': {k: v.detach().cpu() for k, v in model.state_dict().items()},
        'config': model.config.to_dict(),
        'anchors_vox': torch.as_tensor(np.asarray(anchors_vox, dtype=np.float32)),
        'class_names': list(CLASS_NAMES),
        'step': int(step),
        'train_config': dict(train_config or {}),
        'rng': torch.get_rng_state(),
    }
    if optimizer is not None:
        state['optimizer'] = optimizer.state_dict()
    if scheduler is not None:
        state['scheduler'] = scheduler.state_dict()
    if extra:
        state['extra'] = dict(extra)
    _write_state(path, state)


def load_checkpoint(path: str, map_location='cpu') -> dict:
    """
    Read a checkpoint with ``torch.load(weights_only=True)``.

    Raises:
        FileNotFoundError: ``path`` does not exist (the message names it).
        ValueError: the file is corrupt, truncated or not a RevealNet checkpoint (names it).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f'RevealNet weights file not found: {path}')
    try:
        state = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch raises many types for corrupt / foreign / unsafe files
        raise ValueError(f'{path} is not a readable RevealNet checkpoint: {e}') from e
    if not isinstance(state, dict) or state.get('format') != FORMAT:
        raise ValueError(f'{path} is not a RevealNet checkpoint (missing format marker)')
    if state.get('version') != VERSION:
        raise ValueError(f'{path}: unsupported checkpoint version {state.get("version")}')
    for key in ('model', 'config', 'anchors_vox', 'class_names'):
        if key not in state:
            raise ValueError(f'{path} is not a complete RevealNet checkpoint: no {key!r}')
    if list(state['class_names']) != list(CLASS_NAMES):
        raise ValueError(
            f'{path}: trained for classes {state["class_names"]}, this code uses '
            f'{list(CLASS_NAMES)}'
        )
    return state


def model_from_checkpoint(
    state: dict, device='cpu', path: str = '<checkpoint>'
) -> tuple[RevealNet, np.ndarray]:
    """Build the model of a loaded checkpoint and load its weights; returns (model, anchors)."""
    try:
        config = ModelConfig.from_dict(dict(state['config']))
        anchors = state['anchors_vox'].numpy().astype(np.float32)
        model = build_model(config, anchors)
        model.load_state_dict(state['model'])
    except (ValueError, TypeError, RuntimeError, KeyError) as e:
        raise ValueError(f'{path}: checkpoint does not match the RevealNet model: {e}') from e
    bad = [
        name
        for name, t in model.state_dict().items()
        if t.is_floating_point() and not torch.isfinite(t).all()
    ]
    if bad or not np.isfinite(anchors).all():
        raise ValueError(
            f'{path}: non-finite weights (NaN or inf) in {bad[:5] or ["anchors_vox"]}'
            + (f' and {len(bad) - 5} more tensors' if len(bad) > 5 else '')
        )
    return model.to(device), anchors


def without_training_state(state: dict) -> dict:
    """``state`` without its optimizer, scheduler and RNG state (what a weights file keeps)."""
    return {k: v for k, v in state.items() if k not in ('optimizer', 'scheduler', 'rng')}


def export_weights(src: str, dst: str) -> None:
    """Copy a training checkpoint without optimizer / scheduler state (the shipped file)."""
    _write_state(dst, without_training_state(load_checkpoint(src)))


def average_weights(sources: list[str], dst: str, fractions: list[float] | None = None) -> None:
    """
    Write the weighted mean of the model weights of ``sources`` (checkpoints of one configuration
    and anchors, e.g. two points of one fine-tuning run; Wortsman et al. 2022, "Robust
    fine-tuning of zero-shot models", interpolate the weights before and after fine-tuning).

    ``fractions`` (default equal) must be non-negative and sum to 1. Everything but the floating
    point weights (step, optimizer, scheduler, RNG, integer buffers) comes from the last source:
    when that is a training checkpoint, the result resumes from its step with averaged weights.

    Raises:
        ValueError: fewer than two sources, bad fractions, or sources of different
            configurations, anchors or tensor names / shapes (names the file).
    """
    if len(sources) < 2:
        raise ValueError(f'averaging needs at least two checkpoints, got {len(sources)}')
    fractions = [1.0 / len(sources)] * len(sources) if fractions is None else list(fractions)
    if len(fractions) != len(sources):
        raise ValueError(f'{len(fractions)} fractions for {len(sources)} checkpoints')
    if min(fractions) < 0 or abs(sum(fractions) - 1.0) > 1e-6:
        raise ValueError(f'fractions must be >= 0 and sum to 1, got {fractions}')
    states = [load_checkpoint(path) for path in sources]
    last = states[-1]
    last_shapes = {k: tuple(v.shape) for k, v in last['model'].items()}
    for path, state in zip(sources, states):
        if state['config'] != last['config']:
            raise ValueError(f'{path}: model configuration differs from {sources[-1]}')
        if not torch.equal(state['anchors_vox'], last['anchors_vox']):
            raise ValueError(f'{path}: anchors differ from {sources[-1]}')
        if {k: tuple(v.shape) for k, v in state['model'].items()} != last_shapes:
            raise ValueError(f'{path}: weight names or shapes differ from {sources[-1]}')
    averaged = {}
    for name, tensor in last['model'].items():
        if tensor.is_floating_point():
            total = sum(f * s['model'][name].double() for f, s in zip(fractions, states))
            averaged[name] = total.to(tensor.dtype)
        else:
            averaged[name] = tensor
    _write_state(dst, dict(last, model=averaged))
