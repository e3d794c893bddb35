# The car-side bridge firmware: host library (for the emulator and tests), C unit
# tests, and the cross build for the board (STM32G431, arm-none-eabi-gcc).
#   make host    build/host/libresdob_bridge.so
#   make test    build and run the core's C unit tests
#   make cross   build/stm32g431/bridge.elf (+ .bin), warnings as errors
# Outputs are written to a temporary name and renamed, so a process loading the
# library never sees a half-written file.
CC ?= cc
CROSS ?= arm-none-eabi-
BUILD ?= build
WARN := -std=c11 -pedantic -Wall -Wextra -Werror -Wconversion -Wshadow
CORE_SRC := core/bridge.c
CORE_HDR := core/bridge.h core/resdob_dbc.h
HOST_LIB := $(BUILD)/host/libresdob_bridge.so
TEST_BIN := $(BUILD)/host/test_core
BOARD := board/stm32g431
BOARD_SRC := $(BOARD)/startup.c $(BOARD)/hal_stm32g431.c $(BOARD)/main.c
ELF := $(BUILD)/stm32g431/bridge.elf
MCU := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16

.PHONY: host test cross all clean
all: host test cross

host: $(HOST_LIB)
$(HOST_LIB): $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(dir $@)
	$(CC) $(WARN) -O2 -fPIC -shared -o $@.tmp.$$$$ $(CORE_SRC) && mv -f $@.tmp.$$$$ $@

test: $(TEST_BIN)
	./$(TEST_BIN)
$(TEST_BIN): tests/test_core.c $(CORE_SRC) $(CORE_HDR)
	@mkdir -p $(dir $@)
	$(CC) $(WARN) -O1 -g -Icore -o $@ tests/test_core.c $(CORE_SRC)

cross: $(ELF)
$(ELF): | cross-toolchain
$(ELF): $(CORE_SRC) $(CORE_HDR) $(BOARD_SRC) $(BOARD)/stm32g431.h hal/hal.h $(BOARD)/stm32g431kb.ld
	@mkdir -p $(dir $@)
	$(CROSS)gcc $(WARN) $(MCU) -Os -ffunction-sections -fdata-sections -ffreestanding -Icore -Ihal -I$(BOARD) \
	  -nostartfiles --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections -Wl,-T,$(BOARD)/stm32g431kb.ld \
	  -Wl,-Map,$(BUILD)/stm32g431/bridge.map -o $@ $(CORE_SRC) $(BOARD_SRC)
	$(CROSS)objcopy -O binary $@ $(BUILD)/stm32g431/bridge.bin
	$(CROSS)size $@

.PHONY: cross-toolchain
cross-toolchain:
	@command -v $(CROSS)gcc > /dev/null || { echo "$(CROSS)gcc not found: apt-get install gcc-arm-none-eabi (.ci/run does)" >&2; exit 2; }

clean:
	rm -rf $(BUILD)
