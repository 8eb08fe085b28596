"""
Fixed, disjoint seed ranges of the synthetic train / val / test splits.

Scene ``i`` of a split has the seed ``SPLIT_SEEDS[split].start + i`` and is written as
``DIR/<split>/scene_<seed:07d>.npz``; the ranges never overlap (test is never trained on).
"""

SPLIT_SEEDS = {
    'train': range(0, 1_000_000),
    'val': range(1_000_000, 1_100_000),
    'test': range(2_000_000, 2_100_000),
}


def split_seeds(split: str, num_scenes: int, first: int = 0) -> list[int]:
    """
    The seeds of scenes ``first`` to ``first + num_scenes - 1`` of ``split`` (``first`` > 0:
    other rooms than the split's first scenes, e.g. more training data of another preset).
    """
    if split not in SPLIT_SEEDS:
        raise ValueError(f'split must be one of {sorted(SPLIT_SEEDS)}, got {split!r}')
    seeds = SPLIT_SEEDS[split]
    if not 0 <= first < len(seeds):
        raise ValueError(f'first must be in [0, {len(seeds) - 1}] for {split}, got {first}')
    if not 0 <= num_scenes <= len(seeds) - first:
        raise ValueError(
            f'num_scenes must be in [0, {len(seeds) - first}] for {split} from scene {first}, '
            f'got {num_scenes}'
        )
    return list(seeds[first : first + num_scenes])


def scene_filename(seed: int) -> str:
    return f'scene_{int(seed):07d}.npz'


def split_of_seed(seed: int) -> str:
    """The split a seed belongs to (ValueError if none)."""
    for name, seeds in SPLIT_SEEDS.items():
        if seed in seeds:
            return name
    raise ValueError(f'seed {seed} is in no split')
