#!/usr/bin/env bash
# Compile-check the firmware for the Uno/Nano (ATmega328P, 16 MHz) without arduino-cli, and print
# its flash/RAM use.  Needs Debian's gcc-avr, avr-libc and arduino-core-avr.  The three sensor
# libraries are replaced by the API stand-ins in stubs/ (their real code adds a few kB of flash
# and ~40 bytes of RAM); flash the real thing with arduino-cli (README.md).  WString.cpp (unused;
# it needs a newer compiler than Debian's gcc-avr 5.4) is left out.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
sketch="$here/../finray_daq/finray_daq.ino"
core=/usr/share/arduino/hardware/arduino/avr
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
flags=(-mmcu=atmega328p -DF_CPU=16000000L -DARDUINO=10819 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR -Os
       -ffunction-sections -fdata-sections -Wall -Wextra -Wno-unused-parameter
       -I"$core/cores/arduino" -I"$core/variants/standard" -I"$core/libraries/Wire/src"
       -I"$core/libraries/Wire/src/utility" -I"$here/stubs")
{ echo '#include <Arduino.h>'; cat "$sketch"; } > "$out/sketch.cpp"
objs=()
for src in "$core"/cores/arduino/*.c $(ls "$core"/cores/arduino/*.cpp | grep -v WString.cpp) "$core"/libraries/Wire/src/*.cpp \
           "$core"/libraries/Wire/src/utility/*.c "$out/sketch.cpp"; do
  obj="$out/$(basename "$src").o"
  case "$src" in
    *.c) avr-gcc "${flags[@]}" -w -std=gnu11 -c "$src" -o "$obj" ;;
    "$out/sketch.cpp") avr-g++ "${flags[@]}" -Werror -std=gnu++11 -fno-exceptions -fno-threadsafe-statics \
         -c "$src" -o "$obj" ;;
    *) avr-g++ "${flags[@]}" -w -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -c "$src" -o "$obj" ;;
  esac
  objs+=("$obj")
done
avr-gcc -mmcu=atmega328p -Os -Wl,--gc-sections -o "$out/finray_daq.elf" "${objs[@]}" -lm
avr-size -C --mcu=atmega328p "$out/finray_daq.elf"
