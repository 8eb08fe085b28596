"""revealnet generate (resumable, deterministic across workers) and revealnet show."""

import argparse
from dataclasses import replace

import numpy as np

from revealnet_core.data import generate_cli, show_cli
from revealnet_core.data.sample import load_sample
from revealnet_core.data.synthetic.rooms import RoomConfig
from revealnet_core.data.synthetic.scene import generate_scene, SCAN_KEYFRAMES, SceneConfig

TINY = SceneConfig(
    render_width=64,
    render_height=48,
    num_frames=6,
    keyframes=replace(SCAN_KEYFRAMES, max_keyframes=4),
    room=RoomConfig(min_size_m=3.0, max_size_m=3.3, max_objects=5, max_clutter=0),
)


def test_generate_is_resumable_and_matches_direct_generation(tmp_path):
    stats = generate_cli.generate_split(
        'val', 2, str(tmp_path), workers=1, config=TINY, progress=False
    )
    assert stats['written'] == 2 and stats['skipped'] == 0 and stats['scenes_per_minute'] > 0
    files = sorted(p.name for p in (tmp_path / 'val').iterdir())
    assert files == ['scene_1000000.npz', 'scene_1000001.npz']
    again = generate_cli.generate_split(
        'val', 3, str(tmp_path), workers=1, config=TINY, progress=False
    )
    assert again['written'] == 1 and again['skipped'] == 2
    loaded = load_sample(tmp_path / 'val' / 'scene_1000001.npz')
    direct = generate_scene(1_000_001, TINY)
    assert loaded.name == 'scene_1000001'
    np.testing.assert_array_equal(loaded.tsdf_vox, direct.tsdf_vox)
    assert len(loaded.objects) == len(direct.objects)


def test_generate_from_a_later_scene(tmp_path, capsys):
    stats = generate_cli.generate_split(
        'train', 1, str(tmp_path), workers=1, config=TINY, progress=False, first_scene=7
    )
    assert stats['written'] == 1
    assert [p.name for p in (tmp_path / 'train').iterdir()] == ['scene_0000007.npz']
    parser = argparse.ArgumentParser()
    generate_cli.add_arguments(parser)
    args = parser.parse_args(
        ['--split', 'val', '--scenes', '2', '--first-scene', '99999', '--out', str(tmp_path)]
    )
    assert generate_cli.run(args) == 2  # past the split's seeds: refused before any work
    assert 'num_scenes must be in [0, 1]' in capsys.readouterr().out
    assert not (tmp_path / 'val').exists()


def test_show_writes_png(tmp_path):
    generate_cli.generate_split('test', 1, str(tmp_path), workers=1, config=TINY, progress=False)
    out = tmp_path / 'scene.png'
    parser = argparse.ArgumentParser()
    show_cli.add_arguments(parser)
    args = parser.parse_args([str(tmp_path / 'test' / 'scene_2000000.npz'), '--out', str(out)])
    assert show_cli.run(args) == 0
    assert out.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and out.stat().st_size > 10_000
    bad = parser.parse_args([str(tmp_path / 'missing.npz'), '--out', str(out)])
    assert show_cli.run(bad) == 1
