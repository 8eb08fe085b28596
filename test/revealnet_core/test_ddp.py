"""
Distributed training on the CPU: ``torchrun --nproc_per_node 2`` (gloo) against one process.

One DDP step averages the two ranks' gradients, so its update must equal a single-process
step on the mean loss of the same two crops (each rank's crop and seeds depend on
``(seed, rank, step)`` only). Checkpoints of either kind resume in the other.
"""

import csv
from dataclasses import replace
import os
import subprocess
import sys

import pytest
import torch

from revealnet_core.model.checkpoint import load_checkpoint
from revealnet_core.model.config import get_config
from revealnet_core.training.builders import load_or_build_model
from revealnet_core.training.data import batch_inputs, build_data, scene_paths
from revealnet_core.training.loop import _step_seed

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
from ddp_train import CONFIG, CROPS  # noqa: E402

pytestmark = pytest.mark.slow


def _torchrun(data_dir, out, steps, resume=False, nproc=2):
    env = {
        **os.environ,
        'OMP_NUM_THREADS': '1',
        'PYTHONPATH': ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''),
    }
    command = [
        sys.executable,
        '-m',
        'torch.distributed.run',
        '--standalone',
        f'--nproc_per_node={nproc}',
        os.path.join(HERE, 'ddp_train.py'),
        data_dir,
        str(out),
        str(steps),
    ] + (['--resume'] if resume else [])
    result = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return result


def _single(data_dir, out, steps, resume=False):
    from ddp_train import main

    assert main([data_dir, str(out), str(steps)] + (['--resume'] if resume else [])) == 0


def test_one_ddp_step_equals_one_step_on_both_crops(data_dir, tmp_path):
    _torchrun(data_dir, tmp_path / 'ddp', 1)
    after = load_checkpoint(str(tmp_path / 'ddp' / 'last.pt'))
    assert after['step'] == 1
    # The same initial model, anchors and crops in this process.
    config = replace(CONFIG, steps=1)
    paths = scene_paths(data_dir)
    model, _, _ = load_or_build_model(
        get_config('lite'), config, paths, str(tmp_path / 'x'), False
    )
    initial = {k: v.detach().clone() for k, v in model.state_dict().items()}
    model.zero_grad(set_to_none=True)
    crops = [next(iter(build_data(paths, CROPS, config, rank, 0))) for rank in (0, 1)]
    assert not torch.equal(crops[0][1]['x'], crops[1][1]['x'])  # the ranks' crops differ
    for rank, (step, batch) in enumerate(crops):
        assert step == 0
        seed = _step_seed(config.seed, rank, 0)
        torch.manual_seed(seed)
        x, views, targets = batch_inputs(batch, 'cpu')
        out = model(x, views, targets, generator=torch.Generator().manual_seed(seed))
        (out['total'] / 2).backward()  # DDP averages the ranks' gradients
    lr = config.lr
    compared = 0
    for name, param in model.named_parameters():
        if param.grad is None:
            continue
        expected = initial[name] - lr * param.grad  # SGD's first step (momentum buffer = grad)
        torch.testing.assert_close(after['model'][name], expected, rtol=1e-4, atol=1e-6, msg=name)
        compared += 1
    assert compared > 50
    moved = sum(
        float((after['model'][n] - initial[n]).abs().sum()) for n, _ in model.named_parameters()
    )
    assert moved > 0


def test_checkpoints_resume_between_ddp_and_one_process(data_dir, tmp_path):
    run = tmp_path / 'run'
    _torchrun(data_dir, run, 1)
    _single(data_dir, run, 2, resume=True)  # DDP checkpoint -> one process
    assert load_checkpoint(str(run / 'last.pt'))['step'] == 2
    _torchrun(data_dir, run, 3, resume=True)  # and back
    state = load_checkpoint(str(run / 'last.pt'))
    assert state['step'] == 3 and 'optimizer' in state
    with open(run / 'log.csv') as f:
        assert [int(r['step']) for r in csv.DictReader(f)] == [1, 2, 3]
