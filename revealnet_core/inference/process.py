"""
The predictor in a child process, so the network never holds the caller's GIL.

A live node takes 30 Hz RGB-D in Python callbacks. When the network runs in one of the node's
threads, its Python code between the torch operations holds the GIL long enough that the
executor cannot take the incoming messages and DDS drops them (``bench/node.py
--complete-during-stream``). :class:`ProcessPredictor` runs a :class:`RevealNetPredictor` in a
``spawn``-ed child with its own interpreter and torch threads, and offers the same ``predict``
and ``config`` as the predictor: the scene arrays go down a pipe (a few MB), the objects come
back. The child runs at a lower scheduling priority (``nice``), so on a busy CPU the caller's
threads (taking and fusing frames) go first and the network takes the time that is left. A child
that dies (killed, out of memory) fails that one completion with the reason and is started again
for the next; what was fused is never touched.
"""

from dataclasses import dataclass
import multiprocessing
import os
import threading

from revealnet_core.inference.predictor import InferenceConfig


@dataclass(frozen=True)
class ModelInfo:
    """What the parent needs to know of the child's model."""

    voxel_size_m: float
    weights_path: str | None
    compute_dtype: str


def _build(config: InferenceConfig, untrained: bool):
    from revealnet_core.inference.predictor import RevealNetPredictor, untrained_predictor

    if untrained:
        predictor = untrained_predictor(device=config.device)
        predictor.config = config
        return predictor
    return RevealNetPredictor(config)


def _serve(conn, config: InferenceConfig, untrained: bool, threads: int, nice: int) -> None:
    """The child: build the predictor, then answer ``('predict', config, *scene)`` requests."""
    import torch

    if nice > 0:
        try:
            os.nice(nice)
        except OSError:  # not permitted here: run at the caller's priority
            pass
    if threads > 0:
        torch.set_num_threads(threads)
    try:
        predictor = _build(config, untrained)
    except Exception as e:  # noqa: BLE001 - the parent reports why the model is unavailable
        conn.send(('error', f'{type(e).__name__}: {e}'))
        return
    conn.send(
        (
            'ready',
            ModelInfo(
                float(predictor.model.config.voxel_size_m),
                getattr(predictor, 'weights_path', None),
                str(predictor.compute_dtype).replace('torch.', ''),
            ),
        )
    )
    while True:
        try:
            request = conn.recv()
        except EOFError:  # the parent went away
            return
        if request is None:
            return
        _, request_config, scene = request
        predictor.config = request_config  # the live settings of this completion
        try:
            conn.send(('objects', predictor.predict(*scene)))
        except Exception as e:  # noqa: BLE001 - the parent raises it
            conn.send(('error', f'{type(e).__name__}: {e}'))


class ProcessPredictor:
    """A :class:`RevealNetPredictor` in a child process (see the module docstring)."""

    def __init__(
        self,
        config: InferenceConfig = InferenceConfig(),
        untrained: bool = False,
        threads: int = 1,
        nice: int = 10,
        start_timeout_s: float = 300.0,
    ):
        """
        Args:
            config: the predictor's settings (``config`` may be replaced later: live settings
                are sent with each request).
            untrained: the seeded random network of ``untrained_predictor`` (tests).
            threads: torch threads of the child (0 = torch's default).
            nice: how much lower the child's scheduling priority is (0 = the caller's).
            start_timeout_s: how long the child may take to load the model.

        Raises RuntimeError with the child's reason when the model cannot be loaded.
        """
        self.config = config
        self._untrained = untrained
        self._threads = threads
        self._nice = nice
        self._timeout_s = start_timeout_s
        self._lock = threading.Lock()
        self._process = None
        self._conn = None
        self.info = self._start()

    def _start(self) -> ModelInfo:
        ctx = multiprocessing.get_context('spawn')
        parent, child = ctx.Pipe()
        process = ctx.Process(
            target=_serve,
            args=(child, self.config, self._untrained, self._threads, self._nice),
            name='revealnet-network',
            daemon=True,
        )
        process.start()
        child.close()
        if not parent.poll(self._timeout_s):
            process.kill()
            raise RuntimeError(f'the network process did not start in {self._timeout_s} s')
        try:
            kind, payload = parent.recv()
        except EOFError:
            process.join(5)
            raise RuntimeError(
                f'the network process exited (code {process.exitcode}) while loading'
            ) from None
        if kind != 'ready':
            process.join(5)
            raise RuntimeError(payload)
        self._process, self._conn = process, parent
        return payload

    @property
    def voxel_size_m(self) -> float:
        return self.info.voxel_size_m

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    def predict(self, tsdf_vox, known, grid, keyframes, keep=None) -> list:
        """:meth:`RevealNetPredictor.predict` in the child; RuntimeError if it fails or dies."""
        with self._lock:
            if self._process is None or not self._process.is_alive():
                self.info = self._start()  # the last one died: a fresh child
            try:
                self._conn.send(('predict', self.config, (tsdf_vox, known, grid, keyframes, keep)))
                kind, payload = self._conn.recv()
            except (EOFError, BrokenPipeError, ConnectionResetError):
                self._process.join(5)
                code = self._process.exitcode
                self._process = None
                raise RuntimeError(
                    f'the network process died (exit code {code}); it is restarted for the '
                    'next completion'
                ) from None
        if kind == 'error':
            raise RuntimeError(payload)
        return payload

    def close(self) -> None:
        """Stop the child (idempotent)."""
        with self._lock:
            if self._process is None:
                return
            try:
                self._conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            self._process.join(10)
            if self._process.is_alive():
                self._process.kill()
            self._conn.close()
            self._process = None


__all__ = ['ModelInfo', 'ProcessPredictor']
