"""Deprecated location of the risk model's constants: they live in :mod:`irpred.risk.tables` now.

This shim keeps ``from irpred.risk_tables import harm_tables, agent_mass`` working for code written
before the risk model became one package; new code imports ``irpred.risk.tables``.
"""

from irpred.risk.tables import *  # noqa: F403
