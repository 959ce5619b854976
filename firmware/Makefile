# Host build of the firmware's protocol code (g++ only; the AVR build of the
# sketch is a later issue, see /work/shared/AVR_ON_THIS_MACHINE.md).
#
#   make -C firmware test               build and run the host test program
#   make -C firmware BUILD=/tmp/x test  build into another folder (what the pytest does)
#   make -C firmware sketch-syntax      compile the sketch against host stubs of the
#                                       Arduino/AVR API (syntax and type check only)
CXX ?= g++
BUILD ?= build
CXXFLAGS ?= -std=c++11 -O2 -Wall -Wextra -Werror -pedantic -Wconversion -Wno-sign-conversion
HEADER := hipwalk_arduino/hipwalk_protocol.h

.PHONY: all test sketch-syntax clean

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

clean:
	rm -rf $(BUILD)
