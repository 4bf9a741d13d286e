# tsgyro-rt: every target works from a fresh clone on a bare machine with python3 >= 3.11 and a C compiler.
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out

# System tools the tests use beyond python3/gcc; installed with apt-get when missing (CI runs as root).
SYSDEPS_BIN := clang
SYSDEPS_PKG := clang

.PHONY: all demo test gains bench clean distclean sysdeps

all: test

$(STAMP): pyproject.toml setup.py python/tsgyro_rt/_build.py csrc/tsg_ctrl.c csrc/tsg_ctrl.h csrc/host/tsg_host.c csrc/host/tsg_host.h \
          csrc/host/tsg_bench.c csrc/host/tsg_bench.h csrc/host/tsg_clock.h
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip setuptools wheel
	$(PY) -m pip install --quiet -e '.[test]'
	touch $@

## demo: synthesize the paper design, write its header, JSON and report to $(OUT)/
demo: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/tsgyro-rt synth gains/paper_case1.toml --header $(OUT)/paper_case1.h --json $(OUT)/paper_case1.json | tee $(OUT)/paper_case1_report.txt

## sysdeps: install missing system tools (clang) with apt-get if we can; the tests need them
sysdeps:
	@missing=""; for b in $(SYSDEPS_BIN); do command -v $$b >/dev/null 2>&1 || missing="$$missing $$b"; done; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing$$missing (apt-get)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $(SYSDEPS_PKG) >/dev/null; \
	  else echo "missing$$missing: install them (Debian: apt-get install $(SYSDEPS_PKG))" >&2; exit 1; fi; \
	fi

## test: the whole test suite
test: $(STAMP) sysdeps
	$(PY) -m pytest -q

## bench: pytest-benchmark timings of bench/ (one step via cffi, the C loop, numpy reference, LMI synthesis)
bench: $(STAMP)
	mkdir -p $(OUT)
	$(PY) -m pytest bench/ -q -p no:cacheprovider --benchmark-json=$(OUT)/bench.json
	@echo "wrote $(OUT)/bench.json"

## gains: regenerate the committed headers in gains/ from their TOML files
gains: $(STAMP)
	for f in gains/*.toml; do $(VENV)/bin/tsgyro-rt synth $$f --header $${f%.toml}.h --json $${f%.toml}.json > /dev/null || exit 1; done

clean:
	rm -rf $(OUT) build *.egg-info python/*.egg-info .pytest_cache
	find . -name __pycache__ -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) python/tsgyro_rt/_tsg_*.so
