"""Files written whole or not at all: a writer killed with SIGKILL never leaves a broken file."""

import json
import os
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from revealnet_core.fusion import TSDFConfig, TSDFVolume
from revealnet_core.io import atomic
from revealnet_core.io.atomic import atomic_write, recover_folder, replaced_folder

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
K = np.array([[28.0, 0, 15.5], [0, 28.0, 11.5], [0, 0, 1.0]])

VOLUME_WRITER = r"""
import sys
import numpy as np
from revealnet_core.fusion import TSDFConfig, TSDFVolume
K = np.array([[28.0, 0, 15.5], [0, 28.0, 11.5], [0, 0, 1.0]])
volumes = []
for n in (1, 2):
    volume = TSDFVolume(TSDFConfig(voxel_size_m=0.02))
    for i in range(n):
        T = np.eye(4)
        T[0, 3] = 0.05 * i
        volume.integrate(np.full((24, 32), 1.0 + 0.1 * i, np.float32), K, T)
    volumes.append(volume)
print('ready', flush=True)
i = 0
while True:
    volumes[i % 2].save(sys.argv[1])
    i += 1
"""

JSON_WRITER = r"""
import json, sys
from revealnet_core.io import atomic
from revealnet_core.io.atomic import atomic_write, recover_folder, replaced_folder
print('ready', flush=True)
i = 0
while True:
    with atomic_write(sys.argv[1], 'w') as f:
        json.dump({'i': i, 'payload': 'x' * (1000 + 997 * (i % 50))}, f)
    i += 1
"""

FOLDER_WRITER = r"""
import json, os, sys
from revealnet_core.io import atomic
if sys.argv[2] == 'two_renames':
    atomic._exchange = lambda a, b: False
print('ready', flush=True)
i = 0
while True:
    with atomic.replaced_folder(sys.argv[1]) as tmp:
        os.mkdir(os.path.join(tmp, 'objects'))
        names = [f'objects/{k}_chair.npz' for k in range(1 + i % 4)]
        for name in names:
            with open(os.path.join(tmp, name), 'wb') as f:
                f.write(b'x' * (20000 + i))
        with open(os.path.join(tmp, 'objects.json'), 'w') as f:
            json.dump({'i': i, 'files': names}, f)
    i += 1
"""


def _kill_while_writing(
    script: str, path: str, rounds: int, max_delay_s: float, check, *args: str
) -> None:
    rng = random.Random(0)
    env = dict(os.environ, PYTHONPATH=REPO)
    for _ in range(rounds):
        process = subprocess.Popen(
            [sys.executable, '-c', script, path, *args], stdout=subprocess.PIPE, env=env, cwd=REPO
        )
        try:
            assert process.stdout.readline().strip() == b'ready'
            time.sleep(rng.uniform(0.0, max_delay_s))
        finally:
            process.send_signal(signal.SIGKILL)
            process.wait(10)
            process.stdout.close()
        check(path)  # the previous or the new content, whole


@pytest.mark.slow
def test_volume_file_survives_sigkill_during_save(tmp_path):
    path = str(tmp_path / 'volume.npz')
    volume = TSDFVolume(TSDFConfig(voxel_size_m=0.02))
    volume.integrate(np.full((24, 32), 1.0, np.float32), K, np.eye(4))
    volume.save(path)

    def check(p):
        loaded, _ = TSDFVolume.load(p)
        assert loaded.frames_integrated in (1, 2)

    _kill_while_writing(VOLUME_WRITER, path, rounds=20, max_delay_s=0.4, check=check)


@pytest.mark.slow
def test_json_file_survives_sigkill_during_write(tmp_path):
    path = str(tmp_path / 'objects.json')
    with atomic_write(path, 'w') as f:
        json.dump({'i': -1, 'payload': ''}, f)

    def check(p):
        with open(p) as f:
            data = json.load(f)
        assert data['i'] == -1 or len(data['payload']) == 1000 + 997 * (data['i'] % 50)

    _kill_while_writing(JSON_WRITER, path, rounds=20, max_delay_s=0.2, check=check)
    assert len(os.listdir(tmp_path)) <= 2  # the target and at most one killed writer's temp file
    with atomic_write(path, 'w') as f:  # the next write removes what a killed writer left
        f.write('{}')
    assert os.listdir(tmp_path) == ['objects.json']


def test_a_failed_write_leaves_the_old_file(tmp_path):
    path = tmp_path / 'report.md'
    path.write_text('old')
    with pytest.raises(RuntimeError):
        with atomic_write(path, 'w') as f:
            f.write('new, half')
            raise RuntimeError('disk full')
    assert path.read_text() == 'old' and os.listdir(tmp_path) == ['report.md']
    with pytest.raises(ValueError, match='mode'):
        with atomic_write(path, 'a'):
            pass


def _check_result_folder(path) -> None:
    with open(os.path.join(path, 'objects.json')) as f:
        summary = json.load(f)
    for name in summary['files']:  # every file it names is there, whole
        assert os.path.getsize(os.path.join(path, name)) == 20000 + summary['i']
    names = sorted(os.listdir(os.path.join(path, 'objects')))
    assert names == sorted(os.path.basename(n) for n in summary['files'])  # nothing stale


def _first_result(path) -> None:
    with replaced_folder(path) as tmp:
        os.mkdir(os.path.join(tmp, 'objects'))
        with open(os.path.join(tmp, 'objects', '0_chair.npz'), 'wb') as f:
            f.write(b'x' * 19999)
        with open(os.path.join(tmp, 'objects.json'), 'w') as f:
            json.dump({'i': -1, 'files': ['objects/0_chair.npz']}, f)


@pytest.mark.slow
@pytest.mark.parametrize('swap', ['exchange', 'two_renames'])
def test_result_folder_survives_sigkill_during_replacement(tmp_path, swap):
    path = str(tmp_path / 'out')
    _first_result(path)

    def check(p):
        if swap == 'two_renames':
            recover_folder(p)  # what the next writer does first
        _check_result_folder(p)

    _kill_while_writing(FOLDER_WRITER, path, 20, 0.3, check, swap)
    recover_folder(path)
    assert os.listdir(tmp_path) == ['out']  # no partial or old folder left


def test_a_failed_folder_write_keeps_the_previous_result(tmp_path):
    path = str(tmp_path / 'out')
    _first_result(path)
    with pytest.raises(RuntimeError):
        with replaced_folder(path) as tmp:
            with open(os.path.join(tmp, 'objects.json'), 'w') as f:
                f.write('{"half')
            raise RuntimeError('disk full')
    _check_result_folder(path)
    assert os.listdir(tmp_path) == ['out']


def test_recover_folder_puts_back_a_result_moved_aside(tmp_path, monkeypatch):
    path = str(tmp_path / 'out')
    _first_result(path)
    os.rename(path, str(tmp_path / '.out.old-1-0'))  # killed between the fallback's renames
    os.mkdir(tmp_path / '.out.partial-1-1')
    recover_folder(path)
    _check_result_folder(path)
    assert os.listdir(tmp_path) == ['out']
    monkeypatch.setattr(atomic, '_exchange', lambda a, b: False)
    _first_result(path)  # the fallback swap also ends with one folder
    assert os.listdir(tmp_path) == ['out']
