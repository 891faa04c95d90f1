# The two commands of the README: `make demo` (the whole pipeline on the tiny synthetic config) and
# `make test` (ruff, the nightly workflow's schema check and security audit, then the test suite). Both create .venv
# when it is missing.

PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
WORKDIR ?= calibpipe-work
PYTEST_ARGS ?= -q

.PHONY: demo test bench clean

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

# pip compiles what it installs on one core; compileall does it on every core (a fresh demo install 48 s -> 38 s).
# Like pip, it leaves to the interpreter the few files that do not compile under this Python (one of torch's tests
# is Python 3.12 only), hence `|| true`.
PIP_INSTALL := $(BIN)/python -m pip install --quiet --disable-pip-version-check --no-compile
COMPILE := $(BIN)/python -m compileall -q -j 0 $(VENV)/lib > /dev/null || true

# calibpipe and what it needs to run (the demo); the test extra on top of it (make test, the benchmarks)
$(VENV)/.installed: pyproject.toml | $(BIN)/python
	$(PIP_INSTALL) -e .
	$(COMPILE)
	touch $@

$(VENV)/.installed-test: $(VENV)/.installed
	$(PIP_INSTALL) -e '.[test]'
	$(COMPILE)
	touch $@

demo: $(VENV)/.installed
	$(BIN)/calibpipe --config configs/tiny.yaml --workdir $(WORKDIR) demo

test: $(VENV)/.installed-test
	$(BIN)/ruff check .
	$(BIN)/check-jsonschema --builtin-schema vendor.github-workflows workflows/nightly.yml
	$(BIN)/zizmor --offline --quiet workflows/nightly.yml
	$(BIN)/python -m pytest $(PYTEST_ARGS)

bench: $(VENV)/.installed-test
	@for script in tests/benchmarks/bench_*.py; do echo "== $$script"; $(BIN)/python $$script || exit 1; done

clean:
	rm -rf $(WORKDIR) .pytest_cache
