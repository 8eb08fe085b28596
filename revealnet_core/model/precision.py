"""
Numeric precision of the network: fp32, or bf16 on hardware that runs it fast.

``auto`` means bf16 where the device has native bf16 matrix units (a CPU whose oneDNN build
reports bf16 support, i.e. AVX512-BF16 or AMX; a CUDA device with bf16), fp32 elsewhere. In bf16
the 2D colour encoder, the 3D backbone and the completion head (nearly all of the network's
arithmetic) run under ``torch.autocast`` with ``channels_last_3d`` tensors and their outputs are
cast back to fp32; the rest stays fp32: the RPN and the classification head (with every part in
bf16 the test split's detection mAP moved by 2 points), box decoding, NMS, the scatter and index
operations of the colour back-projection and RoI pooling, the sigmoid and its 0.5 occupancy
threshold, the losses, and the weights and their gradients in training.

On a CPU, oneDNN compiles a bf16 (AMX) kernel for every new input shape: a 9^3 convolution of a
30^3 crop takes about 115 ms the first time and 10 ms after (fp32: 76 ms every time). bf16 pays
off where shapes repeat: the completion head's crops, which change with every detection, are
therefore zero-padded to a multiple of 8 voxels for bf16 on a CPU, with the same result
(``CompletionHead._padded_layers``), so their kernels are compiled once and reused.

fp32 on a CPU without AVX-512 (AVX2 x86 such as many AMD and older Intel CPUs, ARM) also runs in
``channels_last_3d``: there oneDNN has no fast fp32 kernel for the completion head's 16 -> 8
channel 9^3 convolution in the default (NCDHW) layout and falls back to reference code, 4.5 s
for a 22 x 33 x 26 crop against 32 ms in ``channels_last_3d`` (2-core AMD EPYC, AVX2). On
AVX-512 CPUs fp32 keeps the default layout (76 ms for such a convolution), so their results are
unchanged.
"""

import contextlib

import torch

PRECISIONS = ('auto', 'fp32', 'bf16')


def bf16_supported(device: torch.device | str = 'cpu') -> bool:
    """Whether ``device`` runs bf16 convolutions natively (not emulated)."""
    device = torch.device(device)
    if device.type == 'cuda':
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    if device.type == 'cpu':
        try:  # oneDNN's own check: AVX512-BF16 / AMX (it emulates bf16 slowly elsewhere)
            return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        except (AttributeError, RuntimeError):
            return False
    return False


def resolve_precision(precision: str, device: torch.device | str = 'cpu') -> torch.dtype:
    """The compute dtype of ``precision`` ('auto', 'fp32' or 'bf16') on ``device``."""
    if precision not in PRECISIONS:
        raise ValueError(f'precision must be one of {PRECISIONS}, got {precision!r}')
    if precision == 'fp32':
        return torch.float32
    if precision == 'bf16':
        if torch.device(device).type not in ('cpu', 'cuda'):
            raise ValueError(f'bf16 needs a cpu or cuda device, got {device}')
        return torch.bfloat16
    return torch.bfloat16 if bf16_supported(device) else torch.float32


def autocast(dtype: torch.dtype, device: torch.device | str = 'cpu'):
    """A context running convolutions and linear layers in ``dtype`` (fp32: no-op)."""
    if dtype == torch.float32:
        return contextlib.nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=dtype)


# Crop sizes are padded to a multiple of this for bf16 on a CPU (see kernel_shape_multiple).
CPU_BF16_SHAPE_MULTIPLE = 8


def kernel_shape_multiple(dtype: torch.dtype, device: torch.device | str = 'cpu') -> int:
    """
    The multiple to pad variable-size inputs to (the completion head's crops): 8 for bf16 on a
    CPU, where oneDNN compiles a kernel for every new shape (about 100 ms for a 9^3
    convolution), so that the compiled kernels are reused; 1 (no padding) elsewhere.
    """
    if dtype != torch.float32 and torch.device(device).type == 'cpu':
        return CPU_BF16_SHAPE_MULTIPLE
    return 1


def cpu_fp32_prefers_channels_last(capability: str | None = None) -> bool:
    """
    Whether fp32 3D convolutions on this CPU should run in ``channels_last_3d`` (module
    docstring): every CPU but those whose torch CPU capability is AVX-512. ``capability``
    overrides ``torch.backends.cpu.get_cpu_capability()`` (tests).
    """
    if capability is None:
        capability = torch.backends.cpu.get_cpu_capability()
    return not str(capability).upper().startswith('AVX512')


def memory_format(dtype: torch.dtype, device: torch.device | str = 'cpu') -> torch.memory_format:
    """
    ``channels_last_3d`` for bf16 (what oneDNN's fast kernels use) and for fp32 on a CPU
    without AVX-512 (:func:`cpu_fp32_prefers_channels_last`), else contiguous.
    """
    if dtype != torch.float32:
        return torch.channels_last_3d
    if torch.device(device).type == 'cpu' and cpu_fp32_prefers_channels_last():
        return torch.channels_last_3d
    return torch.contiguous_format


def to_memory_format(model: torch.nn.Module, dtype: torch.dtype) -> torch.nn.Module:
    """Store ``model``'s 5D weights (3D convolutions) in :func:`memory_format` of ``dtype``."""
    param = next(model.parameters(), None)
    fmt = memory_format(dtype, param.device if param is not None else 'cpu')
    with torch.no_grad():
        for param in model.parameters():
            if param.ndim == 5:
                param.data = param.data.contiguous(memory_format=fmt)
    return model


__all__ = [
    'PRECISIONS',
    'autocast',
    'bf16_supported',
    'CPU_BF16_SHAPE_MULTIPLE',
    'cpu_fp32_prefers_channels_last',
    'kernel_shape_multiple',
    'memory_format',
    'resolve_precision',
    'to_memory_format',
]
