"""Deprecated location of the torch twin: it lives in :mod:`irpred.risk.torch_twin` now.

This shim keeps ``import irpred.torch_risk`` (and ``from irpred.torch_risk import risk_loss``) working
for code written before the risk model became one package; new code imports
``irpred.risk.torch_twin`` (or ``irpred.risk_loss``).
"""

from irpred.risk.torch_twin import *  # noqa: F403
from irpred.risk.torch_twin import __all__  # noqa: F401
