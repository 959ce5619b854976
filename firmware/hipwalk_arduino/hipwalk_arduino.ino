// hipwalk Arduino firmware: samples every leg's sensors at 1 kHz from a timer,
// streams them to the host, applies the valve set-points it receives and puts
// a leg's valve in its safe state when no valid command for it arrived for
// 50 ms or its enable flag is off. Protocol: docs/PROTOCOL.md (version 1);
// the frame codec and the failsafe logic are in hipwalk_protocol.h, shared
// with the host test program (firmware/test/host_test.cpp).
//
// Board: Arduino Nano (ATmega328P, 16 MHz, 8 analog inputs A0-A7) for two
// legs; an Uno (6 analog inputs) serves one leg (-DHIPWALK_LEGS=1).
// Valve output: MCP4922 dual 12-bit SPI DAC (channel A = leg 0, B = leg 1;
// CS on D10, LDAC tied low) driving a voltage-to-current stage for the
// valve's 4..20 mA input. The V/I stage must map DAC mid-scale (2048) to the
// valve's centre current: that is the safe state before the host has sent
// its configuration.
//
// SAFE STATE: spool centred (not both chambers vented). The valve is a
// closed-centre proportional 5/3 valve: in its centre position it blocks
// both chambers, so the air in them holds the leg where it is (a stiff air
// spring) and nothing drops or swings; venting both chambers would need an
// exhaust-centre valve, which this valve is not, and would let the leg fall
// freely under gravity. Before handling the rig, dump the supply with the
// manual valve: the chambers keep their pressure while the spool is centred.
//
// Timing: Timer1 (CTC) interrupts every period_us (1000 us by default, the
// host may reconfigure it); its ISR records micros() and starts the ADC,
// whose own ISR converts the channels one after the other (prescaler 64:
// 250 kHz ADC clock, 52 us per conversion, 8 channels in 0.42 ms). The main
// loop, never an ISR, encodes the frame (40 bytes = 0.4 ms at 1 Mbaud) into
// the UART's frame buffer, drains the receive ring (a command frame is 18
// bytes, one per leg per period) and runs the watchdog once per sample.
// UART0 is driven here, not through Arduino's Serial: its per-byte cost
// (~180 cycles a byte sent, measured under simavr, docs/PROTOCOL.md) made a
// two-leg build miss samples. Nothing blocks with interrupts off for longer
// than an ADC ISR, so no received byte is lost at 1 Mbaud (10 us per byte,
// 2-byte UART FIFO).
#include <Arduino.h>
#include <SPI.h>
#include <avr/wdt.h>

#include "hipwalk_protocol.h"

#ifndef HIPWALK_LEGS
#define HIPWALK_LEGS 2
#endif
// The build identity: firmware/Makefile hashes the sketch's sources and build
// flags and passes the hash in (-include of a generated hipwalk_build_id.h);
// a build without it (the host syntax check) says 0.
#ifndef HIPWALK_BUILD_ID
#define HIPWALK_BUILD_ID 0
#endif
static_assert(HIPWALK_LEGS >= 1 && HIPWALK_LEGS <= 2,
              "the ATmega328P has 8 analog inputs (2 legs) and the MCP4922 2 channels");

namespace {

const uint32_t BAUD = 1000000;  // exact at 16 MHz with U2X (UBRR = 1); see docs/PROTOCOL.md
const uint16_t UBRR_VALUE = static_cast<uint16_t>(F_CPU / (8 * BAUD) - 1);
static_assert(F_CPU % (8 * BAUD) == 0, "the baud rate must be exact with U2X");
const uint8_t N_LEGS = HIPWALK_LEGS;
const uint8_t N_CHANNELS = 4 * N_LEGS;
// ADC input of (leg, sensor): chamber 1, chamber 2, piston, knee.
const uint8_t ADC_INPUT[4][4] = {{0, 1, 2, 3}, {4, 5, 6, 7}, {8, 9, 10, 11}, {12, 13, 14, 15}};
const uint8_t DAC_CS_PIN = 10;
const uint16_t DAC_MID_SCALE = 2048;  // spool centred through the V/I stage (see above)

hipwalk::ValveSupervisor supervisor(N_LEGS, DAC_MID_SCALE);
hipwalk::FrameReader reader;

volatile uint16_t adc_counts[4 * hipwalk::MAX_LEGS];
volatile uint8_t adc_channel = 0;
volatile bool converting = false;
volatile bool sample_ready = false;
volatile bool overrun = false;
volatile uint32_t sample_us = 0;

uint32_t seq = 0;
uint16_t rx_errors = 0;
bool rx_overflow = false;
bool identity_due = true;  // sent at boot, then on every request (docs/PROTOCOL.md)

#if defined(__AVR_ATmega2560__)
const uint8_t BOARD = hipwalk::BOARD_ATMEGA2560;
#elif defined(__AVR_ATmega328P__)
const uint8_t BOARD = hipwalk::BOARD_ATMEGA328P;
#else
const uint8_t BOARD = hipwalk::BOARD_OTHER;
#endif

// UART0: a receive ring filled by the RX ISR, and one frame buffer emptied by
// the UDRE ISR (a sample's frame goes out before the next is encoded).
const uint8_t RX_RING_SIZE = 128;  // a power of two: 7 command frames
volatile uint8_t rx_ring[RX_RING_SIZE];
volatile uint8_t rx_head = 0;  // written by the RX ISR only
volatile uint8_t rx_tail = 0;  // written by loop() only
uint8_t tx_frame[hipwalk::MAX_WIRE_SIZE];
volatile uint8_t tx_length = 0;
volatile uint8_t tx_next = 0;

void uart_begin() {
  UCSR0A = _BV(U2X0);  // before UBRR0, as Arduino's Serial.begin() does (simavr takes U2X0 then)
  UBRR0H = static_cast<uint8_t>(UBRR_VALUE >> 8);
  UBRR0L = static_cast<uint8_t>(UBRR_VALUE);
  UCSR0C = static_cast<uint8_t>(_BV(UCSZ01) | _BV(UCSZ00));  // 8N1
  UCSR0B = static_cast<uint8_t>(_BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0));
}

void uart_send(const uint8_t *wire, uint8_t n) {
  while (tx_next < tx_length) {
    // The previous frame is still going out (at most its 0.4 ms on the wire).
  }
  memcpy(tx_frame, wire, n);
  noInterrupts();
  tx_length = n;
  tx_next = 0;
  UCSR0B |= _BV(UDRIE0);
  interrupts();
}

void start_conversion(uint8_t channel) {
  uint8_t input = ADC_INPUT[channel / 4][channel % 4];
  ADMUX = static_cast<uint8_t>(_BV(REFS0) | (input & 0x07));  // AVcc reference
  ADCSRA |= _BV(ADSC);
}

void set_period(uint16_t period_us) {
  // Timer1, CTC on OCR1A, prescaler 8: 0.5 us per count at 16 MHz.
  noInterrupts();
  TCCR1A = 0;
  TCCR1B = _BV(WGM12) | _BV(CS11);
  OCR1A = static_cast<uint16_t>(2u * period_us - 1u);
  TCNT1 = 0;
  TIMSK1 = _BV(OCIE1A);
  interrupts();
}

// The DAC's chip select as a port bit (set in setup()): digitalWrite() looks
// the pin up on every call, twice per DAC word.
volatile uint8_t *dac_cs_port = nullptr;
uint8_t dac_cs_mask = 0;

void write_dac(uint8_t channel, uint16_t counts) {
  // MCP4922 word: channel, unbuffered, gain 1x, active, 12 data bits.
  uint16_t word = static_cast<uint16_t>((channel ? 0x8000u : 0u) | 0x3000u | (counts & 0x0FFFu));
  *dac_cs_port &= static_cast<uint8_t>(~dac_cs_mask);  // only loop() writes this port
  SPI.transfer(static_cast<uint8_t>(word >> 8));
  SPI.transfer(static_cast<uint8_t>(word));
  *dac_cs_port |= dac_cs_mask;
}

void write_outputs() {
  for (uint8_t leg = 0; leg < N_LEGS && leg < 2; ++leg) {
    write_dac(leg, supervisor.output(leg));
  }
}

void handle_piece() {
  switch (reader.result()) {
    case hipwalk::DECODED_CONFIG: {
      uint16_t old_period = supervisor.period_us();
      if (supervisor.on_config(reader.frame().config)) {
        if (supervisor.period_us() != old_period) {
          set_period(supervisor.period_us());
        }
      } else {
        ++rx_errors;  // refused configuration (watchdog too long, wrong leg count, ...)
      }
      write_outputs();
      break;
    }
    case hipwalk::DECODED_COMMAND:
      if (supervisor.on_command(reader.frame().command, micros())) {
        write_outputs();  // at once, not at the next sample
      }
      break;
    case hipwalk::DECODED_IDENTIFY:
      identity_due = true;  // answered from loop(), between two sensor frames
      break;
    case hipwalk::DECODED_SENSOR:
    case hipwalk::DECODED_IDENTITY:
      ++rx_errors;  // the host never sends these
      break;
    default:
      ++rx_errors;
      break;
  }
  if (reader.take_overflow()) {
    rx_overflow = true;
  }
}

void send_sample() {
  hipwalk::SensorFrame frame;
  noInterrupts();
  for (uint8_t i = 0; i < N_CHANNELS; ++i) {
    frame.counts[i / 4][i % 4] = adc_counts[i];
  }
  frame.t_us = sample_us;
  bool missed = overrun;
  overrun = false;
  sample_ready = false;
  interrupts();
  // The watchdog, once per sample, on the clock now: a command handled while
  // this sample was being converted carries a later micros() than the sample's
  // t_us, and (t_us - command time) would wrap to ~2^32 and fail it at once
  // (found running this binary under simavr, tests/test_firmware_avr.py).
  supervisor.tick(micros());
  write_outputs();
  frame.seq = seq++;
  frame.n_legs = N_LEGS;
  frame.status = static_cast<uint8_t>((supervisor.configured() ? hipwalk::STATUS_CONFIGURED : 0) |
                                      (missed ? hipwalk::STATUS_OVERRUN : 0) |
                                      (rx_overflow ? hipwalk::STATUS_RX_OVERFLOW : 0));
  rx_overflow = false;
  frame.safe_mask = supervisor.safe_mask();
  frame.watchdog_mask = supervisor.watchdog_mask();
  frame.rx_errors = rx_errors;
  frame.cmd_seq = supervisor.cmd_seq();
  uint8_t wire[hipwalk::MAX_WIRE_SIZE];
  size_t n = hipwalk::encode_sensor(frame, wire);
  uart_send(wire, static_cast<uint8_t>(n));
}

void send_identity() {
  hipwalk::IdentityFrame frame;
  frame.version = hipwalk::PROTOCOL_VERSION;
  frame.board = BOARD;
  frame.n_legs = N_LEGS;
  frame.build_id = HIPWALK_BUILD_ID;
  uint8_t wire[hipwalk::MAX_WIRE_SIZE];
  size_t n = hipwalk::encode_identity(frame, wire);
  uart_send(wire, static_cast<uint8_t>(n));
  identity_due = false;
}

}  // namespace

#if defined(USART0_RX_vect)  // ATmega2560
#define HIPWALK_UART_RX_VECT USART0_RX_vect
#define HIPWALK_UART_UDRE_VECT USART0_UDRE_vect
#else  // ATmega328P
#define HIPWALK_UART_RX_VECT USART_RX_vect
#define HIPWALK_UART_UDRE_VECT USART_UDRE_vect
#endif

ISR(HIPWALK_UART_RX_VECT) {
  uint8_t byte = UDR0;
  uint8_t next = static_cast<uint8_t>((rx_head + 1) & (RX_RING_SIZE - 1));
  if (next != rx_tail) {  // else the ring is full: the byte is lost, its frame fails its CRC
    rx_ring[rx_head] = byte;
    rx_head = next;
  }
}

ISR(HIPWALK_UART_UDRE_VECT) {
  UDR0 = tx_frame[tx_next];
  if (++tx_next >= tx_length) {
    UCSR0B &= static_cast<uint8_t>(~_BV(UDRIE0));
  }
}

ISR(TIMER1_COMPA_vect) {
  if (converting || sample_ready) {
    overrun = true;  // the previous sample was not finished or not sent: skip this one
    return;
  }
  sample_us = micros();
  converting = true;
  adc_channel = 0;
  start_conversion(0);
}

ISR(ADC_vect) {
  adc_counts[adc_channel] = ADC;
  if (++adc_channel < N_CHANNELS) {
    start_conversion(adc_channel);
  } else {
    converting = false;
    sample_ready = true;
  }
}

void setup() {
  // Safe outputs first: the DAC keeps its last value across a reset of the
  // AVR, so a reset in mid-stride must centre the spool before anything else.
  pinMode(DAC_CS_PIN, OUTPUT);
  digitalWrite(DAC_CS_PIN, HIGH);
  dac_cs_port = portOutputRegister(digitalPinToPort(DAC_CS_PIN));
  dac_cs_mask = digitalPinToBitMask(DAC_CS_PIN);
  SPI.begin();
  SPI.beginTransaction(SPISettings(8000000, MSBFIRST, SPI_MODE0));
  write_outputs();
  // Hardware watchdog: the valve watchdog runs in loop(), so a hung loop must
  // not leave the valve commanded. After 30 ms without wdt_reset() the AVR
  // resets (Optiboot starts the sketch at once after a watchdog reset) and
  // setup() centres the spool.
  wdt_enable(WDTO_30MS);
  uart_begin();
  ADCSRA = static_cast<uint8_t>(_BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1));  // prescaler 64
  set_period(supervisor.period_us());
}

void loop() {
  wdt_reset();
  while (rx_tail != rx_head) {
    uint8_t byte = rx_ring[rx_tail];
    rx_tail = static_cast<uint8_t>((rx_tail + 1) & (RX_RING_SIZE - 1));
    if (reader.push(byte)) {
      handle_piece();
    }
  }
  if (sample_ready) {
    send_sample();
  }
  if (identity_due && tx_next >= tx_length) {
    send_identity();  // 16 bytes, only once the UART is idle: the next sample never waits long
  }
}
