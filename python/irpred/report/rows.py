"""The rows of the report: which model each name means and the experiment config that trains it.

Every trained row starts from one base config (by default the shipped reference's,
``configs/reference.yaml``: the same widths, K, optimiser and loss for every model) and one
:class:`Budget` (epochs, samples per environment), so that the rows differ only in what the row is
about. The shipped reference checkpoint, trained on the full budget, keeps its own row.

| name | what |
|---|---|
| ``reference`` | the shipped checkpoint (its own, larger budget; not retrained) |
| ``irpred`` | ablation D: the full model, the risk stage in the last ``risk_epochs`` epochs |
| ``ablation-A`` / ``-B`` / ``-C`` | without interaction / intention / risk stage |
| ``ablation-rel`` | DIPP-style absolute poses instead of the relative encoding |
| ``dipp``, ``s-lstm``, ``sgan``, ``sgan-p``, ``pishgu`` | the learned baselines (:mod:`irpred.baselines`) |
| ``cv``, ``ca``, ``ctrv`` | physics baselines (nothing to train) |
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from irpred.model.config import ExperimentConfig, load_config

__all__ = ["ABLATIONS", "BASELINES", "DEFAULT_MODELS", "PHYSICS", "ROWS", "Budget", "Row", "row_config"]


@dataclass(frozen=True)
class Budget:
    """The one training budget of every trained row (stated in the report)."""

    epochs: int = 3
    train_samples: int = 1500  # per environment (data.max_samples: evenly spaced over the train split)
    val_samples: int = 300  # per environment, for the best-epoch selection
    test_samples: int = 0  # per environment, 0 = the whole test split
    risk_epochs: int = 1  # the last epochs of the full model (D) in the risk stage
    seed: int = 42

    def __post_init__(self) -> None:
        # bool is an int in Python: "epochs: true" was 1 epoch; the seed was not checked here at all, so
        # "seed: x" failed later as train.seed, a key the user never wrote (session 32)
        def integer(value: Any) -> bool:
            return isinstance(value, int) and not isinstance(value, bool)

        for name in ("epochs", "train_samples", "val_samples"):
            if not integer(getattr(self, name)) or getattr(self, name) < 1:
                raise ValueError(f"budget.{name} must be an integer >= 1, got {getattr(self, name)!r}")
        if not integer(self.test_samples) or self.test_samples < 0:
            raise ValueError(f"budget.test_samples must be an integer >= 0, got {self.test_samples!r}")
        if not integer(self.risk_epochs) or not 0 <= self.risk_epochs <= self.epochs:
            raise ValueError(f"budget.risk_epochs must be an integer in [0, epochs], got {self.risk_epochs!r}")
        if not integer(self.seed) or self.seed < 0:
            raise ValueError(f"budget.seed must be an integer >= 0, got {self.seed!r}")

    def describe(self) -> str:
        return (f"{self.epochs} epochs on {self.train_samples} train samples per environment (evenly spaced), "
                f"best epoch by val ADE@5s on {self.val_samples} per environment, seed {self.seed}; the full "
                f"model's last {self.risk_epochs} epoch(s) in the risk stage")


@dataclass(frozen=True)
class Row:
    """One model of the report."""

    name: str
    label: str  # as the tables print it
    kind: str  # "reference", "trained" or "physics"
    arch: str = "irpred"
    model: tuple[tuple[str, Any], ...] = ()  # ModelConfig overrides
    loss: tuple[tuple[str, Any], ...] = ()  # LossConfig overrides


ROWS: dict[str, Row] = {r.name: r for r in (
    Row("reference", "IR-Pred (shipped)", "reference"),
    Row("irpred", "IR-Pred (D)", "trained", loss=(("use_risk", True),)),
    Row("ablation-A", "IR-Pred w/o interaction", "trained", model=(("use_interaction", False),)),
    Row("ablation-B", "IR-Pred w/o intention", "trained", model=(("use_intention", False),)),
    Row("ablation-C", "IR-Pred w/o risk", "trained"),
    Row("ablation-rel", "IR-Pred w/o relative enc.", "trained", model=(("use_relative_encoding", False),)),
    Row("dipp", "DIPP", "trained", arch="dipp"),
    Row("s-lstm", "S-LSTM", "trained", arch="s-lstm"),
    Row("sgan", "SGAN", "trained", arch="sgan"),
    Row("sgan-p", "SGAN-P", "trained", arch="sgan-p"),
    Row("pishgu", "Pishgu", "trained", arch="pishgu"),
    Row("cv", "CV", "physics", arch="cv"),
    Row("ca", "CA", "physics", arch="ca"),
    Row("ctrv", "CTRV", "physics", arch="ctrv"),
)}
BASELINES: tuple[str, ...] = ("cv", "ca", "ctrv", "s-lstm", "sgan", "sgan-p", "pishgu", "dipp")
ABLATIONS: dict[str, str] = {"A": "ablation-A", "B": "ablation-B", "C": "ablation-C", "D": "irpred"}
PHYSICS: tuple[str, ...] = tuple(n for n, r in ROWS.items() if r.kind == "physics")
DEFAULT_MODELS: tuple[str, ...] = tuple(ROWS)


def row_config(row: Row, base: ExperimentConfig | None, data_path: str, budget: Budget) -> ExperimentConfig:
    """The experiment config that trains (or, for physics rows, builds) ``row`` under ``budget``."""
    base = base or load_config("reference")
    model = dataclasses.replace(base.model, arch=row.arch, sigma_calibration=False, **dict(row.model))
    # every row trains without the risk stage except D; D's risk stage covers its last risk_epochs epochs
    loss_over: dict[str, Any] = {"use_risk": False, **dict(row.loss)}
    if loss_over["use_risk"]:
        if budget.risk_epochs == 0:
            loss_over["use_risk"] = False
        else:
            loss_over["risk_start_epoch"] = budget.epochs - budget.risk_epochs + 1
    loss = dataclasses.replace(base.loss, **loss_over)
    train = dataclasses.replace(base.train, epochs=budget.epochs, seed=budget.seed, num_threads=1)
    data = dataclasses.replace(base.data, source="cache", path=data_path, max_samples=budget.train_samples,
                               max_eval_samples=budget.val_samples)
    return dataclasses.replace(base, model=model, loss=loss, train=train, data=data)
