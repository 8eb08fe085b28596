"""The training loop: exact resume, checkpoints, log, plot, and the train / anchors commands."""

import csv
import json
import os

import numpy as np
import pytest
import torch

from revealnet_core.data.crops import CropConfig
from revealnet_core.data.sample import save_sample
from revealnet_core.data.synthetic.scene import generate_scene, SceneConfig
from revealnet_core.model.checkpoint import load_checkpoint
from revealnet_core.model.config import get_config
from revealnet_core.train import train, TrainConfig
from revealnet_ros.cli import main as cli_main

CROPS = CropConfig(size_vox=(32, 32, 24), max_views=2)


@pytest.fixture(scope='module')
def data_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp('scenes')
    config = SceneConfig(render_width=160, render_height=120, num_frames=16, max_keyframes=8)
    for seed in (1, 2):
        save_sample(str(root / f'scene_{seed}.npz'), generate_scene(seed, config))
    return str(root)


def _train(data_dir, out, steps, resume=False):
    config = TrainConfig(steps=steps, num_workers=0, log_every=1, checkpoint_every_s=1e9)
    return train(
        get_config('lite'),
        config,
        data_dir,
        str(out),
        resume=resume,
        crop_config=CROPS,
        progress=False,
        threads=1,
    )


def test_resume_continues_exactly(data_dir, tmp_path):
    straight = _train(data_dir, tmp_path / 'a', 4)
    assert straight['step'] == 4 and np.isfinite(straight['last_losses']['total'])
    first = _train(data_dir, tmp_path / 'b', 2)
    assert first['step'] == 2 and load_checkpoint(first['checkpoint'])['step'] == 2
    with pytest.raises(ValueError, match='last.pt exists'):
        _train(data_dir, tmp_path / 'b', 4)
    resumed = _train(data_dir, tmp_path / 'b', 4, resume=True)
    assert resumed['step'] == 4
    a = load_checkpoint(straight['checkpoint'])
    b = load_checkpoint(resumed['checkpoint'])
    assert a['step'] == b['step'] == 4
    np.testing.assert_allclose(a['anchors_vox'].numpy(), b['anchors_vox'].numpy())
    for name, value in a['model'].items():
        torch.testing.assert_close(value, b['model'][name], rtol=1e-4, atol=1e-5, msg=name)
    assert resumed['last_losses']['total'] == pytest.approx(
        straight['last_losses']['total'], rel=1e-4
    )
    with open(tmp_path / 'b' / 'log.csv') as f:
        steps = [int(r['step']) for r in csv.DictReader(f)]
    assert steps == [1, 2, 3, 4]
    assert os.path.getsize(tmp_path / 'b' / 'losses.png') > 1000
    assert 'optimizer' in b and b['train_config']['optimizer'] == 'adam'


def test_resume_restarts_the_rate_and_sets_the_iou_loss(data_dir, tmp_path):
    first = _train(data_dir, tmp_path, 2)
    assert load_checkpoint(first['checkpoint'])['config']['completion_iou_loss_weight'] == 0.0
    config = TrainConfig(
        steps=4,
        num_workers=0,
        log_every=1,
        checkpoint_every_s=1e9,
        lr=2e-4,
        lr_decay_steps=4,
        completion_iou_loss_weight=0.5,
    )
    train(
        get_config('lite'),
        config,
        data_dir,
        str(tmp_path),
        resume=True,
        crop_config=CROPS,
        progress=False,
        threads=1,
    )
    state = load_checkpoint(str(tmp_path / 'last.pt'))
    assert state['step'] == 4 and state['config']['completion_iou_loss_weight'] == 0.5
    with open(tmp_path / 'log.csv') as f:
        rates = [float(r['lr']) for r in csv.DictReader(f)]
    # The rate after each step: Adam's 1e-3, the restart at 2e-4, then x0.1 at step 4.
    assert rates == pytest.approx([1e-3, 1e-3, 2e-4, 2e-5])
    assert state['optimizer']['param_groups'][0]['lr'] == pytest.approx(2e-5)


def test_train_and_anchors_commands(data_dir, tmp_path):
    anchors = tmp_path / 'anchors.json'
    assert cli_main(['anchors', '--data', data_dir, '--out', str(anchors), '--k', '3']) == 0
    values = json.loads(anchors.read_text())['anchors_vox']
    assert len(values) == 3 and all(v > 0 for a in values for v in a)
    with pytest.raises(ValueError, match='no scene files'):
        cli_main(['anchors', '--data', str(tmp_path), '--out', str(anchors)])
    out = tmp_path / 'run'
    assert (
        cli_main(
            [
                'train',
                '--data',
                data_dir,
                '--out',
                str(out),
                '--steps',
                '1',
                '--workers',
                '1',
                '--anchors',
                str(anchors),
                '--no-color',
                '--optimizer',
                'sgd',
                '--threads',
                '1',
            ]
        )
        == 0
    )
    state = load_checkpoint(str(out / 'last.pt'))
    assert state['step'] == 1 and state['config']['use_color'] is False
    assert state['train_config']['optimizer'] == 'sgd' and state['train_config']['lr'] == 0.005
    np.testing.assert_allclose(state['anchors_vox'].numpy(), np.asarray(values), atol=1e-3)
