# The rig emulator on Debian's libsimavr (libsimavr-dev): build/scp_rig_emu.
#   make -C firmware/emulator          build
#   make -C firmware/emulator clean
CC      ?= cc
CFLAGS  ?= -O2 -g
CFLAGS  += -std=gnu11 -Wall -Wextra -Werror -I/usr/include/simavr
LDLIBS  += -lsimavr
BUILD    = build

$(BUILD)/scp_rig_emu: scp_rig_emu.c | $(BUILD)
	$(CC) $(CFLAGS) -o $@ $< $(LDLIBS)

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

.PHONY: clean
