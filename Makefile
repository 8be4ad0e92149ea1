# The two set-up commands of the README: `make demo` (the main job on the built-in scene) and
# `make test` (every test). Both build everything from the project's own files into .venv.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
PIP_FLAGS ?=

.PHONY: venv install demo lint test test-rust test-python bench bench-planning clean

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --upgrade pip

venv: $(BIN)/python

# `pip install .` builds the release wheel with maturin (PEP 517 builds default to --release).
# av2 only for the metric cross-check test (tests/test_evaluation_av2.py): its own dependency list pulls in
# heavy packages the checked module never imports, so it is installed without them, beside the two small
# packages that module does import
AV2_CHECK := av2==0.3.6
AV2_CHECK_DEPS := universal-pathlib==0.3.11 pathlib-abc==0.5.2

install: venv
	$(BIN)/python -m pip install $(PIP_FLAGS) ".[test]"
	$(BIN)/python -m pip install $(PIP_FLAGS) $(AV2_CHECK_DEPS)
	$(BIN)/python -m pip install $(PIP_FLAGS) --no-deps $(AV2_CHECK)

# the closed loop: one intersection episode driven by irpred-risk; writes out/demo.gif and out/demo.png
demo: install
	$(BIN)/irpred demo --out-dir out

test-rust:
	cargo fmt --all -- --check
	cargo test -p riskcore -p frenet -p riskcore-bench --release

test-python: install
	$(BIN)/python -m pytest -q

# the lint gate: ruff (rules and line length in pyproject.toml), mypy (its [tool.mypy] section), then
# clippy and rustdoc (broken doc links) with warnings as errors
lint: install
	$(BIN)/ruff check python/irpred benches tests
	$(BIN)/python -m mypy
	cargo clippy --workspace --all-targets -- -D warnings
	RUSTDOCFLAGS="-D warnings" cargo doc --workspace --no-deps --quiet

test: lint test-rust test-python

bench: install
	$(BIN)/python benches/bench_scoring.py

bench-planning: install
	$(BIN)/python benches/bench_planning.py

clean:
	rm -rf $(VENV) target out
