# tsgyro-rt: every target works from a fresh clone on a bare machine with python3 >= 3.11 and a C compiler.
SHELL := /bin/bash
.SHELLFLAGS := -o pipefail -c
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
OUT    ?= out

# System tools the tests use beyond python3/gcc: binary=Debian package pairs, installed with
# apt-get when missing (CI runs as root on a bare Debian machine).
SYSDEPS := clang=clang gcovr=gcovr cppcheck=cppcheck clang-tidy=clang-tidy \
           arm-none-eabi-gcc=gcc-arm-none-eabi cmake=cmake
# Debian packages without a binary of their own (clang's fuzzer/sanitizer runtime, newlib for the M4F)
SYSDEPS_LIBS := libclang-rt-14-dev libnewlib-arm-none-eabi
FUZZ_SECONDS ?= 300

.PHONY: all demo test gains bench coverage fuzz clean distclean sysdeps

all: test

$(STAMP): pyproject.toml setup.py python/tsgyro_rt/_build.py $(wildcard csrc/*.c csrc/*.h csrc/host/*.c csrc/host/*.h)
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip setuptools wheel
	$(PY) -m pip install --quiet -e '.[test,campaign]'
	touch $@

## demo: synthesize the paper design (header, JSON, report, specialized step) and run the paper's case 1 in the loop, to $(OUT)/
demo: $(STAMP)
	mkdir -p $(OUT)
	$(VENV)/bin/tsgyro-rt synth gains/paper_case1.toml --header $(OUT)/paper_case1.h --json $(OUT)/paper_case1.json \
	  --step $(OUT)/paper_case1_step.c | tee $(OUT)/paper_case1_report.txt
	$(VENV)/bin/tsgyro-rt sil paper_case1 --out $(OUT)/sil/paper_case1

## sysdeps: install missing system tools (clang, gcovr, cppcheck, the arm-none-eabi toolchain, ...) with apt-get if we can; the tests need them
sysdeps:
	@missing=""; \
	for pair in $(SYSDEPS); do b=$${pair%%=*}; p=$${pair#*=}; \
	  command -v $$b >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if command -v dpkg-query >/dev/null 2>&1; then for p in $(SYSDEPS_LIBS); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "ok installed" || missing="$$missing $$p"; done; fi; \
	if [ -n "$$missing" ]; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	    echo "installing$$missing (apt-get)"; \
	    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing >/dev/null; \
	  else echo "missing:$$missing; install them (Debian: apt-get install$$missing)" >&2; exit 1; fi; \
	fi

## test: the whole test suite, on every core (pytest-xdist; PYTEST_WORKERS=0 runs it in one process)
PYTEST_WORKERS ?= auto
test: $(STAMP) sysdeps
	$(PY) -m pytest -q -n $(PYTEST_WORKERS)

## bench: pytest-benchmark timings of bench/ (one step via cffi, the C loop, numpy reference, LMI synthesis)
bench: $(STAMP)
	mkdir -p $(OUT)
	$(PY) -m pytest bench/ -q -p no:cacheprovider --benchmark-json=$(OUT)/bench.json
	@echo "wrote $(OUT)/bench.json"

## gains: regenerate the committed headers, reports and specialized steps in gains/ from their TOML files
gains: $(STAMP)
	for f in gains/*.toml; do $(VENV)/bin/tsgyro-rt synth $$f --header $${f%.toml}.h --json $${f%.toml}.json \
	  --step $${f%.toml}_step.c > /dev/null || exit 1; done

## coverage: line and branch coverage of csrc/tsg_ctrl.c under the C tests (goal 100 % / >= 95 %)
coverage: $(STAMP) sysdeps
	$(PY) tests/c/coverage.py --out $(OUT)/coverage

## fuzz: run the libFuzzer target of the step for FUZZ_SECONDS (default 300), double build
fuzz: $(STAMP) sysdeps
	mkdir -p $(OUT)/fuzz/corpus
	clang -g -O1 -std=c99 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -Icsrc \
	  tests/c/tsg_fuzz.c csrc/tsg_ctrl.c -lm -o $(OUT)/fuzz/tsg_fuzz
	$(OUT)/fuzz/tsg_fuzz -max_total_time=$(FUZZ_SECONDS) -print_final_stats=1 $(OUT)/fuzz/corpus

clean:
	rm -rf $(OUT) build *.egg-info python/*.egg-info .pytest_cache
	find . -name __pycache__ -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) python/tsgyro_rt/_tsg_*.so
