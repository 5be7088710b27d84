# Reproducible build of the reference firmware for the Arduino Uno (ATmega328P, 16 MHz) with
# Debian's arduino-mk, arduino-core-avr and gcc-avr: the flags the Arduino IDE uses for the Uno
# (-Os, -flto, -ffunction-sections, gnu11 / gnu++11), warnings as errors for the project's own
# sources. Output: build/scp_device.elf and build/scp_device.hex (ignored by git).
#   make -C firmware            build
#   make -C firmware size       flash / RAM use
#   make -C firmware clean
ARDUINO_DIR    ?= /usr/share/arduino
ARDMK_DIR      ?= /usr/share/arduino
AVR_TOOLS_DIR  ?= /usr
BOARD_TAG       = uno
ARDUINO_LIBS    = Wire
TARGET          = scp_device
OBJDIR          = build
LOCAL_INO_SRCS  = scp_device/scp_device.ino
LOCAL_C_SRCS    = $(wildcard scp_device/*.c)
LOCAL_CPP_SRCS  =
LOCAL_CC_SRCS   =
LOCAL_AS_SRCS   =
LOCAL_PDE_SRCS  =
# The IDE's -DARDUINO for 1.8.x; Debian's core 1.8.7 with gcc-avr 5.4 needs DECIMAL_DIG (WString.cpp).
ARDUINO_VERSION = 10819
CPPFLAGS       += -DARDUINO_AVR_UNO -DDECIMAL_DIG=17
# Only the project's own objects are built with warnings as errors (the core is not ours).
PROJECT_WARNINGS = -Wall -Wextra -Werror
$(OBJDIR)/scp_device/%.o: CPPFLAGS += $(PROJECT_WARNINGS)
ARDUINO_QUIET   = 1

include $(ARDMK_DIR)/Arduino.mk
