// Compile-check stand-in: the public API of PJRC Encoder (>= 1.4.2) the sketch uses.
// For check_build.sh only; flash the real library (Arduino Library Manager: "Encoder").
#pragma once
#include <Arduino.h>
class Encoder {
 public:
  Encoder(uint8_t a, uint8_t b) { pinMode(a, INPUT_PULLUP); pinMode(b, INPUT_PULLUP); }
  int32_t read() { noInterrupts(); int32_t v = pos_; interrupts(); return v; }
  void write(int32_t p) { noInterrupts(); pos_ = p; interrupts(); }
 private:
  volatile int32_t pos_ = 0;
};
