// Compile-check stand-in: the public API of bogde/HX711 (>= 0.7.5) the sketch uses.
// For check_build.sh only; flash the real library (Arduino Library Manager: "HX711").
#pragma once
#include <Arduino.h>
class HX711 {
 public:
  void begin(byte dout, byte sck, byte gain = 128) { dout_ = dout; sck_ = sck; (void)gain; pinMode(sck, OUTPUT); pinMode(dout, INPUT); }
  bool is_ready() { return digitalRead(dout_) == LOW; }
  long read() {
    unsigned long v = 0;
    noInterrupts();
    for (uint8_t i = 0; i < 25; ++i) { digitalWrite(sck_, HIGH); if (i < 24) v = (v << 1) | digitalRead(dout_); digitalWrite(sck_, LOW); }
    interrupts();
    return (long)(v << 8) >> 8;
  }
 private:
  byte dout_ = 0, sck_ = 0;
};
