"""
Training entry point of the DDP tests (run under ``torchrun``; not a test module itself).

    torchrun --standalone --nproc_per_node 2 test/revealnet_core/ddp_train.py \
        DATA OUT STEPS [--resume]

A tiny crop and SGD, so that one step is a linear function of the averaged gradients.
"""

import sys

from revealnet_core.data.crops import CropConfig
from revealnet_core.model.config import get_config
from revealnet_core.training.config import TrainConfig
from revealnet_core.training.loop import train

CROPS = CropConfig(size_vox=(32, 32, 24), max_views=2)
CONFIG = TrainConfig(
    num_workers=0, log_every=1, checkpoint_every_s=1e9, optimizer='sgd', lr=0.01, grad_clip=0.0
)


def main(argv: list[str]) -> int:
    from dataclasses import replace

    data, out, steps = argv[0], argv[1], int(argv[2])
    result = train(
        get_config('lite'),
        replace(CONFIG, steps=steps),
        data,
        out,
        resume='--resume' in argv,
        crop_config=CROPS,
        progress=False,
        threads=1,
    )
    print(f'step {result["step"]} total {result["last_losses"]["total"]:.6f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main(sys.argv[1:]))
