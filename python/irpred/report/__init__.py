"""`irpred report`: the paper's evaluation tables for every model (rows, training, the run)."""
