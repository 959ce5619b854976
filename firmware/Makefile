# Host build of the firmware's protocol code (g++), the sketch for the real
# chips (avr-gcc through Debian's arduino-mk, arduino.mk) and the simavr
# harness that runs the built binary in the loop (simavr/).
#
#   make -C firmware test               build and run the host test program
#   make -C firmware BUILD=/tmp/x test  build into another folder (what the pytests do)
#   make -C firmware sketch-syntax      compile the sketch against host stubs of the
#                                       Arduino/AVR API (syntax and type check only)
#   make -C firmware avr                the sketch for the Uno (1 leg) and the Mega 2560
#                                       (2 legs): $(BUILD)/uno/hipwalk_arduino.elf, .hex;
#                                       $(BUILD)/mega/...
#                                       and $(BUILD)/<board>/hipwalk_build_id.h (the build identity)
#   make -C firmware harness            $(BUILD)/hipwalk_simavr (firmware/simavr/)
CXX ?= g++
BUILD ?= build
CXXFLAGS ?= -std=c++11 -O2 -Wall -Wextra -Werror -pedantic -Wconversion -Wno-sign-conversion
HEADER := hipwalk_arduino/hipwalk_protocol.h

.PHONY: all test sketch-syntax avr avr-uno avr-mega harness clean

all: $(BUILD)/host_test

$(BUILD)/host_test: test/host_test.cpp $(HEADER)
	@mkdir -p $(BUILD)
	$(CXX) $(CXXFLAGS) -Wno-conversion -o $@ test/host_test.cpp

test: $(BUILD)/host_test
	$(CXX) $(CXXFLAGS) -fsyntax-only -x c++ $(HEADER)
	$(BUILD)/host_test selftest
	$(BUILD)/host_test vectors test/vectors.txt

# The sketch as C++ with stub headers standing in for Arduino.h and avr/*.h.
sketch-syntax: hipwalk_arduino/hipwalk_arduino.ino $(HEADER)
	@mkdir -p $(BUILD)
	$(CXX) -std=gnu++11 -fsyntax-only -Wall -Wextra -Werror -Itest/arduino_stub -Ihipwalk_arduino \
	  -include Arduino.h -x c++ hipwalk_arduino/hipwalk_arduino.ino

# Arduino.mk runs in the sketch's folder; the objects go to $(BUILD), never the source tree.
ARDUINO_MK = $(MAKE) -C hipwalk_arduino -f $(CURDIR)/arduino.mk

UNO_FLAGS := BOARD_TAG=uno LEGS=1
MEGA_FLAGS := BOARD_TAG=mega BOARD_SUB=atmega2560 LEGS=2

# The build identity (the identity frame of docs/PROTOCOL.md): the first 16 hex
# digits of the SHA-256 of the sketch's sources, the board's flags and the
# compiler's version, so the same sources and flags give the same identity.
# Written to $(OBJDIR)/hipwalk_build_id.h only when it changes (arduino-mk's
# dependency files then rebuild what includes it); arduino.mk forces it into
# every compilation.
SKETCH_SOURCES := hipwalk_arduino/hipwalk_arduino.ino $(HEADER) arduino.mk
AVR_CC_VERSION := $(shell avr-gcc --version 2>/dev/null | head -n 1)
build_id = $(shell { cat $(SKETCH_SOURCES); echo '$(1) $(AVR_CC_VERSION)'; } | sha256sum | cut -c1-16)
define write_build_id
	@mkdir -p $(1)
	@echo '#define HIPWALK_BUILD_ID 0x$(2)ULL' > $(1)/hipwalk_build_id.h.new
	@if cmp -s $(1)/hipwalk_build_id.h.new $(1)/hipwalk_build_id.h; then rm $(1)/hipwalk_build_id.h.new; \
	  else mv $(1)/hipwalk_build_id.h.new $(1)/hipwalk_build_id.h; fi
endef

avr: avr-uno avr-mega

avr-uno:
	$(call write_build_id,$(abspath $(BUILD))/uno,$(call build_id,$(UNO_FLAGS)))
	$(ARDUINO_MK) $(UNO_FLAGS) OBJDIR=$(abspath $(BUILD))/uno

avr-mega:
	$(call write_build_id,$(abspath $(BUILD))/mega,$(call build_id,$(MEGA_FLAGS)))
	$(ARDUINO_MK) $(MEGA_FLAGS) OBJDIR=$(abspath $(BUILD))/mega

harness: $(BUILD)/hipwalk_simavr

$(BUILD)/hipwalk_simavr: simavr/hipwalk_simavr.c
	@mkdir -p $(BUILD)
	$(CC) -std=gnu11 -O2 -Wall -Wextra -Werror -I/usr/include/simavr -o $@ $< -lsimavr -lsimavrparts -lutil -lpthread

clean:
	rm -rf $(BUILD)
