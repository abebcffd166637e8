# omnistair: `make demo` runs the main job, `make test` the tests; both set themselves up.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# CPU build of torch for this kind of machine; on a GPU machine install your CUDA torch first
# and run `make setup TORCH_SPEC=` to keep it.
TORCH_SPEC ?= torch==2.13.0

.PHONY: setup demo test test-fast bench clean

setup: $(STAMP)

$(STAMP): requirements.txt constraints.txt pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	if [ -n "$(TORCH_SPEC)" ]; then $(BIN)/pip install -q "$(TORCH_SPEC)"; fi
	$(BIN)/pip install -q -c constraints.txt -r requirements.txt
	$(BIN)/pip install -q --no-deps -e .
	touch $(STAMP)

demo: setup
	$(BIN)/omnistair demo

test: setup
	$(BIN)/python -m pytest -q

test-fast: setup
	$(BIN)/python -m pytest -q -m "not slow"

bench: setup
	$(BIN)/omnistair bench lidar
	$(BIN)/omnistair bench mapping
	$(BIN)/omnistair bench soak --minutes 2

clean:
	rm -rf $(VENV) build *.egg-info
