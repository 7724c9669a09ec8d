# Two entry points for a fresh machine: `make run` and `make test`.
# Both bootstrap .venv idempotently (re-installs only when pyproject.toml changed).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-quick lint bench install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

install: $(STAMP)

run: $(STAMP)
	$(BIN)/ramiel-lab run trial=continuous_hop

# the test command (README; what CI runs): the lint gate and every test, slow ones
# included: -m "" overrides pyproject's addopts -m 'not slow'
test: lint $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile -m ""

# the quick loop while developing: everything but the tests marked slow
test-quick: lint $(STAMP)
	$(BIN)/python -m pytest -q -n 2 --dist loadfile

# the lint gate: ruff (rules in pyproject.toml) on everything, mypy on the core package
lint: $(STAMP)
	$(BIN)/ruff check .
	$(BIN)/mypy

bench: $(STAMP)
	$(BIN)/python -m benchmarks

clean:
	rm -rf $(VENV) build *.egg-info
