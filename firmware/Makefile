# labrig reference DAQ firmware.
#   make host     host build: build/labrig-fw-host (the DAQ on a pty) and build/lr-codec (filter for tests)
#   make target   STM32F103C8 "Blue Pill" build with arm-none-eabi-gcc; prints its size
#   make flash-serial PORT=/dev/ttyUSB0   flash over the USB-serial adapter (BOOT0=1, stm32flash)
#   make flash-stlink                     flash with an ST-LINK (st-flash, Debian's stlink-tools)
#   make clean
# TARGET_EXTRA=-DINDEX_ACTIVE_LOW=1 for an index sensor that pulls PB12 low during the pulse.
# BUILD=dir puts the output elsewhere (the tests build into a temporary directory).

BUILD ?= build
CC ?= gcc
CORE := core/lr_core.c core/lr_daq.c
WARN := -Wall -Wextra -Wpedantic -Wshadow -Wconversion -Wno-sign-conversion -Werror
HOST_CFLAGS ?= -std=c99 -O2 -g $(WARN) -Icore

ARM_PREFIX ?= arm-none-eabi-
ARM_CC := $(ARM_PREFIX)gcc
ARM_SIZE := $(ARM_PREFIX)size
ARM_OBJCOPY := $(ARM_PREFIX)objcopy
ARM_OBJDUMP := $(ARM_PREFIX)objdump
TARGET_DIR := $(BUILD)/stm32f103
TARGET_CFLAGS := -std=c99 -Os -g $(WARN) -Icore -mcpu=cortex-m3 -mthumb -ffreestanding -fno-builtin \
  -ffunction-sections -fdata-sections -DLR_BOARD='"stm32f103c8 blue pill"' -DLR_ADC_BITS=12 $(TARGET_EXTRA)
TARGET_LDFLAGS := -nostdlib -T stm32f103/stm32f103c8.ld -Wl,--gc-sections -Wl,-Map=$(TARGET_DIR)/labrig-fw.map
TARGET_SRC := $(CORE) stm32f103/hw_stm32f103.c stm32f103/startup.c

PORT ?= /dev/ttyUSB0

.PHONY: host target clean flash-serial flash-stlink

host: $(BUILD)/labrig-fw-host $(BUILD)/lr-codec

$(BUILD)/labrig-fw-host: host/hw_host.c $(CORE) core/*.h | $(BUILD)
	$(CC) $(HOST_CFLAGS) -o $@ host/hw_host.c $(CORE)

$(BUILD)/lr-codec: host/lr_codec.c core/lr_core.c core/lr_core.h | $(BUILD)
	$(CC) $(HOST_CFLAGS) -o $@ host/lr_codec.c core/lr_core.c

$(BUILD) $(TARGET_DIR):
	mkdir -p $@

target: $(TARGET_DIR)/labrig-fw.elf
	@command -v $(ARM_CC) >/dev/null || { echo "firmware: $(ARM_CC) not found; apt-get install gcc-arm-none-eabi"; exit 1; }
	$(ARM_SIZE) $<

$(TARGET_DIR)/labrig-fw.elf: $(TARGET_SRC) core/*.h stm32f103/*.h stm32f103/stm32f103c8.ld | $(TARGET_DIR)
	@command -v $(ARM_CC) >/dev/null || { echo "firmware: $(ARM_CC) not found; apt-get install gcc-arm-none-eabi"; exit 1; }
	$(ARM_CC) $(TARGET_CFLAGS) $(TARGET_LDFLAGS) -o $@ $(TARGET_SRC) -lgcc
	$(ARM_OBJCOPY) -O binary $@ $(TARGET_DIR)/labrig-fw.bin
	$(ARM_OBJDUMP) -d $@ > $(TARGET_DIR)/labrig-fw.lst

flash-serial: $(TARGET_DIR)/labrig-fw.elf
	stm32flash -w $(TARGET_DIR)/labrig-fw.bin -v -g 0x0 $(PORT)

flash-stlink: $(TARGET_DIR)/labrig-fw.elf
	st-flash --reset write $(TARGET_DIR)/labrig-fw.bin 0x08000000

clean:
	rm -rf $(BUILD)
