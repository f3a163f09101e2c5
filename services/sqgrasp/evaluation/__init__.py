"""Evaluation harness of issue 5: the paper's Table I protocol on large objects (``sqgrasp eval``)."""
