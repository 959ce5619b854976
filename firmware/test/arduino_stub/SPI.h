// Host stand-in for the Arduino SPI library (see Arduino.h here).
#ifndef HIPWALK_SPI_STUB_H
#define HIPWALK_SPI_STUB_H
#include <stdint.h>
enum { MSBFIRST = 1, SPI_MODE0 = 0 };
struct SPISettings {
  SPISettings(uint32_t clock, uint8_t order, uint8_t mode);
};
class SPIClass {
 public:
  void begin();
  void beginTransaction(SPISettings settings);
  uint8_t transfer(uint8_t data);
};
extern SPIClass SPI;
#endif
