"""Training of the degradation MLP: labelled clouds from simulated runs, numpy Adam, scores.

Kept out of ``slamcore`` because it drives the engine: the library's degradation detectors sit
below the engine, this pipeline above it. Run from the repository root
(``python -m ops.train.train_degradation``).
"""
