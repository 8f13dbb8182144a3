# Makefile of the flexlink controller firmware bundle (see README.md).
#
#   make host           libflexctl.so (ctypes / host tests) and golden_runner, host gcc
#   make check          host, then golden_runner on every *.golden / golden.bin here
#   make cortex-m4      object files for Cortex-M4 (soft-float ABI), size and stack report
#   make cortex-m0plus  the same for Cortex-M0+
#   make emu-cortex-m4  the bare-metal image the emulator runs (emu_harness.c, emu.ld);
#   make emu-cortex-m0plus                            also for Cortex-M0+
#
# Needs the generated files of `flexlink export-c`: flexctl_params.h, flexctl_tables.c,
# config.mk (and flexlink_can.[ch] for the CAN code).

-include config.mk
MAX_HIDDEN ?= 32
BUILD ?= build

CC ?= gcc
WARN = -std=c99 -Wall -Wextra -Werror -pedantic -Wshadow -Wconversion -Wno-sign-conversion
CFLAGS_COMMON = $(WARN) -O2 -DFLEXCTL_MAX_HIDDEN=$(MAX_HIDDEN)
EXTRA_CFLAGS ?=

CORE_SRC = flexctl.c flexctl_supervisor.c flexctl_crc.c flexctl_friction.c fixed.c tables.c flexctl_tables.c
CAN_SRC = $(wildcard flexlink_can.c) flexlink_e2e.c flexlink_secoc.c flexlink_nvm.c
HOST_SRC = $(CORE_SRC) $(CAN_SRC) flexctl_host.c

ARM_PREFIX ?= arm-none-eabi-
ARM_CC = $(ARM_PREFIX)gcc
ARM_FLAGS = $(CFLAGS_COMMON) -mthumb -mfloat-abi=soft -ffreestanding -ffunction-sections -fdata-sections \
	-fstack-usage -fcallgraph-info=su
ARM_SRC = $(CORE_SRC) $(CAN_SRC) example_main.c

.PHONY: host check cortex-m4 cortex-m0plus emu-cortex-m4 emu-cortex-m0plus clean

host: $(BUILD)/libflexctl.so $(BUILD)/golden_runner

$(BUILD)/libflexctl.so: $(HOST_SRC) *.h | $(BUILD)
	$(CC) $(CFLAGS_COMMON) $(EXTRA_CFLAGS) -fPIC -shared -o $@ $(HOST_SRC)

$(BUILD)/golden_runner: $(HOST_SRC) golden_runner.c *.h | $(BUILD)
	$(CC) $(CFLAGS_COMMON) $(EXTRA_CFLAGS) -o $@ $(HOST_SRC) golden_runner.c

check: host
	for f in $(wildcard *.golden golden.bin); do $(BUILD)/golden_runner $$f || exit 1; done

# Cortex-M: one object per source, a relocatable link of them all (what a firmware links),
# sizes per object and in total, the stack usage per function and the undefined symbols.
define ARM_TARGET
$(BUILD)/$(1)/%.o: %.c *.h | $(BUILD)/$(1)
	$(ARM_CC) $(ARM_FLAGS) -mcpu=$(1) -c -o $$@ $$<

$(BUILD)/$(1)/flexctl_all.o: $(addprefix $(BUILD)/$(1)/,$(ARM_SRC:.c=.o))
	$(ARM_PREFIX)ld -r -o $$@ $$^

$(1): $(BUILD)/$(1)/flexctl_all.o
	@echo "== $(1): size (text data bss) per object and linked"
	@$(ARM_PREFIX)size $(addprefix $(BUILD)/$(1)/,$(ARM_SRC:.c=.o)) $(BUILD)/$(1)/flexctl_all.o
	@echo "== $(1): stack usage per function [bytes]"
	@cat $(BUILD)/$(1)/*.su
	@echo "== $(1): undefined symbols (must hold no __aeabi_f*/__aeabi_d*, malloc, free, calloc, realloc)"
	@$(ARM_PREFIX)nm -u $(BUILD)/$(1)/flexctl_all.o

$(BUILD)/$(1):
	mkdir -p $$@
endef
$(eval $(call ARM_TARGET,cortex-m4))
$(eval $(call ARM_TARGET,cortex-m0plus))

# The emulator image (firmware_model/cortex_m): the controller and SecOC code with emu_harness.c,
# linked bare-metal by emu.ld (no libc: the harness has memcpy/memset; libgcc for the helpers).
EMU_SRC = flexctl.c flexctl_supervisor.c flexctl_crc.c flexctl_friction.c fixed.c tables.c flexctl_tables.c flexlink_secoc.c emu_harness.c
EMU_FLAGS = $(CFLAGS_COMMON) -mthumb -mfloat-abi=soft -ffreestanding -ffunction-sections -fdata-sections \
	$(EXTRA_CFLAGS)
define EMU_TARGET
$(BUILD)/emu-$(1)/%.o: %.c *.h | $(BUILD)/emu-$(1)
	$(ARM_CC) $(EMU_FLAGS) -mcpu=$(1) -c -o $$@ $$<

$(BUILD)/emu-$(1)/emu_harness.o: emu_harness.c *.h | $(BUILD)/emu-$(1)
	$(ARM_CC) $(EMU_FLAGS) -mcpu=$(1) -fno-tree-loop-distribute-patterns -c -o $$@ $$<

$(BUILD)/emu-$(1)/flexctl.elf: $(addprefix $(BUILD)/emu-$(1)/,$(EMU_SRC:.c=.o)) emu.ld
	$(ARM_CC) -mcpu=$(1) -mthumb -mfloat-abi=soft -nostdlib -nostartfiles -T emu.ld -Wl,--gc-sections \
		-o $$@ $(addprefix $(BUILD)/emu-$(1)/,$(EMU_SRC:.c=.o)) -lgcc

emu-$(1): $(BUILD)/emu-$(1)/flexctl.elf

$(BUILD)/emu-$(1):
	mkdir -p $$@
endef
$(eval $(call EMU_TARGET,cortex-m4))
$(eval $(call EMU_TARGET,cortex-m0plus))

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)
