"""The end network: which end a lying bottle, can or mug lies on (``cass train-ends``).

:mod:`~cass.ends.model` (the network and its input), :mod:`~cass.ends.samples` (training
instances from a NOCS split), :mod:`~cass.ends.train` (the training run) and
:mod:`~cass.ends.classifier` (inference, what the estimator's ``ends="network"`` uses).
"""

from cass.ends.classifier import EndClassifier
from cass.ends.model import END_CATEGORIES, LOOK_ALIKE, EndNet, EndNetConfig, end_input

__all__ = ["EndClassifier", "EndNet", "EndNetConfig", "END_CATEGORIES", "LOOK_ALIKE", "end_input"]
