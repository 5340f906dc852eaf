# Builds the simavr harnesses (avrsim/avr_harness.c; flight_harness.c, the FLIGHT firmware's pins) against Debian's libsimavr-dev.
# `pkg-config simavr` is broken on Debian, so the include path and library are spelled out.
MAKEFLAGS += --no-builtin-rules
.SUFFIXES:
HERE := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD ?= $(abspath $(HERE)/..)/build/simavr
CC ?= cc
SIMAVR_INC ?= /usr/include/simavr

all: $(BUILD)/avr_harness $(BUILD)/flight_harness

$(BUILD)/flight_harness: $(HERE)flight_harness.c
	@mkdir -p $(dir $@)
	$(CC) -O2 -g -Wall -Wextra -std=c11 -I$(SIMAVR_INC) $< -o $@ -lsimavr -lpthread

$(BUILD)/avr_harness: $(HERE)avr_harness.c
	@mkdir -p $(dir $@)
	$(CC) -O2 -g -Wall -Wextra -std=c11 -I$(SIMAVR_INC) $< -o $@ -lsimavr -lpthread

clean:
	rm -rf $(BUILD)
