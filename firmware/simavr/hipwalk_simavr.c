// hipwalk_simavr: the compiled firmware (.elf) on a simulated AVR at 16 MHz,
// its UART0 bridged to a pseudo-terminal, its ADC fed and its valve DAC read
// by a controlling process over stdin/stdout (hipwalk_driver/core/simavr.py, which
// owns the plant). simavr's own parts do the work: uart_pty (UART <-> pty),
// the ADC's input IRQs (millivolts), the SPI output IRQ and the chip-select
// pin's IRQ (the MCP4922 words the firmware writes).
//
//   hipwalk_simavr MCU ELF CS_PORT CS_PIN      e.g. atmega328p build/uno/hipwalk_arduino.elf B 2
//
// It runs only when told, for a given number of cycles (lockstep with the
// controller's clock; RUN with 0 cycles only reports, e.g. whether the host's
// bytes have arrived on the pty). Protocol on stdin/stdout, little-endian:
//   first line out:  "PTY <slave device>\n"
//   request in:      struct request (RUN: set the ADC inputs, run `cycles`; QUIT)
//   reply out:       struct reply, then n_events x struct dac_event
//
// Timing figures, all on simavr's cycle counter:
//   * loop iterations: the firmware's loop() executes `wdr` (wdt_reset()) once
//     per pass; the shortest pass is the idle poll, everything above it in a
//     pass (ISRs, framing, command handling, SPI) is work:
//     busy = sum(pass lengths) - passes * shortest pass;
//   * cycles executed with interrupts disabled (ISRs and critical sections);
//   * UART0 bytes sent and frame delimiters (0x00) sent.
// simavr 1.6 models every SPI byte as 100 us ("should be speed dependent",
// avr_spi.c); the firmware clocks its SPI at 8 MHz, 1 us a byte: the harness
// moves simavr's pending SPI completion to 16 cycles after the byte was
// written, so the DAC writes cost what they cost on the chip.
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "avr_adc.h"
#include "avr_ioport.h"
#include "avr_spi.h"
#include "avr_uart.h"
#include "parts/uart_pty.h"
#include "sim_avr.h"
#include "sim_cycle_timers.h"
#include "sim_elf.h"

#define F_CPU 16000000u
#define MILLIVOLT_REF 5000u
#define MAX_EVENTS 256
#define SPI_BYTE_CYCLES 16
#define WDR_OPCODE 0x95A8u
#define PROFILE_WORDS 65536u

enum { CMD_RUN = 1, CMD_QUIT = 2 };

struct __attribute__((packed)) request {
  uint32_t command;
  uint32_t cycles;
  uint16_t adc_counts[16];  // 10-bit counts the ADC is to read on channel i
};

struct __attribute__((packed)) reply {
  uint64_t cycle;            // simavr's cycle counter after the run
  uint32_t state;            // cpu state (cpu_Running, cpu_Crashed, ...)
  uint32_t n_events;         // dac_event records following this reply
  uint64_t passes;           // loop() passes (wdr executed) since start
  uint64_t pass_cycles;      // their summed length
  uint32_t pass_min;         // the shortest pass (the idle poll)
  uint32_t pass_max;
  uint64_t irq_off_cycles;   // cycles executed with the I flag clear
  uint64_t tx_bytes;         // UART0 bytes sent by the firmware
  uint64_t tx_frames;        // of which 0x00 (frame delimiters)
  uint64_t rx_bytes;         // UART0 bytes delivered to the firmware
  uint16_t ubrr;             // UBRR0 as the firmware set it
  uint8_t u2x;               // UCSR0A.U2X0
  uint8_t spi_fixes;         // SPI completions moved (saturates at 255)
  uint64_t tx_gap_cycles;    // summed time between consecutive bytes of one frame (cycles)
  uint64_t tx_gaps;          // how many such gaps (bytes sent less than 0.1 ms apart, not after a 0x00)
  uint32_t rx_pending;       // bytes the host wrote to the pty that the AVR has not received yet
};

struct __attribute__((packed)) dac_event {
  uint64_t cycle;     // when the chip-select went high after a 16-bit word
  uint16_t word;      // the MCP4922 word (bit 15 channel, bits 0-11 counts)
};

static avr_t *avr;
static uart_pty_t uart;
static avr_io_t *spi_io;
static FILE *out;

static struct dac_event events[MAX_EVENTS];
static uint32_t n_events;
static int cs_low;
static uint8_t spi_bytes[2];
static int n_spi_bytes;
static uint64_t tx_bytes, tx_frames, rx_bytes;
static unsigned spi_fixes;

static void on_spi_byte(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  if (cs_low && n_spi_bytes < 2) {
    spi_bytes[n_spi_bytes] = (uint8_t)value;
  }
  ++n_spi_bytes;
}

static void on_cs(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  if (!value && !cs_low) {
    cs_low = 1;
    n_spi_bytes = 0;
  } else if (value && cs_low) {
    cs_low = 0;
    if (n_spi_bytes == 2 && n_events < MAX_EVENTS) {
      events[n_events].cycle = avr->cycle;
      events[n_events].word = (uint16_t)((spi_bytes[0] << 8) | spi_bytes[1]);
      ++n_events;
    }
  }
}

static uint64_t last_tx_cycle, tx_gap_cycles, tx_gaps;
static int last_tx_delimiter = 1;

static void on_tx(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)param;
  if (!last_tx_delimiter && avr->cycle - last_tx_cycle < F_CPU / 10000) {
    tx_gap_cycles += avr->cycle - last_tx_cycle;
    ++tx_gaps;
  }
  last_tx_cycle = avr->cycle;
  last_tx_delimiter = (value & 0xFF) == 0;
  ++tx_bytes;
  if ((value & 0xFF) == 0) {
    ++tx_frames;
  }
}

static void on_rx(struct avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq; (void)value; (void)param;
  ++rx_bytes;
}

// simavr's SPI completes a byte 100 us after SPDR was written; the chip at
// SPI clock 8 MHz takes 16 cycles. Re-register a pending completion that is
// further away than that.
static void fix_spi_timing(void) {
  for (avr_cycle_timer_slot_p slot = avr->cycle_timers.timer; slot; slot = slot->next) {
    if (slot->param == spi_io && slot->when > avr->cycle + SPI_BYTE_CYCLES + 4) {
      avr_cycle_timer_t timer = slot->timer;
      avr_cycle_timer_cancel(avr, timer, spi_io);
      avr_cycle_timer_register(avr, SPI_BYTE_CYCLES, timer, spi_io);
      if (spi_fixes < 255) {
        ++spi_fixes;
      }
      return;
    }
  }
}

static uint32_t millivolts(uint16_t counts) {
  // simavr converts reg = mV * 1023 / vref (integer): the smallest mV giving `counts`.
  if (counts > 1023) {
    counts = 1023;
  }
  return ((uint32_t)counts * MILLIVOLT_REF + 1022u) / 1023u;
}

int main(int argc, char **argv) {
  if (argc != 5) {
    fprintf(stderr, "usage: %s MCU ELF CS_PORT CS_PIN\n", argv[0]);
    return 2;
  }
  // stdout carries the protocol; simavr's and uart_pty's messages go to stderr.
  int proto_fd = dup(1);
  dup2(2, 1);
  out = fdopen(proto_fd, "wb");
  if (!out) {
    perror("fdopen");
    return 1;
  }

  elf_firmware_t firmware;
  memset(&firmware, 0, sizeof(firmware));
  if (elf_read_firmware(argv[2], &firmware) != 0) {
    fprintf(stderr, "hipwalk_simavr: cannot read %s\n", argv[2]);
    return 1;
  }
  avr = avr_make_mcu_by_name(argv[1]);
  if (!avr) {
    fprintf(stderr, "hipwalk_simavr: unknown MCU %s\n", argv[1]);
    return 1;
  }
  avr_init(avr);
  firmware.frequency = F_CPU;
  avr_load_firmware(avr, &firmware);
  avr->frequency = F_CPU;
  avr->vcc = avr->avcc = avr->aref = MILLIVOLT_REF;
  avr->log = LOG_WARNING;

  for (avr_io_t *io = avr->io_port; io; io = io->next) {
    if (io->kind && strcmp(io->kind, "spi") == 0) {
      spi_io = io;
    }
  }
  if (!spi_io) {
    fprintf(stderr, "hipwalk_simavr: %s has no SPI\n", argv[1]);
    return 1;
  }
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_SPI_GETIRQ(0), SPI_IRQ_OUTPUT),
                          on_spi_byte, NULL);
  avr_irq_t *cs = avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ(argv[3][0]), atoi(argv[4]));
  if (!cs) {
    fprintf(stderr, "hipwalk_simavr: no pin %s%s\n", argv[3], argv[4]);
    return 1;
  }
  avr_irq_register_notify(cs, on_cs, NULL);

  uart_pty_init(avr, &uart);
  uart_pty_connect(&uart, '0');
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          on_tx, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                          on_rx, NULL);
  avr_irq_t *adc = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0);

  fprintf(out, "PTY %s\n", uart.port[0].slavename);
  fflush(out);

  // HIPWALK_SIMAVR_PROFILE=file: cycles per program address, written at exit (for looking, not for tests).
  static uint64_t *profile;
  if (getenv("HIPWALK_SIMAVR_PROFILE")) {
    profile = calloc(PROFILE_WORDS, sizeof(*profile));
  }
  uint64_t passes = 0, pass_cycles = 0, last_wdr = 0;
  uint32_t pass_min = UINT32_MAX, pass_max = 0;
  uint64_t irq_off = 0;
  int seen_wdr = 0, last_wdr_in_loop = 0;
  struct request request;
  for (;;) {
    if (fread(&request, sizeof(request), 1, stdin) != 1 || request.command == CMD_QUIT) {
      break;
    }
    for (int i = 0; i < 16; ++i) {
      avr_raise_irq(adc + i, millivolts(request.adc_counts[i]));
    }
    n_events = 0;
    avr_cycle_count_t end = avr->cycle + request.cycles;
    int state = avr->state;
    while (avr->cycle < end) {
      avr_flashaddr_t pc = avr->pc;
      if (pc + 1 < avr->flashend && (avr->flash[pc] | (avr->flash[pc + 1] << 8)) == WDR_OPCODE) {
        if (seen_wdr >= 1 && last_wdr_in_loop) {
          uint64_t length = avr->cycle - last_wdr;
          ++passes;
          pass_cycles += length;
          if (length < pass_min) pass_min = (uint32_t)length;
          if (length > pass_max) pass_max = (uint32_t)length;
        }
        last_wdr_in_loop = seen_wdr >= 1;  // the first wdr is wdt_enable()'s in setup()
        seen_wdr = 1;
        last_wdr = avr->cycle;
      }
      int interrupts_off = !avr->sreg[S_I];
      avr_cycle_count_t before = avr->cycle;
      state = avr_run(avr);
      if (interrupts_off) {
        irq_off += avr->cycle - before;
      }
      if (profile && pc / 2 < PROFILE_WORDS) {
        profile[pc / 2] += avr->cycle - before;
      }
      fix_spi_timing();
      if (state == cpu_Done || state == cpu_Crashed) {
        break;
      }
    }
    struct reply r;
    memset(&r, 0, sizeof(r));
    r.cycle = avr->cycle;
    r.state = (uint32_t)state;
    r.n_events = n_events;
    r.passes = passes;
    r.pass_cycles = pass_cycles;
    r.pass_min = passes ? pass_min : 0;
    r.pass_max = pass_max;
    r.irq_off_cycles = irq_off;
    r.tx_bytes = tx_bytes;
    r.tx_frames = tx_frames;
    r.rx_bytes = rx_bytes;
    r.ubrr = (uint16_t)(avr->data[0xC4] | ((avr->data[0xC5] & 0x0F) << 8));
    r.u2x = (uint8_t)((avr->data[0xC0] >> 1) & 1);
    r.spi_fixes = (uint8_t)spi_fixes;
    r.tx_gap_cycles = tx_gap_cycles;
    r.tx_gaps = tx_gaps;
    // uart_pty's FIFO of host bytes (its accessors are defined in uart_pty.c only).
    const uint32_t fifo_size = sizeof(uart.pty.out.buffer);
    r.rx_pending = (uint32_t)((uart.pty.out.write + fifo_size - uart.pty.out.read) & (fifo_size - 1));
    fwrite(&r, sizeof(r), 1, out);
    fwrite(events, sizeof(events[0]), n_events, out);
    fflush(out);
    if (state == cpu_Done || state == cpu_Crashed) {
      break;
    }
  }
  if (profile) {
    FILE *f = fopen(getenv("HIPWALK_SIMAVR_PROFILE"), "w");
    for (unsigned i = 0; f && i < PROFILE_WORDS; ++i) {
      if (profile[i]) fprintf(f, "%x %llu\n", i * 2, (unsigned long long)profile[i]);
    }
    if (f) fclose(f);
  }
  uart_pty_stop(&uart);
  return 0;
}
