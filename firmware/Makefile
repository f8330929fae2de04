# Smart Prism fusion core: host unit tests and the Cortex-M7 (QEMU mps2-an500) build.
#   make -C firmware test      every core/tests/test_*.c on the host
#   make -C firmware test-m7   the same tests for Cortex-M7, run under qemu-system-arm
#   make -C firmware size-m7   text/data/bss of each M7 test image, worst stack (-fstack-usage)
#   make -C firmware h723      the STM32H723ZG board image build/h723/prism_board_h723.elf (+ .map,
#                              .bin), its text/data/bss and the check against 1 MB flash / 564 kB RAM
#   make -C firmware host-port the application on Linux: build/host/prism_board_host (ports/host)
#   make -C firmware           all of it: host tests, the host port, the h723 image
# Wildcards: every core/src/*.c and drivers/src/*.c is linked into every test program, every
# core/tests/test_*.c, drivers/tests/test_*.c, app/tests/test_*.c and tests/test_*.c is a test
# program (host and M7; tests/ holds the USB tests, the OTG register model includes
# ports/stm32h723/sp_otg.c itself). Only core/ goes
# into the Python binding; drivers/ (SCH16T, RS-232 line capture) is firmware only.

CORE_SRC   := $(sort $(wildcard core/src/*.c) $(wildcard drivers/src/*.c) $(wildcard app/src/*.c))
CORE_HDR   := $(wildcard core/include/*.h) $(wildcard core/tests/*.h) $(wildcard core/tests/vectors/*.h) \
              $(wildcard drivers/tests/*.h) \
              $(wildcard drivers/include/*.h) $(wildcard app/include/*.h) $(wildcard tests/*.h) \
              $(wildcard ports/stm32h723/sp_otg.*)
TEST_SRC   := $(sort $(wildcard core/tests/test_*.c) $(wildcard drivers/tests/test_*.c) \
                     $(wildcard app/tests/test_*.c) $(wildcard tests/test_*.c))
TEST_NAMES := $(notdir $(basename $(TEST_SRC)))

vpath %.c core/src drivers/src app/src core/tests drivers/tests app/tests tests

BUILD      := build
WARN       := -Wall -Wextra -Wpedantic -Wshadow -Wdouble-promotion -Wstrict-prototypes -Werror
INC        := -Icore/include -Idrivers/include -Iapp/include -Icore/tests -Idrivers/tests

# --- host ---------------------------------------------------------------------------------
HOST_CC     ?= cc
HOST_CFLAGS ?= -std=c99 -O2 -g $(WARN) $(INC)
HOST_OBJ    := $(addprefix $(BUILD)/host/obj/,$(notdir $(CORE_SRC:.c=.o)))
HOST_TESTS  := $(addprefix $(BUILD)/host/,$(TEST_NAMES))

# --- Cortex-M7 (mps2-an500 under QEMU, semihosting) ----------------------------------------
M7_CC     ?= arm-none-eabi-gcc
M7_SIZE   ?= arm-none-eabi-size
QEMU      ?= qemu-system-arm
M7_ARCH   := -mcpu=cortex-m7 -mthumb -mfpu=fpv5-d16 -mfloat-abi=hard
M7_CFLAGS := -std=c99 -O2 -g $(M7_ARCH) $(WARN) -Wno-double-promotion $(INC) -ffunction-sections \
             -fdata-sections -fstack-usage
M7_LD     := ports/m7-qemu/mps2_an500.ld
M7_LDFLAGS:= $(M7_ARCH) --specs=rdimon.specs -nostartfiles -T $(M7_LD) -Wl,--gc-sections
M7_PORT   := ports/m7-qemu/startup.c
M7_OBJ    := $(addprefix $(BUILD)/m7/obj/,$(notdir $(CORE_SRC:.c=.o))) $(BUILD)/m7/obj/startup.o
# test_app holds the whole application (sp_app_t with the 108 kB ESKF): more than the 128 kB
# RAM of the QEMU image; it runs on the host only (the STM32H723 image has 320 kB of SRAM).
M7_SKIP   := test_app
M7_TESTS  := $(addprefix $(BUILD)/m7/,$(addsuffix .elf,$(filter-out $(M7_SKIP),$(TEST_NAMES))))
QEMU_TIMEOUT ?= 120

# --- STM32H723ZG board image (ports/stm32h723; the core objects are the M7 ones) --------------
H723_LD   := ports/stm32h723/stm32h723zg.ld
H723_SRC  := ports/stm32h723/startup.c ports/stm32h723/main.c ports/stm32h723/sp_otg.c
H723_OBJ  := $(filter-out $(BUILD)/m7/obj/startup.o,$(M7_OBJ)) \
             $(patsubst ports/stm32h723/%.c,$(BUILD)/h723/obj/%.o,$(H723_SRC))
H723_ELF  := $(BUILD)/h723/prism_board_h723.elf
H723_LDFLAGS := $(M7_ARCH) --specs=nano.specs --specs=nosys.specs -nostartfiles -T $(H723_LD) \
             -Wl,--gc-sections
FLASH_BYTES := 1048576
RAM_BYTES   := 577536
# margin: the image may use at most this share of each (the rest is room to grow)
BUDGET_PCT  := 75
H723_DEFS   ?=   # e.g. -DLINK_BAUD=115200u, -DLINK_OUTPUTS=2 (USB only; 1 UART only, 3 both)

.SECONDARY:
.PHONY: all test test-host test-m7 build-m7 size-m7 h723 host-port bench-m7 clean
all: test host-port h723

# --- the application on Linux (ports/host): SCH16T model + RS-232 bytes from a recording, TCP --
HOST_PORT := $(BUILD)/host/prism_board_host
host-port: $(HOST_PORT)
$(HOST_PORT): ports/host/main.c $(HOST_OBJ) $(CORE_HDR)
	@mkdir -p $(dir $@)
	@echo "  CC+LD (host port) $@"
	@$(HOST_CC) $(HOST_CFLAGS) $< $(HOST_OBJ) -lm -o $@

test: test-host

test-host: $(HOST_TESTS)
	@rc=0; for t in $(HOST_TESTS); do ./$$t || rc=1; done; \
	if [ $$rc -ne 0 ]; then echo "host core tests: FAILED"; exit 1; fi; echo "host core tests: all passed"

$(BUILD)/host/obj/%.o: %.c $(CORE_HDR)
	@mkdir -p $(dir $@)
	@echo "  CC (host) $<"
	@$(HOST_CC) $(HOST_CFLAGS) -c $< -o $@

$(BUILD)/host/test_%: test_%.c $(HOST_OBJ) $(CORE_HDR)
	@mkdir -p $(dir $@)
	@echo "  CC+LD (host) $@"
	@$(HOST_CC) $(HOST_CFLAGS) $< $(HOST_OBJ) -lm -o $@

build-m7: $(M7_TESTS)

test-m7: $(M7_TESTS)
	@rc=0; for t in $(M7_TESTS); do \
	  echo "== qemu-system-arm -M mps2-an500: $$t"; \
	  out=$$(timeout $(QEMU_TIMEOUT) $(QEMU) -M mps2-an500 -nographic -semihosting -kernel $$t 2>&1); st=$$?; \
	  echo "$$out" | grep -v '^\[   OK \]'; \
	  if [ $$st -ne 0 ] || ! echo "$$out" | grep -q ' 0 failed$$'; then echo "   FAILED (exit $$st)"; rc=1; fi; \
	done; if [ $$rc -ne 0 ]; then echo "M7 core tests: FAILED"; exit 1; fi; echo "M7 core tests: all passed"

size-m7: $(M7_TESTS)
	@$(M7_SIZE) $(M7_TESTS)
	@echo "worst stack frame (-fstack-usage, bytes, per function):"
	@cat $(BUILD)/m7/obj/*.su | sort -t'	' -k2 -n -r | head -8

$(BUILD)/m7/obj/%.o: %.c $(CORE_HDR)
	@mkdir -p $(dir $@)
	@echo "  CC (m7) $<"
	@$(M7_CC) $(M7_CFLAGS) -c $< -o $@

$(BUILD)/m7/obj/startup.o: $(M7_PORT)
	@mkdir -p $(dir $@)
	@echo "  CC (m7) $<"
	@$(M7_CC) $(M7_CFLAGS) -c $< -o $@

$(BUILD)/m7/test_%.elf: test_%.c $(M7_OBJ) $(M7_LD) $(CORE_HDR)
	@mkdir -p $(BUILD)/m7/obj
	@echo "  CC+LD (m7) $@"
	@$(M7_CC) $(M7_CFLAGS) -c $< -o $(BUILD)/m7/obj/test_$*.o
	@$(M7_CC) $(M7_LDFLAGS) $(BUILD)/m7/obj/test_$*.o $(M7_OBJ) -lm -Wl,-Map,$(BUILD)/m7/test_$*.map -o $@

$(BUILD)/h723/obj/%.o: ports/stm32h723/%.c ports/stm32h723/h723_regs.h ports/stm32h723/sp_otg.h $(CORE_HDR)
	@mkdir -p $(dir $@)
	@echo "  CC (h723) $<"
	@$(M7_CC) $(M7_CFLAGS) $(H723_DEFS) -Iports/stm32h723 -c $< -o $@

$(H723_ELF): $(H723_OBJ) $(H723_LD)
	@mkdir -p $(dir $@)
	@echo "  LD (h723) $@"
	@$(M7_CC) $(H723_LDFLAGS) $(H723_OBJ) -lm -Wl,-Map,$(BUILD)/h723/prism_board_h723.map -o $@
	@arm-none-eabi-objcopy -O binary $@ $(BUILD)/h723/prism_board_h723.bin

h723: $(H723_ELF)
	@$(M7_SIZE) $(H723_ELF)
	@$(M7_SIZE) $(H723_ELF) | awk -v F=$(FLASH_BYTES) -v R=$(RAM_BYTES) -v P=$(BUDGET_PCT) \
	  -v S=$$(awk '/_stack_size =/ {gsub(/[K;]/,"",$$3); print $$3 * 1024}' $(H723_LD)) \
	  'NR == 2 { flash = $$1 + $$2; ram = $$2 + $$3; \
	    printf "h723: flash %d of %d B (%.1f %%), RAM %d of %d B (%.1f %%, bss incl. the %d B stack); budget %d %%\n", \
	      flash, F, 100 * flash / F, ram, R, 100 * ram / R, S, P; \
	    if (100 * flash > P * F || 100 * ram > P * R) { print "h723: OVER BUDGET"; exit 1 } }'
	@echo "h723: largest stack frames (-fstack-usage, bytes, per function, not per call chain):"
	@cat $(BUILD)/m7/obj/sp_*.su $(BUILD)/h723/obj/*.su | sort -t'	' -k2 -n -r | head -5

# --- benchmark: instructions per IMU sample on the M7 build (QEMU icount: no cycle model) ----
bench-m7: $(BUILD)/m7/bench_m7.elf
	@timeout $(QEMU_TIMEOUT) $(QEMU) -M mps2-an500 -nographic -semihosting -icount shift=0 \
	  -kernel $< | grep -v ' 0 failed$$'
	@echo "bench_m7: largest stack frames of the fusion (-fstack-usage, per function):"
	@cat $(BUILD)/m7/obj/sp_eskf.su $(BUILD)/m7/obj/sp_acf.su $(BUILD)/m7/obj/sp_linalg.su \
	  | sort -t'	' -k2 -n -r | head -3

$(BUILD)/m7/bench_m7.elf: bench/bench_m7.c $(M7_OBJ) $(M7_LD) $(CORE_HDR)
	@mkdir -p $(BUILD)/m7/obj
	@echo "  CC+LD (m7) $@"
	@$(M7_CC) $(M7_CFLAGS) -c $< -o $(BUILD)/m7/obj/bench_m7.o
	@$(M7_CC) $(M7_LDFLAGS) $(BUILD)/m7/obj/bench_m7.o $(M7_OBJ) -lm -o $@

clean:
	rm -rf $(BUILD)
