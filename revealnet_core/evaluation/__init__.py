"""
Evaluation with the paper's metrics (mAP@0.5 of completion, detection, instance segmentation).

``metrics`` holds the pure functions, ``accumulator`` the scene accumulator, ``tables`` and
``plots`` the report, ``evaluate_cli`` the ``revealnet evaluate`` command. Nothing is imported
here, so that ``revealnet --help`` stays light.
"""
