# The sketch for the real chips, with Debian's arduino-mk (Arduino.mk) and
# avr-gcc. Called by the firmware Makefile's `avr-uno` / `avr-mega` targets
# (`make -C firmware avr BUILD=...`), from the sketch folder:
#
#   make -C hipwalk_arduino -f ../arduino.mk BOARD_TAG=uno OBJDIR=/abs/build/uno LEGS=1
#
# -DDECIMAL_DIG=17: Debian's arduino-core-avr 1.8.7 does not compile with its
# gcc-avr 5.4 otherwise (WString.cpp: 'DECIMAL_DIG' was not declared).
ARDUINO_DIR ?= /usr/share/arduino
ARDUINO_LIBS = SPI
LEGS ?= 2
CXXFLAGS_STD = -std=gnu++11 -fno-threadsafe-statics -DDECIMAL_DIG=17
CPPFLAGS += -DHIPWALK_LEGS=$(LEGS)
# The build identity written by the firmware Makefile (absent: the sketch says 0).
CPPFLAGS += $(if $(wildcard $(OBJDIR)/hipwalk_build_id.h),-include $(OBJDIR)/hipwalk_build_id.h)
TARGET = hipwalk_arduino
MONITOR_PORT = /dev/null
include $(ARDUINO_DIR)/Arduino.mk
