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
from revealnet_core.io.atomic import atomic_write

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
from revealnet_core.io.atomic import atomic_write
print('ready', flush=True)
i = 0
while True:
    with atomic_write(sys.argv[1], 'w') as f:
        json.dump({'i': i, 'payload': 'x' * (1000 + 997 * (i % 50))}, f)
    i += 1
"""


def _kill_while_writing(script: str, path: str, rounds: int, max_delay_s: float, check) -> None:
    rng = random.Random(0)
    env = dict(os.environ, PYTHONPATH=REPO)
    for _ in range(rounds):
        process = subprocess.Popen(
            [sys.executable, '-c', script, path], stdout=subprocess.PIPE, env=env, cwd=REPO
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
