"""Fixtures shared by the training tests (the training loop, DDP)."""

from dataclasses import replace

import pytest

from revealnet_core.data.sample import save_sample
from revealnet_core.data.synthetic.scene import generate_scene, SCAN_KEYFRAMES, SceneConfig


@pytest.fixture(scope='module')
def data_dir(tmp_path_factory):
    """A folder of two small generated training scenes (160 x 120 renders, 16 frames)."""
    root = tmp_path_factory.mktemp('scenes')
    config = SceneConfig(
        render_width=160,
        render_height=120,
        num_frames=16,
        keyframes=replace(SCAN_KEYFRAMES, max_keyframes=8),
    )
    for seed in (1, 2):
        save_sample(str(root / f'scene_{seed}.npz'), generate_scene(seed, config))
    return str(root)
