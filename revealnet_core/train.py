"""
Training of RevealNet on random crops of generated (or real) scenes.

One crop per step and process; several processes (``torchrun``) train with DDP and no code
change: the process group is initialised when ``WORLD_SIZE`` is set, every rank draws its own
crops (seeded by ``(seed, rank, step)``) and gradients are averaged. Crops are sampled in a
DataLoader worker, so the CPU is never idle waiting for data. Randomness depends only on
``(seed, rank, step)``, so ``resume`` continues exactly where a checkpoint left off.

Outputs in ``out_dir``: ``last.pt`` (every ``checkpoint_every_s`` and at exit, SIGINT / SIGTERM
included), ``best.pt`` (lowest validation loss, with ``--val``), ``log.csv`` and ``losses.png``.
"""

import csv
from dataclasses import asdict, dataclass, replace
import glob
import math
import os
import signal
import time

import numpy as np
import torch

from revealnet_core.model.config import ModelConfig

LOG_FIELDS = (
    'step',
    'time_s',
    'lr',
    'objectness',
    'box',
    'class',
    'completion',
    'proxy',
    'total',
    'val_total',
)


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 20000
    # 'sgd' (the paper: lr 0.005, momentum 0.9) or 'adam'. None picks adam for 'lite': with one
    # small crop per step on a CPU, SGD at the paper's rate needs ~10x more steps to get the
    # completion head off the ground, Adam (lr 1e-3) converges within a CPU-hour budget.
    optimizer: str | None = None
    lr: float | None = None  # None: 0.005 for sgd, 0.001 for adam
    # On resume, an explicit ``lr`` restarts at that rate (else the saved rate goes on).
    momentum: float = 0.9
    weight_decay: float = 0.0
    lr_decay_steps: int = 100_000  # step decay (paper: x0.1 every 100k of 200k steps)
    lr_decay_gamma: float = 0.1
    grad_clip: float = 10.0
    checkpoint_every_s: float = 300.0
    log_every: int = 10
    val_every: int = 500
    val_crops: int = 8
    seed: int = 0
    num_workers: int = 1
    # Replaces the model configuration's completion_iou_loss_weight (new or resumed run); None
    # keeps it. Stored in the checkpoint's configuration like every model field.
    completion_iou_loss_weight: float | None = None

    def optimizer_name(self, model_config: ModelConfig) -> str:
        name = self.optimizer or ('adam' if model_config.name == 'lite' else 'sgd')
        if name not in ('sgd', 'adam'):
            raise ValueError(f"optimizer must be 'sgd' or 'adam', got {name!r}")
        return name

    def learning_rate(self, model_config: ModelConfig) -> float:
        if self.lr is not None:
            return self.lr
        return 0.005 if self.optimizer_name(model_config) == 'sgd' else 0.001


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


# ----------------------------------------------------------------------------- logging
def plot_losses(csv_path: str, png_path: str) -> None:
    """Loss curves (log scale, moving average over 20 logged points) from ``log.csv``."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    steps = np.array([float(r['step']) for r in rows])
    fig, ax = plt.subplots(figsize=(8, 5))
    for name in ('objectness', 'box', 'class', 'completion', 'proxy', 'total', 'val_total'):
        vals = np.array(
            [float(r[name]) if r.get(name) not in (None, '') else np.nan for r in rows]
        )
        ok = np.isfinite(vals) & (vals > 0)
        if not ok.any():
            continue
        s, v = steps[ok], vals[ok]
        if name != 'val_total' and len(v) >= 5:
            w = min(20, len(v))
            v = np.convolve(v, np.ones(w) / w, mode='valid')
            s = s[w - 1 :]
        ax.plot(s, v, label=name, linestyle='--' if name == 'val_total' else '-')
    ax.set_yscale('log')
    ax.set_xlabel('step')
    ax.set_ylabel('loss')
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(png_path, dpi=100)
    plt.close(fig)


# ----------------------------------------------------------------------------- training
def _distributed() -> tuple[int, int, int]:
    """Initialise the process group under torchrun; returns (rank, world_size, local_rank)."""
    world = int(os.environ.get('WORLD_SIZE', '1'))
    if 'WORLD_SIZE' in os.environ and not torch.distributed.is_initialized():
        backend = 'nccl' if torch.cuda.is_available() else 'gloo'
        torch.distributed.init_process_group(backend=backend)
    rank = int(os.environ.get('RANK', '0'))
    return rank, world, int(os.environ.get('LOCAL_RANK', '0'))


def _step_seed(seed: int, rank: int, step: int) -> int:
    return (seed * 1_000_003 + rank * 7919 + step) % (2**62)


def validation_loss(model, batches: list[dict], device) -> float:
    """Mean total loss over fixed validation crops."""
    net = getattr(model, 'module', model)
    totals = []
    with torch.no_grad():
        for i, batch in enumerate(batches):
            x, views, targets = batch_inputs(batch, device)
            out = net(x, views, targets, generator=torch.Generator().manual_seed(i))
            totals.append(float(out['total']))
    return float(np.mean(totals)) if totals else float('nan')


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
) -> dict:
    """
    Train (or resume) and return ``{'step', 'last_losses', 'checkpoint', 'seconds_per_step'}``.

    ``resume`` continues from ``out_dir/last.pt`` (model, optimizer, scheduler, step, anchors,
    configuration of that checkpoint); without it an existing ``last.pt`` is an error, so a run
    is never overwritten by accident. ``threads``: CPU threads (default all cores; on a machine
    shared with other jobs, fewer threads avoid OpenMP oversubscription, which is much slower).
    """
    from tqdm import tqdm

    from revealnet_core.data.crops import CropConfig, CropSampler
    from revealnet_core.model.anchors import (
        box_sizes_from_samples,
        DEFAULT_ANCHORS_VOX,
        kmeans_anchors,
        load_anchors,
    )
    from revealnet_core.model.checkpoint import (
        load_checkpoint,
        model_from_checkpoint,
        save_checkpoint,
    )
    from revealnet_core.model.revealnet import build_model

    rank, world, local_rank = _distributed()
    previous_threads = torch.get_num_threads()
    if device.startswith('cuda') and world > 1:
        device = f'cuda:{local_rank}'
    if device.startswith('cuda'):
        torch.cuda.set_device(torch.device(device))
    elif world == 1:
        torch.set_num_threads(threads or max(1, os.cpu_count() or 1))
    crop_config = crop_config or CropConfig()
    paths = scene_paths(data_dir)
    os.makedirs(out_dir, exist_ok=True)
    last_path = os.path.join(out_dir, 'last.pt')
    csv_path = os.path.join(out_dir, 'log.csv')
    state = None
    if resume:
        state = load_checkpoint(last_path)
        model, anchors = model_from_checkpoint(state, 'cpu', last_path)
        model_config = model.config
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
        model_config = model.config
    model.to(device)
    opt_name = train_config.optimizer_name(model_config)
    lr = train_config.learning_rate(model_config)
    if opt_name == 'sgd':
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
    scheduler = torch.optim.lr_scheduler.StepLR(
        optimizer, train_config.lr_decay_steps, train_config.lr_decay_gamma
    )
    start = 0
    best_val = float('inf')
    if state is not None:
        if 'optimizer' in state:
            optimizer.load_state_dict(state['optimizer'])
        if 'scheduler' in state:
            scheduler.load_state_dict(state['scheduler'])
            # The decay schedule given now wins over the one saved (a resumed run may shorten it).
            scheduler.step_size = train_config.lr_decay_steps
            scheduler.gamma = train_config.lr_decay_gamma
        if train_config.lr is not None:  # warm restart at the rate asked for
            for group in optimizer.param_groups:
                group['lr'] = train_config.lr
            scheduler.base_lrs = [train_config.lr] * len(optimizer.param_groups)
            scheduler._last_lr = [train_config.lr] * len(optimizer.param_groups)
        start = int(state['step'])
        best_val = float(state.get('extra', {}).get('best_val', float('inf')))
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model,
            device_ids=[local_rank] if device.startswith('cuda') else None,
            find_unused_parameters=True,
        )
    val_batches = []
    if val_dir and rank == 0:
        val_sampler = CropSampler(scene_paths(val_dir), crop_config, seed=train_config.seed)
        val_batches = [
            crop_to_tensors(val_sampler.sample(np.random.default_rng([10**6, i])))
            for i in range(train_config.val_crops)
        ]
    loader = torch.utils.data.DataLoader(
        CropStream(paths, crop_config, train_config.seed, rank, start, train_config.steps),
        batch_size=None,
        num_workers=train_config.num_workers,
        worker_init_fn=_worker_init if train_config.num_workers else None,
        persistent_workers=False,
        prefetch_factor=2 if train_config.num_workers else None,
    )

    stop = {'signal': None}

    def on_signal(signum, _frame):
        stop['signal'] = signum

    old_handlers = {}
    if rank == 0 or world == 1:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old_handlers[sig] = signal.signal(sig, on_signal)

    train_dict = {**asdict(train_config), 'optimizer': opt_name, 'lr': lr}

    def checkpoint(step_done: int) -> None:
        if rank != 0:
            return
        save_checkpoint(
            last_path,
            model,
            anchors,
            optimizer,
            scheduler,
            step_done,
            train_dict,
            extra={'best_val': best_val},
        )
        if os.path.exists(csv_path):
            plot_losses(csv_path, os.path.join(out_dir, 'losses.png'))

    new_csv = rank == 0 and (not resume or not os.path.exists(csv_path))
    csv_file = open(csv_path, 'w' if new_csv else 'a', newline='') if rank == 0 else None
    writer = csv.DictWriter(csv_file, LOG_FIELDS) if csv_file else None
    if new_csv:
        writer.writeheader()
    bar = tqdm(
        total=train_config.steps,
        initial=start,
        disable=(rank != 0) or not progress,
        dynamic_ncols=True,
        desc=f'train {model_config.name}',
    )
    running = {}
    last_losses = {}
    step = start
    t_start = time.time()
    t_ckpt = time.time()
    step_times = []
    try:
        for step_id, batch in loader:
            t0 = time.time()
            seed = _step_seed(train_config.seed, rank, step_id)
            torch.manual_seed(seed)
            x, views, targets = batch_inputs(batch, device)
            out = net(x, views, targets, generator=torch.Generator().manual_seed(seed))
            optimizer.zero_grad(set_to_none=True)
            out['total'].backward()
            if train_config.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(model.parameters(), train_config.grad_clip)
            optimizer.step()
            scheduler.step()
            step = step_id + 1
            step_times.append(time.time() - t0)
            last_losses = {k: float(v.detach()) for k, v in out.items()}
            for k in ('objectness', 'box', 'class', 'completion', 'proxy', 'total'):
                v = last_losses[k]
                running[k] = v if k not in running else 0.95 * running[k] + 0.05 * v
            val_total = ''
            if val_batches and (step % train_config.val_every == 0 or step == train_config.steps):
                val_total = validation_loss(net, val_batches, device)
                if val_total < best_val:
                    best_val = val_total
                    save_checkpoint(
                        os.path.join(out_dir, 'best.pt'),
                        model,
                        anchors,
                        None,
                        None,
                        step,
                        train_dict,
                        extra={'best_val': best_val},
                    )
            if writer and (step % train_config.log_every == 0 or val_total != ''):
                writer.writerow(
                    {
                        'step': step,
                        'time_s': round(time.time() - t_start, 2),
                        'lr': optimizer.param_groups[0]['lr'],
                        **{k: round(last_losses[k], 5) for k in LOG_FIELDS[3:9]},
                        'val_total': val_total if val_total == '' else round(val_total, 5),
                    }
                )
                csv_file.flush()
            bar.update(1)
            bar.set_postfix({k[:4]: f'{v:.3f}' for k, v in running.items()}, refresh=False)
            if time.time() - t_ckpt > train_config.checkpoint_every_s:
                checkpoint(step)
                t_ckpt = time.time()
            if stop['signal'] is not None or not math.isfinite(last_losses['total']):
                break
    finally:
        bar.close()
        if csv_file:
            csv_file.close()
        checkpoint(step)
        for sig, handler in old_handlers.items():
            signal.signal(sig, handler)
        torch.set_num_threads(previous_threads)
    if last_losses and not math.isfinite(last_losses['total']):
        raise FloatingPointError(f'loss became {last_losses["total"]} at step {step}')
    return {
        'step': step,
        'last_losses': last_losses,
        'checkpoint': last_path,
        'interrupted': stop['signal'] is not None,
        'seconds_per_step': float(np.median(step_times)) if step_times else float('nan'),
    }
