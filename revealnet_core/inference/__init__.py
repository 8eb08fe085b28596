"""Scene in, completed objects out: the predictor and its test-time augmentation."""

from revealnet_core.inference.predictor import (
    DEFAULT_WEIGHTS,
    InferenceConfig,
    RevealNetPredictor,
    untrained_predictor,
)

__all__ = ['DEFAULT_WEIGHTS', 'InferenceConfig', 'RevealNetPredictor', 'untrained_predictor']
