# Makefile of the flexlink controller firmware bundle (see README.md).
#
#   make host           libflexctl.so (ctypes / host tests) and golden_runner, host gcc
#   make check          host, then golden_runner on every *.golden / golden.bin here
#   make cortex-m4      object files for Cortex-M4 (soft-float ABI), size and stack report
#   make cortex-m0plus  the same for Cortex-M0+
#   make emu-cortex-m4  the bare-metal image the emulator runs (emu_harness.c, emu.ld);
#   make emu-cortex-m0plus                            also for Cortex-M0+
#   make image          the flexlink application for the emulated flexlink-M4 board, HIL board layer:
#                       build/flexlink-m4.elf + build/flexlink-m4.map (board/flexlink-m4.ld, startup_m4.c)
#   make image BOARD=drive   the same with the on-drive board layer: build/flexlink-m4-drive.elf (+ .map)
#   make app-host       build/libflexlink_app.so: the application on the host-test board (board_host.c)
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
# The controller's objects on the Cortex-M4: loops unrolled (the short fixed-count loops of the step: -1.3 % cycles a
# learning step, docs/firmware-cost.md; the same values: the flag changes no arithmetic). Not on the M0+, where it
# costs stack (the 512-byte budget) and flash for no gain.
CORE_FLAGS_cortex-m4 = -funroll-loops
CORE_FLAGS_cortex-m0plus =
CAN_SRC = $(wildcard flexlink_can.c) flexlink_e2e.c flexlink_secoc.c flexlink_nvm.c
HOST_SRC = $(CORE_SRC) $(CAN_SRC) flexctl_host.c

ARM_PREFIX ?= arm-none-eabi-
ARM_CC = $(ARM_PREFIX)gcc
ARM_FLAGS = $(CFLAGS_COMMON) -mthumb -mfloat-abi=soft -ffreestanding -ffunction-sections -fdata-sections \
	-fstack-usage -fcallgraph-info=su
ARM_SRC = $(CORE_SRC) $(CAN_SRC) flexlink_app.c

.PHONY: host check cortex-m4 cortex-m0plus emu-cortex-m4 emu-cortex-m0plus image app-host clean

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
	$(ARM_CC) $(ARM_FLAGS) -mcpu=$(1) $$(if $$(filter $$<,$(CORE_SRC)),$(CORE_FLAGS_$(1))) -c -o $$@ $$<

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
	$(ARM_CC) $(EMU_FLAGS) -mcpu=$(1) $$(if $$(filter $$<,$(CORE_SRC)),$(CORE_FLAGS_$(1))) -c -o $$@ $$<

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

# The application image (board/flexlink-m4.ld): Cortex-M4, soft-float ABI (no FPU use), no C library
# (-nostdlib: no heap, no malloc; startup_m4.c has the memcpy/memset the compiler may call), libgcc for
# the compiler's helpers (64-bit division in the plant-heartbeat resync).
BOARD ?= hil
ifeq ($(BOARD),hil)
IMAGE = flexlink-m4
else
IMAGE = flexlink-m4-$(BOARD)
endif
IMAGE_DIR = $(BUILD)/image-$(BOARD)
APP_SRC = $(CORE_SRC) $(CAN_SRC) flexlink_app.c
IMAGE_SRC = $(APP_SRC) board/startup_m4.c board/board_emu.c board/board_$(BOARD).c
IMAGE_CPU = -mcpu=cortex-m4 -mthumb -mfloat-abi=soft
IMAGE_FLAGS = $(CFLAGS_COMMON) $(IMAGE_CPU) -ffreestanding -ffunction-sections -fdata-sections -I. -Iboard \
	$(EXTRA_CFLAGS)
IMAGE_OBJ = $(addprefix $(IMAGE_DIR)/,$(IMAGE_SRC:.c=.o))

$(IMAGE_DIR)/%.o: %.c *.h board/*.h
	@mkdir -p $(dir $@)
	$(ARM_CC) $(IMAGE_FLAGS) $(if $(filter $<,$(CORE_SRC)),$(CORE_FLAGS_cortex-m4)) -c -o $@ $<

# memcpy / memset must not be turned into calls to themselves
$(IMAGE_DIR)/board/startup_m4.o: board/startup_m4.c *.h board/*.h
	@mkdir -p $(dir $@)
	$(ARM_CC) $(IMAGE_FLAGS) -fno-tree-loop-distribute-patterns -c -o $@ $<

$(BUILD)/$(IMAGE).elf: $(IMAGE_OBJ) board/flexlink-m4.ld
	$(ARM_CC) $(IMAGE_CPU) -nostdlib -nostartfiles -T board/flexlink-m4.ld -Wl,--gc-sections \
		-Wl,-Map=$(BUILD)/$(IMAGE).map -o $@ $(IMAGE_OBJ) -lgcc
	$(ARM_PREFIX)size $@

image: $(BUILD)/$(IMAGE).elf

# The application on the host-test board (tests/firmware_model/test_flexlink_app.py, firmware_model/app_host.py)
$(BUILD)/libflexlink_app.so: $(APP_SRC) board/board_host.c *.h board/*.h | $(BUILD)
	$(CC) $(CFLAGS_COMMON) $(EXTRA_CFLAGS) -I. -fPIC -shared -o $@ $(APP_SRC) board/board_host.c

app-host: $(BUILD)/libflexlink_app.so

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)
