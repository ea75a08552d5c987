// Compile-check stand-in: the public API of Adafruit_INA219 (>= 1.1) the sketch uses, no behaviour.
// For check_build.sh only; flash the real library (Arduino Library Manager: "Adafruit INA219").
#pragma once
#include <Arduino.h>
#include <Wire.h>
class Adafruit_INA219 {
 public:
  Adafruit_INA219(uint8_t addr = 0x40) : addr_(addr) {}
  bool begin(TwoWire *w = &Wire) { (void)w; return true; }
  void setCalibration_32V_2A() {}
  float getBusVoltage_V() { return readReg(0x02) * 0.0005f; }
  float getShuntVoltage_mV() { return (int16_t)readReg(0x01) * 0.01f; }
 private:
  uint16_t readReg(uint8_t r) {
    Wire.beginTransmission(addr_); Wire.write(r); Wire.endTransmission();
    Wire.requestFrom(addr_, (uint8_t)2);
    uint16_t v = Wire.read() << 8; return v | Wire.read();
  }
  uint8_t addr_;
};
