# needlebend: `make test` and `make demo` create the environment when it is missing.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test demo bench clean

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || { echo "make: creating the virtual environment $(VENV)/"; $(PYTHON) -m venv $(VENV); }
	@echo "make: installing needlebend and its dependencies into $(VENV)/ (the first time takes about a minute)"
	@$(BIN)/python -m pip install --quiet --upgrade pip
	@$(BIN)/python -m pip install --quiet -e '.[test]'
	@touch $(STAMP)
	@echo "make: installed; run the commands as $(BIN)/needlebend ..., or 'source $(BIN)/activate' once, then needlebend ..."

test: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m pytest -q -n auto

demo: $(STAMP)
	MPLBACKEND=Agg $(BIN)/needlebend demo --plot out/demo.png --force
	MPLBACKEND=Agg $(BIN)/needlebend demo-chain --plot out/chain.png --force

bench: $(STAMP)
	$(BIN)/python benchmarks/lumped.py
	$(BIN)/python benchmarks/virtual_sensor.py
	$(BIN)/python benchmarks/recordings.py
	$(BIN)/python benchmarks/simulator.py
	$(BIN)/python benchmarks/simulate_images.py
	$(BIN)/python benchmarks/imaging.py --quick
	$(BIN)/python benchmarks/live.py

clean:
	rm -rf $(VENV) out .pytest_cache
