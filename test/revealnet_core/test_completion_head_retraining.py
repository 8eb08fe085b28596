"""The factorised completion head and its retraining on a frozen network (``train-head``)."""

import os
import signal

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from revealnet_core.data.crops import CropConfig
from revealnet_core.inference.predictor import DEFAULT_WEIGHTS, InferenceConfig, RevealNetPredictor
from revealnet_core.model.checkpoint import load_checkpoint, model_from_checkpoint
from revealnet_core.model.config import LITE, ModelConfig
from revealnet_core.model.conv import _conv3d_channels_last
from revealnet_core.model.heads import CompletionHead, FactorisedConv3d
from revealnet_core.training.completion_head import (
    build_head_cache,
    export_head_weights,
    load_cache,
    train_head,
)
from revealnet_core.training.config import HeadTrainConfig
from revealnet_ros.cli import main as cli_main

CROPS = CropConfig(size_vox=(32, 32, 24), max_views=2)


def test_factorised_head_keeps_the_kernels_extent_and_the_padded_and_split_paths():
    torch.manual_seed(0)
    head = CompletionHead(6, 4, 3, (9, 5, 3, 1), margin_vox=1, factorised=True)
    full = CompletionHead(6, 4, 3, (9, 5, 3, 1), margin_vox=1)
    for k, layer in zip((9, 5), head.layers):
        assert isinstance(layer[0], FactorisedConv3d)
        assert [tuple(c.kernel_size) for c in layer[0]] == [(k, 1, 1), (1, k, 1), (1, 1, k)]
    assert tuple(head.layers[2][0].kernel_size) == (3, 3, 3)  # 3^3 is kept whole
    assert sum(p.numel() for p in head.parameters()) < sum(p.numel() for p in full.parameters())
    f5 = torch.randn(1, 6, 24, 20, 18)
    box = torch.tensor([[3.0, 2.0, 1.0, 20.0, 15.0, 13.0]])
    ((plain, lo),) = head(f5, box, torch.tensor([2]))
    ((padded, _),) = head(f5, box, torch.tensor([2]), shape_multiple=8)
    assert lo == [2, 1, 0] and tuple(plain.shape) == (19, 15, 14)
    torch.testing.assert_close(padded, plain, atol=1e-4, rtol=1e-4)
    # The fp32 path (channels-last split convolutions on AVX2 CPUs) gives autograd's gradients.
    crop = f5[:, :, 2:21, 1:16, 0:14]
    grads = []
    for run in (head._layers_fp32, head.layers):
        head.zero_grad()
        run(crop)[0, 2].square().mean().backward()
        grads.append([p.grad.clone() for p in head.parameters()])
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-4)


def test_configs_without_the_field_load_unfactorised():
    old = {k: v for k, v in LITE.to_dict().items() if k != 'completion_factorised'}
    assert ModelConfig.from_dict(old).completion_factorised is False


@pytest.mark.slow
def test_train_head_resumes_exactly_and_exports_a_network_with_only_the_head_changed(
    data_dir, tmp_path
):
    source = DEFAULT_WEIGHTS
    config = HeadTrainConfig(steps=4, boxes_per_step=2, val_every=2, lr_decay_steps=2)
    torch.set_num_threads(1)
    cache = build_head_cache(source, [data_dir], str(tmp_path / 'cache'), config, CROPS)
    entries = [e for es in load_cache(cache).values() for e in es]
    assert entries and any(e['target'] is not None for e in entries)
    for e in entries:
        assert e['f5'].dtype == torch.float16 and e['f5'].shape[1:] == e['teacher'].shape
        assert e['target'] is None or e['target'].shape == e['teacher'].shape
    # An existing cache is reused, not rebuilt.
    stamp = [p.stat().st_mtime_ns for p in sorted((tmp_path / 'cache').iterdir())]
    build_head_cache(source, [data_dir], str(tmp_path / 'cache'), config, CROPS)
    assert stamp == [p.stat().st_mtime_ns for p in sorted((tmp_path / 'cache').iterdir())]

    straight = train_head(source, cache, cache, str(tmp_path / 'a'), config, log=lambda _: None)
    assert not straight['interrupted']

    def interrupt_at_validation(line):  # SIGINT at step 2: last.pt, then a resume goes on
        if line.startswith('step'):
            signal.raise_signal(signal.SIGINT)

    stopped = train_head(
        source, cache, cache, str(tmp_path / 'b'), config, log=interrupt_at_validation
    )
    assert stopped['interrupted'] and stopped['step'] == 2
    assert torch.load(tmp_path / 'b' / 'last.pt', weights_only=True)['step'] == 2
    resumed = train_head(
        source, cache, cache, str(tmp_path / 'b'), config, resume=True, log=lambda _: None
    )
    assert straight['step'] == resumed['step'] == 4
    a = torch.load(tmp_path / 'a' / 'last.pt', weights_only=True)['head']
    b = torch.load(tmp_path / 'b' / 'last.pt', weights_only=True)['head']
    for k in a:
        torch.testing.assert_close(a[k], b[k])

    out = tmp_path / 'weights.pt'
    export_head_weights(source, str(tmp_path / 'a' / 'best.pt'), str(out))
    old, new = load_checkpoint(source), load_checkpoint(str(out))
    assert new['config']['completion_factorised'] is True
    assert {k: v for k, v in new['config'].items() if k != 'completion_factorised'} == {
        k: v for k, v in old['config'].items() if k != 'completion_factorised'
    }
    for k, v in old['model'].items():
        if not k.startswith('completion_head.'):
            assert torch.equal(new['model'][k], v), k
    model, _ = model_from_checkpoint(new)
    assert isinstance(model.completion_head.layers[0][0], FactorisedConv3d)
    # The exported weights run through the predictor like the shipped ones.
    predictor = RevealNetPredictor(InferenceConfig(weights_path=str(out), augmentations=1))
    assert predictor.model.config.completion_factorised


@pytest.mark.slow
def test_train_head_command(data_dir, tmp_path):
    out = tmp_path / 'run'
    args = ['train-head', '--weights', DEFAULT_WEIGHTS, '--data', data_dir]
    args += ['--val', data_dir, '--out', str(out), '--steps', '1', '--threads', '1']
    args += ['--boxes-per-step', '1']
    assert cli_main(args) == 0
    state = load_checkpoint(str(out / 'weights.pt'))
    assert state['config']['completion_factorised'] is True
    assert np.isfinite(torch.load(out / 'best.pt', weights_only=True)['best_iou'])


@pytest.mark.parametrize('kernel', [(9, 1, 1), (1, 1, 7), (3, 3, 3), (1, 1, 1)])
def test_the_direct_onednn_convolution_equals_conv3d(kernel, monkeypatch):
    torch.manual_seed(0)
    x = torch.randn(1, 6, 13, 9, 11)
    weight, bias = torch.randn(5, 6, *kernel), torch.randn(5)
    padding = tuple(k // 2 for k in kernel)
    expected = F.conv3d(x, weight, bias, padding=padding)
    out = _conv3d_channels_last(x, weight, bias, padding)
    assert out.is_contiguous(memory_format=torch.channels_last_3d)
    torch.testing.assert_close(out, expected, atol=1e-4, rtol=1e-4)
    monkeypatch.setattr(torch.backends.mkldnn, 'enabled', False)  # the F.conv3d fallback
    torch.testing.assert_close(
        _conv3d_channels_last(x, weight, bias, padding), expected, atol=1e-4, rtol=1e-4
    )


def test_the_shipped_fast_weights_are_the_network_with_a_factorised_head():
    # lite_fast.pt is the 23,050-step release of lite.pt with a retrained factorised head (the
    # model card); the default weights have trained on since, so the two share the
    # architecture of everything but the head, not its values.
    fast_path = os.path.join(os.path.dirname(DEFAULT_WEIGHTS), 'lite_fast.pt')
    default, fast = load_checkpoint(DEFAULT_WEIGHTS), load_checkpoint(fast_path)
    assert fast['config']['completion_factorised'] is True
    assert fast['config']['completion_channels'] == 16
    assert fast['step'] == 23_050 and default['step'] >= fast['step']
    assert {k: c for k, c in fast['config'].items() if not k.startswith('completion_')} == {
        k: c for k, c in default['config'].items() if not k.startswith('completion_')
    }
    for k, v in default['model'].items():
        if not k.startswith('completion_head.'):
            assert fast['model'][k].shape == v.shape, k
    model, _ = model_from_checkpoint(fast, path=fast_path)
    params = sum(p.numel() for p in model.completion_head.parameters())
    assert params < sum(v.numel() for k, v in default['model'].items() if 'completion_head' in k)
