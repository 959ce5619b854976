// Host stand-in for avr-libc's watchdog API (see ../Arduino.h).
#ifndef HIPWALK_WDT_STUB_H
#define HIPWALK_WDT_STUB_H
#define WDTO_30MS 1
void wdt_enable(int timeout);
void wdt_reset();
#endif
