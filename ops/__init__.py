"""Operations scripts (benchmarks, experiments, training); see ``ops/README.md``.

A package only so that ``ops.train`` (the MLP training pipeline) imports from the repository
root: ``python -m ops.train.train_degradation`` and the tests.
"""
