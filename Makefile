# Two commands for a newcomer: `make run` and `make test`.
PYTHON ?= python3.11
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# Type-checked strictly (pyproject.toml [tool.mypy]); ruff checks these and the tests.
TYPED  := planning drivers celld

.PHONY: run test lint typecheck bench clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[dev,twin]'
	@touch $(STAMP)

run: $(STAMP)
	$(BIN)/celld run

test: $(STAMP)
	$(BIN)/python -m pytest -q -p no:cacheprovider

lint: $(STAMP)
	$(BIN)/ruff check $(TYPED) tests benchmarks
	$(BIN)/mypy $(TYPED)

typecheck: $(STAMP)
	$(BIN)/mypy $(TYPED)

bench: $(STAMP)
	for f in benchmarks/bench_*.py; do $(BIN)/python $$f || exit 1; done

clean:
	rm -rf $(VENV) build *.egg-info
