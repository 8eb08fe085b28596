"""
Training of RevealNet on random crops of generated (or real) scenes.

One crop per step and process; several processes (``torchrun``) train with DDP and no code
change: the process group is initialised when ``WORLD_SIZE`` is set, every rank draws its own
crops (seeded by ``(seed, rank, step)``) and gradients are averaged. Crops are sampled in a
DataLoader worker, so the CPU is never idle waiting for data. Randomness depends only on
``(seed, rank, step)``, so ``resume`` continues exactly where a checkpoint left off.

``TrainConfig.precision`` bf16 runs the colour encoder, backbone and completion head under
autocast (weights, optimizer state, losses and checkpoints stay fp32, so fp32 and bf16 runs
resume each other; :mod:`revealnet_core.model.precision`).

Outputs in ``out_dir``: ``last.pt`` (every ``checkpoint_every_s`` and at exit, SIGINT / SIGTERM
included), ``best.pt`` (lowest validation loss, with ``--val``), ``log.csv`` and ``losses.png``.

Structure: builders (:func:`load_or_build_model`, :func:`build_optimizer`,
:func:`build_scheduler`, :func:`build_data`, :func:`build_validation`, :func:`build_callbacks`),
one optimisation step (:func:`train_step`) and the loop in :func:`train`; what happens around
the steps is in :mod:`revealnet_core.training.callbacks`, the settings in
:class:`~revealnet_core.training.config.TrainConfig`.
"""

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
import glob
import math
import os
import signal
import time

import numpy as np
import torch

from revealnet_core.model.config import ModelConfig
from revealnet_core.model.precision import resolve_precision, to_memory_format
from revealnet_core.training.callbacks import (
    Callback,
    CheckpointCallback,
    CsvLogCallback,
    LOG_FIELDS,
    plot_losses,
    ProgressCallback,
    SignalStop,
    TrainState,
    ValidationCallback,
)
from revealnet_core.training.config import TrainConfig

__all__ = [
    'LOG_FIELDS',
    'TrainConfig',
    'batch_inputs',
    'build_callbacks',
    'build_data',
    'build_optimizer',
    'build_scheduler',
    'build_validation',
    'crop_to_tensors',
    'CropStream',
    'load_or_build_model',
    'run_loop',
    'plot_losses',
    'scene_paths',
    'train',
    'train_step',
    'validation_loss',
]


# ----------------------------------------------------------------------------- data
def crop_to_tensors(crop) -> dict:
    """A ``TrainingCrop`` as plain tensors (what the DataLoader worker hands over)."""
    kf = crop.keyframes
    return {
        'x': torch.from_numpy(np.ascontiguousarray(crop.input, dtype=np.float32))[None],
        'origin_m': torch.tensor(crop.grid.origin_m, dtype=torch.float64),
        'voxel_size_m': float(crop.grid.voxel_size_m),
        'images': torch.from_numpy(np.ascontiguousarray(kf.images)).permute(0, 3, 1, 2),
        'depths_m': torch.from_numpy(np.ascontiguousarray(kf.depths_m, dtype=np.float32)),
        'K': torch.from_numpy(np.ascontiguousarray(kf.K, dtype=np.float32)),
        'T_world_cam': torch.from_numpy(np.ascontiguousarray(kf.T_world_cam, dtype=np.float64)),
        'boxes_vox': torch.from_numpy(np.asarray(crop.boxes_vox, dtype=np.float32).reshape(-1, 6)),
        'classes': torch.from_numpy(np.asarray(crop.classes, dtype=np.int64).reshape(-1)),
        'complete': torch.from_numpy(np.ascontiguousarray(crop.complete, dtype=bool)),
    }


def batch_inputs(batch: dict, device):
    """``(x, views, targets)`` on ``device`` from :func:`crop_to_tensors` output."""
    from revealnet_core.model.color import ColorViews
    from revealnet_core.model.revealnet import Targets

    views = ColorViews(
        images=batch['images'].to(device).float() / 255.0,
        depths_m=batch['depths_m'].to(device),
        K=batch['K'].to(device),
        T_world_cam=batch['T_world_cam'].to(device),
        origin_m=tuple(float(v) for v in batch['origin_m']),
        voxel_size_m=float(batch['voxel_size_m']),
    )
    targets = Targets(
        batch['boxes_vox'].to(device), batch['classes'].to(device), batch['complete'].to(device)
    )
    return batch['x'].to(device), views, targets


class CropStream(torch.utils.data.IterableDataset):
    """Crops for steps ``start..stop-1`` in order; the crop of a step depends on its seed only."""

    def __init__(
        self, sample_paths: list[str], crop_config, seed: int, rank: int, start: int, stop: int
    ):
        super().__init__()
        self.sample_paths = list(sample_paths)
        self.crop_config = crop_config
        self.seed, self.rank, self.start, self.stop = seed, rank, start, stop

    def __iter__(self):
        from revealnet_core.data.crops import CropSampler

        info = torch.utils.data.get_worker_info()
        worker, workers = (info.id, info.num_workers) if info is not None else (0, 1)
        sampler = CropSampler(self.sample_paths, self.crop_config, seed=self.seed)
        for step in range(self.start + worker, self.stop, workers):
            rng = np.random.default_rng([self.seed, self.rank, step])
            yield step, crop_to_tensors(sampler.sample(rng))


def _worker_init(_):
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process handles Ctrl-C
    torch.set_num_threads(1)


def scene_paths(data_dir: str) -> list[str]:
    """Sorted ``*.npz`` scene files in a split directory; none is a ValueError naming it."""
    paths = sorted(glob.glob(os.path.join(data_dir, '*.npz')))
    if not paths:
        raise ValueError(f'no scene files (*.npz) in {data_dir}')
    return paths


def build_data(
    paths: list[str], crop_config, train_config: TrainConfig, rank: int, start: int
) -> torch.utils.data.DataLoader:
    """
    The training crops of this rank for steps ``start .. train_config.steps - 1``, in order, as
    ``(step, crop)`` pairs (``crop``: a :func:`crop_to_tensors` dict, unbatched), sampled in
    ``train_config.num_workers`` worker processes (0: in this one).
    """
    workers = train_config.num_workers
    return torch.utils.data.DataLoader(
        CropStream(paths, crop_config, train_config.seed, rank, start, train_config.steps),
        batch_size=None,
        num_workers=workers,
        worker_init_fn=_worker_init if workers else None,
        persistent_workers=False,
        prefetch_factor=2 if workers else None,
    )


def build_validation(val_dir: str, crop_config, train_config: TrainConfig) -> list[dict]:
    """``train_config.val_crops`` fixed validation crops (:func:`crop_to_tensors` dicts)."""
    from revealnet_core.data.crops import CropSampler

    sampler = CropSampler(scene_paths(val_dir), crop_config, seed=train_config.seed)
    return [
        crop_to_tensors(sampler.sample(np.random.default_rng([10**6, i])))
        for i in range(train_config.val_crops)
    ]


# ----------------------------------------------------------------------------- model, optimizer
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


# ----------------------------------------------------------------------------- training
def _distributed() -> tuple[int, int, int]:
    """Initialise the process group under torchrun; returns (rank, world_size, local_rank)."""
    world = int(os.environ.get('WORLD_SIZE', '1'))
    if 'WORLD_SIZE' in os.environ and not torch.distributed.is_initialized():
        backend = 'nccl' if torch.cuda.is_available() else 'gloo'
        torch.distributed.init_process_group(backend=backend)
    rank = int(os.environ.get('RANK', '0'))
    return rank, world, int(os.environ.get('LOCAL_RANK', '0'))


def _select_device(device: str, world: int, local_rank: int, threads: int | None) -> str:
    """The device of this process (``cuda:LOCAL_RANK`` under DDP); sets CPU threads alone."""
    if device.startswith('cuda') and world > 1:
        device = f'cuda:{local_rank}'
    if device.startswith('cuda'):
        torch.cuda.set_device(torch.device(device))
    elif world == 1:
        torch.set_num_threads(threads or max(1, os.cpu_count() or 1))
    return device


def _wrap_ddp(model: torch.nn.Module, world: int, local_rank: int, device: str):
    """``model`` itself, or wrapped in DDP when there are several processes."""
    if world == 1:
        return model
    return torch.nn.parallel.DistributedDataParallel(
        model,
        device_ids=[local_rank] if device.startswith('cuda') else None,
        find_unused_parameters=True,
    )


def _step_seed(seed: int, rank: int, step: int) -> int:
    return (seed * 1_000_003 + rank * 7919 + step) % (2**62)


def validation_loss(
    model, batches: list[dict], device, compute_dtype: torch.dtype = torch.float32
) -> float:
    """Mean total loss over fixed validation crops (the network in ``compute_dtype``)."""
    net = getattr(model, 'module', model)
    totals = []
    with torch.no_grad():
        for i, batch in enumerate(batches):
            x, views, targets = batch_inputs(batch, device)
            generator = torch.Generator().manual_seed(i)
            out = net(x, views, targets, generator=generator, compute_dtype=compute_dtype)
            totals.append(float(out['total']))
    return float(np.mean(totals)) if totals else float('nan')


def train_step(
    net,
    optimizer,
    scheduler,
    batch: dict,
    seed: int,
    device,
    grad_clip: float,
    compute_dtype: torch.dtype = torch.float32,
) -> dict[str, float]:
    """
    One optimisation step on one crop (a :func:`crop_to_tensors` dict): forward with the losses
    (torch and the network's samplers seeded by ``seed``; the bf16 parts of the network in
    ``compute_dtype``, the fp32 weights get fp32 gradients), backward, clipping of the gradients
    to a global L2 norm of ``grad_clip`` (<= 0: none), optimizer step, scheduler step. Returns
    the network's losses as floats (``'total'`` and its terms).
    """
    torch.manual_seed(seed)
    x, views, targets = batch_inputs(batch, device)
    generator = torch.Generator().manual_seed(seed)
    out = net(x, views, targets, generator=generator, compute_dtype=compute_dtype)
    optimizer.zero_grad(set_to_none=True)
    out['total'].backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(net.parameters(), grad_clip)
    optimizer.step()
    scheduler.step()
    return {k: float(v.detach()) for k, v in out.items()}


def run_loop(
    loader,
    step_fn: Callable[[int, dict], tuple[dict[str, float], float]],
    state: TrainState,
    callbacks: Sequence[Callback],
    stop: SignalStop,
) -> list[float]:
    """
    The training loop. For each ``(step, crop)`` of ``loader``: ``step_fn(step, crop)`` (the
    step's losses and the learning rate after it), ``state`` updated, every ``on_step``; ends
    after the last crop, a stop request or a non-finite total loss, then every ``on_end`` (an
    exception included). Returns the seconds of each ``step_fn`` call.
    """
    step_times = []
    state.t_start = time.time()
    try:
        for step_id, batch in loader:
            t0 = time.time()
            losses, lr = step_fn(step_id, batch)
            step_times.append(time.time() - t0)
            state.step, state.lr, state.losses, state.val_total = step_id + 1, lr, losses, None
            for callback in callbacks:
                callback.on_step(state)
            if stop.requested or not math.isfinite(losses['total']):
                break
    finally:
        for callback in callbacks:
            callback.on_end(state)
    return step_times


@dataclass
class _Saver:
    """Writes ``last.pt`` (and refreshes ``losses.png``) and ``best.pt`` of a run."""

    out_dir: str
    model: torch.nn.Module
    anchors: np.ndarray
    optimizer: torch.optim.Optimizer
    scheduler: torch.optim.lr_scheduler.LRScheduler
    train_dict: dict

    def _save(self, name: str, state: TrainState, resumable: bool) -> None:
        from revealnet_core.model.checkpoint import save_checkpoint

        save_checkpoint(
            os.path.join(self.out_dir, name),
            self.model,
            self.anchors,
            self.optimizer if resumable else None,
            self.scheduler if resumable else None,
            state.step,
            self.train_dict,
            extra={'best_val': state.best_val},
        )

    def last(self, state: TrainState) -> None:
        self._save('last.pt', state, resumable=True)
        csv_path = os.path.join(self.out_dir, 'log.csv')
        if os.path.exists(csv_path):
            plot_losses(csv_path, os.path.join(self.out_dir, 'losses.png'))

    def best(self, state: TrainState) -> None:
        self._save('best.pt', state, resumable=False)


def build_callbacks(
    saver: _Saver,
    train_config: TrainConfig,
    evaluate,
    start: int,
    rank: int,
    resume: bool,
    progress: bool,
) -> list[Callback]:
    """
    The callbacks of a run, in their order: validation (where ``evaluate`` is given: a function
    returning the validation loss), CSV log, progress bar, checkpoint; rank 0 writes the files.
    """
    callbacks: list[Callback] = []
    if evaluate is not None:
        callbacks.append(
            ValidationCallback(evaluate, train_config.val_every, train_config.steps, saver.best)
        )
    if rank == 0:
        csv_path = os.path.join(saver.out_dir, 'log.csv')
        callbacks.append(CsvLogCallback(csv_path, train_config.log_every, append=resume))
    desc = f'train {saver.model.config.name}'
    disable = rank != 0 or not progress
    callbacks.append(ProgressCallback(train_config.steps, start, desc, disable=disable))
    if rank == 0:
        callbacks.append(CheckpointCallback(saver.last, train_config.checkpoint_every_s))
    return callbacks


def train(
    model_config: ModelConfig,
    train_config: TrainConfig,
    data_dir: str,
    out_dir: str,
    device: str = 'cpu',
    resume: bool = False,
    val_dir: str | None = None,
    anchors_path: str | None = None,
    crop_config=None,
    progress: bool = True,
    threads: int | None = None,
    callbacks: Sequence[Callback] = (),
) -> dict:
    """
    Train (or resume); returns ``{'step', 'last_losses', 'checkpoint', 'interrupted',
    'seconds_per_step'}`` (``last_losses``: floats; ``seconds_per_step``: median, seconds).

    ``resume`` continues from ``out_dir/last.pt`` (model, optimizer, scheduler, step, anchors,
    configuration of that checkpoint); without it an existing ``last.pt`` is an error, so a run
    is never overwritten by accident. ``threads``: CPU threads (default all cores; on a machine
    shared with other jobs, fewer threads avoid OpenMP oversubscription, which is much slower).
    ``callbacks``: more :class:`Callback` objects, run after the run's own ones.
    """
    from revealnet_core.data.crops import CropConfig

    rank, world, local_rank = _distributed()
    previous_threads = torch.get_num_threads()
    device = _select_device(device, world, local_rank, threads)
    crop_config = crop_config or CropConfig()
    paths = scene_paths(data_dir)
    os.makedirs(out_dir, exist_ok=True)
    last_path = os.path.join(out_dir, 'last.pt')
    model, anchors, saved = load_or_build_model(
        model_config, train_config, paths, last_path, resume, anchors_path
    )
    model_config = model.config
    compute_dtype = resolve_precision(train_config.precision, device)
    model = to_memory_format(model.to(device), compute_dtype)
    saved = saved or {}
    optimizer = build_optimizer(model, train_config, model_config, saved.get('optimizer'))
    restart_lr = train_config.lr if resume else None
    scheduler = build_scheduler(optimizer, train_config, saved.get('scheduler'), restart_lr)
    best_val = float(saved.get('extra', {}).get('best_val', math.inf))
    state = TrainState(step=int(saved.get('step', 0)), best_val=best_val)
    net = _wrap_ddp(model, world, local_rank, device)
    val_batches = (
        build_validation(val_dir, crop_config, train_config) if val_dir and rank == 0 else []
    )
    loader = build_data(paths, crop_config, train_config, rank, state.step)
    train_dict = {
        **asdict(train_config),
        'optimizer': train_config.optimizer_name(model_config),
        'lr': train_config.learning_rate(model_config),
    }
    saver = _Saver(out_dir, model, anchors, optimizer, scheduler, train_dict)
    evaluate = (
        (lambda: validation_loss(net, val_batches, device, compute_dtype)) if val_batches else None
    )
    run_callbacks = build_callbacks(
        saver, train_config, evaluate, state.step, rank, resume, progress
    )
    run_callbacks += callbacks

    def step_fn(step_id: int, batch: dict) -> tuple[dict[str, float], float]:
        seed = _step_seed(train_config.seed, rank, step_id)
        losses = train_step(
            net,
            optimizer,
            scheduler,
            batch,
            seed,
            device,
            train_config.grad_clip,
            compute_dtype,
        )
        return losses, scheduler.get_last_lr()[0]

    with SignalStop(enabled=rank == 0 or world == 1) as stop:
        try:
            step_times = run_loop(loader, step_fn, state, run_callbacks, stop)
        finally:
            torch.set_num_threads(previous_threads)
    if state.losses and not math.isfinite(state.losses['total']):
        raise FloatingPointError(f'loss became {state.losses["total"]} at step {state.step}')
    return {
        'step': state.step,
        'last_losses': state.losses,
        'checkpoint': last_path,
        'interrupted': stop.requested,
        'seconds_per_step': float(np.median(step_times)) if step_times else float('nan'),
    }
