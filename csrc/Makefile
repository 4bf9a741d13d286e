# csrc/Makefile: the C core as a static library, for the host or for a Cortex-M4F.
#
#   make -C csrc                        host static library build/host/libtsg.a (cc, double;
#                                       PRECISION=float for the float build)
#   make -C csrc PLATFORM=cortex-m4f    float core for a Cortex-M4F with arm-none-eabi-gcc:
#                                       build/cortex-m4f/libtsg.a, the benchmark image
#                                       tsg_bench.elf (core + host/tsg_target_bench.c + newlib libm),
#                                       the processor-in-the-loop image tsg_pil.elf (the same core
#                                       objects + host/tsg_target_pil.c: one period per call),
#                                       and a report: text/data/bss of the core, the frame of
#                                       tsg_step and its worst-case stack including libm callees
#
# Variables: BUILD (output folder, default build/$(PLATFORM)), HEADER (gains header of the
# benchmark image, default ../gains/paper_case1.h), CROSS (toolchain prefix), PYTHON (for the
# stack report), OPT (default -O2), FAST_POW (1: -DTSG_FAST_POW, the fast float powers of
# tsg_fastmath.c instead of libm's exp2f/log2f; default 1 for cortex-m4f, 0 for the host),
# STEP (a design-specialized step file written by `tsgyro-rt synth --step`, e.g.
# ../gains/paper_case1_step.c: compiled into the library with -DTSG_SPECIALIZED_STEP in place
# of the generic tsg_step; for cortex-m4f give the HEADER of the same design).
# Every object is compiled with the project's strict warning set and without FMA contraction.

PLATFORM  ?= host
BUILD     ?= build/$(PLATFORM)
OPT       ?= -O2
PYTHON    ?= python3
HEADER    ?= ../gains/paper_case1.h
PRECISION ?= double
ifeq ($(PLATFORM),cortex-m4f)
  FAST_POW ?= 1
else
  FAST_POW ?= 0
endif
FAST_FLAGS := $(if $(filter 1,$(FAST_POW)),-DTSG_FAST_POW,)
STEP      ?=

STRICT := -std=c99 -pedantic -Wall -Wextra -Wconversion -Wdouble-promotion -Wshadow \
          -Wstrict-prototypes -Werror
comma  := ,
SRCDIR := $(patsubst %/,%,$(dir $(abspath $(lastword $(MAKEFILE_LIST)))))
# The firmware core: every .c at the top of csrc/ (host/ holds host and test code only).
CORE_SRCS := $(sort $(wildcard $(SRCDIR)/*.c))
CORE_HDRS := $(sort $(wildcard $(SRCDIR)/*.h))
CORE_OBJS  = $(patsubst $(SRCDIR)/%.c,$(BUILD)/%.o,$(CORE_SRCS))
ifneq ($(STEP),)
  STEP_SRC  := $(abspath $(STEP))
  STEP_OBJ  := $(BUILD)/$(notdir $(STEP_SRC:.c=.o))
  STEP_FLAGS := -DTSG_SPECIALIZED_STEP
endif
LIB_OBJS   = $(CORE_OBJS) $(STEP_OBJ)

ifeq ($(PLATFORM),host)
  PREC_FLAGS := $(if $(filter float,$(PRECISION)),-DTSG_USE_FLOAT,)
  ALL_CFLAGS := $(STRICT) $(OPT) -ffp-contract=off $(PREC_FLAGS) $(FAST_FLAGS) $(STEP_FLAGS) $(CFLAGS)
  AR_TOOL    := $(AR)
  GOALS      := $(BUILD)/libtsg.a
else ifeq ($(PLATFORM),cortex-m4f)
  CROSS      ?= arm-none-eabi-
  CC         := $(CROSS)gcc
  AR_TOOL    := $(CROSS)ar
  SIZE       := $(CROSS)size
  OBJDUMP    := $(CROSS)objdump
  NM         := $(CROSS)nm
  ARCH       := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard
  ALL_CFLAGS := $(STRICT) $(ARCH) $(OPT) -ffunction-sections -fdata-sections -ffp-contract=off \
                -DTSG_USE_FLOAT $(FAST_FLAGS) $(STEP_FLAGS) -fstack-usage -fcallgraph-info=su $(CFLAGS)
  LDFLAGS_M4 := $(ARCH) -nostartfiles --specs=nosys.specs -Wl,--gc-sections \
                -T $(SRCDIR)/host/tsg_target.ld -Wl,-Map=$(BUILD)/tsg_bench.map
  PARAMS_INIT := $(shell sed -n 's/^\#define[ \t]*\(TSG_[A-Z0-9_]*_PARAMS_INIT\).*/\1/p' $(HEADER) 2>/dev/null)
  BENCH_DEFS := -I$(SRCDIR) -I$(abspath $(dir $(HEADER))) '-DTSG_TARGET_HEADER="$(notdir $(HEADER))"' \
                -DTSG_TARGET_PARAMS=$(PARAMS_INIT)
  LDFLAGS_PIL := $(ARCH) -nostartfiles --specs=nosys.specs -Wl,--gc-sections -T $(SRCDIR)/host/tsg_target.ld \
                 -Wl,--entry=tsg_target_pil_step -Wl,--undefined=tsg_target_pil_reset -Wl,-Map=$(BUILD)/tsg_pil.map
  GOALS      := $(BUILD)/libtsg.a $(BUILD)/tsg_bench.elf $(BUILD)/tsg_bench.lst $(BUILD)/tsg_pil.elf report
else
  $(error PLATFORM must be host or cortex-m4f, got '$(PLATFORM)')
endif

.PHONY: all report clean FORCE
all: $(GOALS)

$(BUILD):
	mkdir -p $@

# Rebuild everything when the flags or the header change.
$(BUILD)/flags.txt: FORCE | $(BUILD)
	@echo '$(CC) $(ALL_CFLAGS) $(HEADER) $(STEP)' | cmp -s - $@ || echo '$(CC) $(ALL_CFLAGS) $(HEADER) $(STEP)' > $@

$(CORE_OBJS): $(BUILD)/%.o: $(SRCDIR)/%.c $(CORE_HDRS) $(BUILD)/flags.txt
	$(CC) $(ALL_CFLAGS) -c $< -o $@

ifneq ($(STEP),)
$(STEP_OBJ): $(STEP_SRC) $(CORE_HDRS) $(BUILD)/flags.txt
	$(CC) $(ALL_CFLAGS) -I$(SRCDIR) -c $< -o $@
endif

$(BUILD)/libtsg.a: $(LIB_OBJS)
	rm -f $@
	$(AR_TOOL) rcs $@ $^

ifeq ($(PLATFORM),cortex-m4f)
ifeq ($(PARAMS_INIT),)
  $(error $(HEADER): no TSG_<NAME>_PARAMS_INIT macro; pass HEADER=<a header from tsgyro-rt synth>)
endif

$(BUILD)/tsg_host.o: $(SRCDIR)/host/tsg_host.c $(SRCDIR)/host/tsg_host.h $(SRCDIR)/tsg_ctrl.h $(BUILD)/flags.txt
	$(CC) $(ALL_CFLAGS) -c $< -o $@

$(BUILD)/tsg_target_bench.o: $(SRCDIR)/host/tsg_target_bench.c $(SRCDIR)/host/tsg_target_bench.h \
                             $(SRCDIR)/tsg_ctrl.h $(HEADER) $(BUILD)/flags.txt
	$(CC) $(ALL_CFLAGS) $(BENCH_DEFS) -c $< -o $@

$(BUILD)/tsg_bench.elf: $(LIB_OBJS) $(BUILD)/tsg_host.o $(BUILD)/tsg_target_bench.o $(SRCDIR)/host/tsg_target.ld
	$(CC) $(LDFLAGS_M4) $(LIB_OBJS) $(BUILD)/tsg_host.o $(BUILD)/tsg_target_bench.o -lm -o $@

$(BUILD)/tsg_target_pil.o: $(SRCDIR)/host/tsg_target_pil.c $(SRCDIR)/host/tsg_target_pil.h \
                           $(SRCDIR)/tsg_ctrl.h $(HEADER) $(BUILD)/flags.txt
	$(CC) $(ALL_CFLAGS) $(BENCH_DEFS) -c $< -o $@

$(BUILD)/tsg_pil.elf: $(LIB_OBJS) $(BUILD)/tsg_target_pil.o $(SRCDIR)/host/tsg_target.ld
	$(CC) $(LDFLAGS_PIL) $(LIB_OBJS) $(BUILD)/tsg_target_pil.o -lm -o $@

$(BUILD)/tsg_bench.lst: $(BUILD)/tsg_bench.elf
	$(OBJDUMP) -d $< > $@

# text/data/bss of the core objects, the step's own frame (.su) and the worst-case stack of
# tsg_step over its call graph (our frames from .su, libm frames from the disassembly).
report: $(BUILD)/tsg_bench.elf $(BUILD)/tsg_bench.lst
	@echo "== Cortex-M4F float core ($(OPT), $(notdir $(HEADER))$(if $(STEP),$(comma) step $(notdir $(STEP)),)) =="
	@$(SIZE) -t $(LIB_OBJS)
	@sz=$$($(NM) -S $(LIB_OBJS) | awk '$$4 == "tsg_step" {print $$2}'); echo "tsg_step code: $$((0x$$sz)) bytes"
	@grep -h ':tsg_step\b' $(BUILD)/*.su | sed 's/^.*:tsg_step/tsg_step frame (gcc -fstack-usage):/'
	@if command -v $(PYTHON) >/dev/null 2>&1; then \
	  PYTHONPATH=$(abspath $(SRCDIR)/../python) $(PYTHON) -m tsgyro_rt.cm4 stack $(BUILD)/tsg_bench.elf \
	    --root tsg_step --su-dir $(BUILD) --objdump $(OBJDUMP); \
	else echo "($(PYTHON) not found: worst-case stack not computed)"; fi
endif

clean:
	rm -rf build

FORCE:
