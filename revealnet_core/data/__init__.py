"""Data: sample format, synthetic scenes, dataset readers and training crops."""
