// Host stand-in for the Arduino API and the ATmega328P registers the sketch
// uses: only for `make sketch-syntax` (type and syntax check with g++), never
// linked or run. The AVR build uses the real Arduino core.
#ifndef HIPWALK_ARDUINO_STUB_H
#define HIPWALK_ARDUINO_STUB_H
#include <stddef.h>
#include <stdint.h>

#define _BV(bit) (1u << (bit))
#define ISR(vector) extern "C" void vector(void)
extern volatile uint8_t ADMUX, ADCSRA, TCCR1A, TCCR1B, TIMSK1;
extern volatile uint16_t ADC, OCR1A, TCNT1;
extern volatile uint8_t UBRR0H, UBRR0L, UCSR0A, UCSR0B, UCSR0C, UDR0;
enum { U2X0 = 1, UCSZ01 = 2, UCSZ00 = 1, RXEN0 = 4, TXEN0 = 3, RXCIE0 = 7, UDRIE0 = 5 };
#ifndef F_CPU
#define F_CPU 16000000UL
#endif
enum { REFS0 = 6, ADSC = 6, ADEN = 7, ADIE = 3, ADPS2 = 2, ADPS1 = 1, WGM12 = 3, CS11 = 1,
       OCIE1A = 1 };
enum { LOW = 0, HIGH = 1, OUTPUT = 1 };
void noInterrupts();
void interrupts();
unsigned long micros();
void pinMode(uint8_t pin, uint8_t mode);
void digitalWrite(uint8_t pin, uint8_t value);
uint8_t digitalPinToPort(uint8_t pin);
uint8_t digitalPinToBitMask(uint8_t pin);
volatile uint8_t *portOutputRegister(uint8_t port);

#endif
