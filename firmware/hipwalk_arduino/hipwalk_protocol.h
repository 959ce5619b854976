// hipwalk serial protocol, version 1 (docs/PROTOCOL.md): frame codec and the
// valve supervisor (per-leg command watchdog), shared by the Arduino sketch
// (hipwalk_arduino.ino) and the host test program (firmware/test/host_test.cpp).
//
// The same protocol is implemented in Python by src/hipwalk_driver/hipwalk_driver/core/codec.py
// (codec) and core/supervisor.py (supervisor); firmware/test/vectors.txt holds test
// vectors both must reproduce byte for byte.
//
// Plain C++11 for avr-gcc and g++: no heap, no exceptions, no standard
// library beyond <stdint.h>/<stddef.h>/<string.h>.
//
// Wire format: COBS(payload + CRC) followed by one 0x00 delimiter. Payload
// fields are little-endian; the CRC (CRC-16/CCITT-FALSE of the payload) is
// appended most significant byte first, so the CRC of a whole valid frame is 0.
#ifndef HIPWALK_PROTOCOL_H
#define HIPWALK_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

namespace hipwalk {

const uint8_t PROTOCOL_VERSION = 1;
const uint8_t SENSOR_TYPE = 0x53;   // 'S'  Arduino -> host, one per sample
const uint8_t COMMAND_TYPE = 0x56;  // 'V'  host -> Arduino, valve set-points
const uint8_t CONFIG_TYPE = 0x43;   // 'C'  host -> Arduino, failsafe configuration
// The two frames whose layout is the same in every protocol version, decoded
// whatever their version byte says, so that a host and a firmware of different
// versions can still tell each other which version they speak.
const uint8_t IDENTITY_TYPE = 0x49;  // 'I'  Arduino -> host, at boot and on request
const uint8_t IDENTIFY_TYPE = 0x51;  // 'Q'  host -> Arduino, asks for the identity frame
// IdentityFrame::board
const uint8_t BOARD_OTHER = 0;       // not an AVR build (host test program, emulator)
const uint8_t BOARD_ATMEGA328P = 1;  // Uno, Nano
const uint8_t BOARD_ATMEGA2560 = 2;  // Mega 2560
const uint8_t MAX_LEGS = 4;
const uint16_t WATCHDOG_CEILING_MS = 50;  // a longer watchdog is refused
const uint16_t PERIOD_MIN_US = 250;       // accepted sample periods
const uint16_t PERIOD_MAX_US = 20000;

// SensorFrame::status flags
const uint8_t STATUS_CONFIGURED = 0x01;   // a valid ConfigFrame was accepted since reset
const uint8_t STATUS_OVERRUN = 0x02;      // a sample period was missed since the previous frame
const uint8_t STATUS_RX_OVERFLOW = 0x04;  // an over-long incoming frame was discarded since the previous frame

const size_t SENSOR_HEAD_SIZE = 20;
const size_t COMMAND_HEAD_SIZE = 10;
const size_t CONFIG_HEAD_SIZE = 11;
const size_t IDENTITY_SIZE = 12;  // version, type, board, n_legs, build_id (u64)
const size_t IDENTIFY_SIZE = 2;   // version, type
const size_t CRC_SIZE = 2;
const size_t MAX_FRAME_SIZE = SENSOR_HEAD_SIZE + 8 * MAX_LEGS + CRC_SIZE;  // payload + CRC
const size_t MAX_ENCODED_SIZE = MAX_FRAME_SIZE + MAX_FRAME_SIZE / 254 + 1;  // COBS, no delimiter
const size_t MAX_WIRE_SIZE = MAX_ENCODED_SIZE + 1;                          // with delimiter

// ---------------------------------------------------------------------------
// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, xorout 0.
// Check value: crc16("123456789") == 0x29B1. A byte at a time from a 256-entry
// table, which on the AVR stays in flash (PROGMEM, 512 bytes; RAM is 2 KB):
// the bitwise form took 23 % of a 2-leg Mega's cycles at 1 kHz, measured on the
// compiled firmware under simavr (docs/PROTOCOL.md, tests/test_firmware_avr.py).
#if defined(__AVR__)
#include <avr/pgmspace.h>
#define HIPWALK_CRC_TABLE_STORAGE PROGMEM
#define HIPWALK_CRC_TABLE_READ(index) pgm_read_word(&CRC16_TABLE[index])
#else
#define HIPWALK_CRC_TABLE_STORAGE
#define HIPWALK_CRC_TABLE_READ(index) CRC16_TABLE[index]
#endif
const uint16_t CRC16_TABLE[256] HIPWALK_CRC_TABLE_STORAGE = {
    0x0000, 0x1021, 0x2042, 0x3063, 0x4084, 0x50A5, 0x60C6, 0x70E7,
    0x8108, 0x9129, 0xA14A, 0xB16B, 0xC18C, 0xD1AD, 0xE1CE, 0xF1EF,
    0x1231, 0x0210, 0x3273, 0x2252, 0x52B5, 0x4294, 0x72F7, 0x62D6,
    0x9339, 0x8318, 0xB37B, 0xA35A, 0xD3BD, 0xC39C, 0xF3FF, 0xE3DE,
    0x2462, 0x3443, 0x0420, 0x1401, 0x64E6, 0x74C7, 0x44A4, 0x5485,
    0xA56A, 0xB54B, 0x8528, 0x9509, 0xE5EE, 0xF5CF, 0xC5AC, 0xD58D,
    0x3653, 0x2672, 0x1611, 0x0630, 0x76D7, 0x66F6, 0x5695, 0x46B4,
    0xB75B, 0xA77A, 0x9719, 0x8738, 0xF7DF, 0xE7FE, 0xD79D, 0xC7BC,
    0x48C4, 0x58E5, 0x6886, 0x78A7, 0x0840, 0x1861, 0x2802, 0x3823,
    0xC9CC, 0xD9ED, 0xE98E, 0xF9AF, 0x8948, 0x9969, 0xA90A, 0xB92B,
    0x5AF5, 0x4AD4, 0x7AB7, 0x6A96, 0x1A71, 0x0A50, 0x3A33, 0x2A12,
    0xDBFD, 0xCBDC, 0xFBBF, 0xEB9E, 0x9B79, 0x8B58, 0xBB3B, 0xAB1A,
    0x6CA6, 0x7C87, 0x4CE4, 0x5CC5, 0x2C22, 0x3C03, 0x0C60, 0x1C41,
    0xEDAE, 0xFD8F, 0xCDEC, 0xDDCD, 0xAD2A, 0xBD0B, 0x8D68, 0x9D49,
    0x7E97, 0x6EB6, 0x5ED5, 0x4EF4, 0x3E13, 0x2E32, 0x1E51, 0x0E70,
    0xFF9F, 0xEFBE, 0xDFDD, 0xCFFC, 0xBF1B, 0xAF3A, 0x9F59, 0x8F78,
    0x9188, 0x81A9, 0xB1CA, 0xA1EB, 0xD10C, 0xC12D, 0xF14E, 0xE16F,
    0x1080, 0x00A1, 0x30C2, 0x20E3, 0x5004, 0x4025, 0x7046, 0x6067,
    0x83B9, 0x9398, 0xA3FB, 0xB3DA, 0xC33D, 0xD31C, 0xE37F, 0xF35E,
    0x02B1, 0x1290, 0x22F3, 0x32D2, 0x4235, 0x5214, 0x6277, 0x7256,
    0xB5EA, 0xA5CB, 0x95A8, 0x8589, 0xF56E, 0xE54F, 0xD52C, 0xC50D,
    0x34E2, 0x24C3, 0x14A0, 0x0481, 0x7466, 0x6447, 0x5424, 0x4405,
    0xA7DB, 0xB7FA, 0x8799, 0x97B8, 0xE75F, 0xF77E, 0xC71D, 0xD73C,
    0x26D3, 0x36F2, 0x0691, 0x16B0, 0x6657, 0x7676, 0x4615, 0x5634,
    0xD94C, 0xC96D, 0xF90E, 0xE92F, 0x99C8, 0x89E9, 0xB98A, 0xA9AB,
    0x5844, 0x4865, 0x7806, 0x6827, 0x18C0, 0x08E1, 0x3882, 0x28A3,
    0xCB7D, 0xDB5C, 0xEB3F, 0xFB1E, 0x8BF9, 0x9BD8, 0xABBB, 0xBB9A,
    0x4A75, 0x5A54, 0x6A37, 0x7A16, 0x0AF1, 0x1AD0, 0x2AB3, 0x3A92,
    0xFD2E, 0xED0F, 0xDD6C, 0xCD4D, 0xBDAA, 0xAD8B, 0x9DE8, 0x8DC9,
    0x7C26, 0x6C07, 0x5C64, 0x4C45, 0x3CA2, 0x2C83, 0x1CE0, 0x0CC1,
    0xEF1F, 0xFF3E, 0xCF5D, 0xDF7C, 0xAF9B, 0xBFBA, 0x8FD9, 0x9FF8,
    0x6E17, 0x7E36, 0x4E55, 0x5E74, 0x2E93, 0x3EB2, 0x0ED1, 0x1EF0};

inline uint16_t crc16_ccitt_false(const uint8_t *data, size_t length) {
  uint16_t crc = 0xFFFF;
  for (size_t i = 0; i < length; ++i) {
    uint8_t index = static_cast<uint8_t>((crc >> 8) ^ data[i]);
    crc = static_cast<uint16_t>((crc << 8) ^ HIPWALK_CRC_TABLE_READ(index));
  }
  return crc;
}

// ---------------------------------------------------------------------------
// COBS (Cheshire & Baker 1999), canonical: a 254-byte block that ends the
// input is not followed by an empty block. Returns the encoded length (no
// delimiter written). `out` needs length + length / 254 + 1 bytes.
inline size_t cobs_encode(const uint8_t *in, size_t length, uint8_t *out) {
  size_t code_index = 0;
  size_t write = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < length; ++i) {
    if (in[i] != 0) {
      out[write++] = in[i];
      ++code;
    }
    if (in[i] == 0 || code == 0xFF) {
      out[code_index] = code;
      code = 1;
      code_index = write;
      if (in[i] == 0 || i + 1 < length) {
        ++write;
      }
    }
  }
  if (code_index < write) {
    out[code_index] = code;
  }
  return write;
}

// Decodes `length` COBS bytes (no delimiter). Returns the decoded length, or
// 0 if the input is malformed (empty, a zero byte, a block running past the end).
inline size_t cobs_decode(const uint8_t *in, size_t length, uint8_t *out) {
  size_t read = 0;
  size_t write = 0;
  if (length == 0) {
    return 0;
  }
  while (read < length) {
    uint8_t code = in[read];
    if (code == 0 || read + code > length) {
      return 0;
    }
    ++read;
    for (uint8_t i = 1; i < code; ++i) {
      out[write++] = in[read++];
    }
    if (code != 0xFF && read < length) {
      out[write++] = 0;
    }
  }
  return write;
}

// ---------------------------------------------------------------------------
// Little-endian field access.
inline void put_u16(uint8_t *p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
inline void put_u32(uint8_t *p, uint32_t v) {
  // Constant shifts: on the AVR a shift by 8 * i is a loop of 1-bit shifts.
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
  p[2] = static_cast<uint8_t>(v >> 16);
  p[3] = static_cast<uint8_t>(v >> 24);
}
inline uint16_t get_u16(const uint8_t *p) {
  return static_cast<uint16_t>(p[0] | (static_cast<uint16_t>(p[1]) << 8));
}
inline uint32_t get_u32(const uint8_t *p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
         (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}

// ---------------------------------------------------------------------------
// Frames (field meanings: docs/PROTOCOL.md and codec.py).
struct SensorFrame {
  uint32_t seq;
  uint32_t t_us;
  uint8_t n_legs;
  uint8_t status;
  uint8_t safe_mask;
  uint8_t watchdog_mask;
  uint16_t rx_errors;
  uint32_t cmd_seq;
  uint16_t counts[MAX_LEGS][4];  // per leg: chamber 1, chamber 2, piston, knee
};

struct CommandFrame {
  uint32_t seq;
  uint8_t heartbeat;
  uint8_t enable_mask;
  uint8_t fresh_mask;
  uint8_t n_legs;
  uint16_t setpoint[MAX_LEGS];
};

struct ConfigFrame {
  uint32_t seq;
  uint16_t watchdog_ms;
  uint16_t period_us;
  uint8_t n_legs;
  uint16_t safe[MAX_LEGS];
  uint16_t min[MAX_LEGS];
  uint16_t max[MAX_LEGS];
};

struct IdentityFrame {
  uint8_t version;    // the sender's protocol version
  uint8_t board;      // BOARD_*
  uint8_t n_legs;     // legs the firmware was built for
  uint64_t build_id;  // hash of the sketch's sources and build flags (firmware/Makefile)
};

struct IdentifyFrame {
  uint8_t version;  // the sender's protocol version
};

// Appends the CRC, COBS-encodes `payload` into `out` and adds the delimiter.
// Returns the wire length. `out` needs MAX_WIRE_SIZE bytes.
inline size_t finish_frame(uint8_t *payload, size_t length, uint8_t *out) {
  uint16_t crc = crc16_ccitt_false(payload, length);
  payload[length] = static_cast<uint8_t>(crc >> 8);
  payload[length + 1] = static_cast<uint8_t>(crc);
  size_t n = cobs_encode(payload, length + CRC_SIZE, out);
  out[n] = 0;
  return n + 1;
}

inline size_t encode_sensor(const SensorFrame &f, uint8_t *out) {
  uint8_t p[MAX_FRAME_SIZE];
  uint8_t legs = f.n_legs > MAX_LEGS ? MAX_LEGS : f.n_legs;
  p[0] = PROTOCOL_VERSION;
  p[1] = SENSOR_TYPE;
  put_u32(p + 2, f.seq);
  put_u32(p + 6, f.t_us);
  p[10] = legs;
  p[11] = f.status;
  p[12] = f.safe_mask;
  p[13] = f.watchdog_mask;
  put_u16(p + 14, f.rx_errors);
  put_u32(p + 16, f.cmd_seq);
  for (uint8_t leg = 0; leg < legs; ++leg) {
    for (uint8_t k = 0; k < 4; ++k) {
      put_u16(p + SENSOR_HEAD_SIZE + 8 * leg + 2 * k, f.counts[leg][k]);
    }
  }
  return finish_frame(p, SENSOR_HEAD_SIZE + 8 * legs, out);
}

inline size_t encode_command(const CommandFrame &f, uint8_t *out) {
  uint8_t p[MAX_FRAME_SIZE];
  uint8_t legs = f.n_legs > MAX_LEGS ? MAX_LEGS : f.n_legs;
  p[0] = PROTOCOL_VERSION;
  p[1] = COMMAND_TYPE;
  put_u32(p + 2, f.seq);
  p[6] = f.heartbeat;
  p[7] = f.enable_mask;
  p[8] = f.fresh_mask;
  p[9] = legs;
  for (uint8_t leg = 0; leg < legs; ++leg) {
    put_u16(p + COMMAND_HEAD_SIZE + 2 * leg, f.setpoint[leg]);
  }
  return finish_frame(p, COMMAND_HEAD_SIZE + 2 * legs, out);
}

inline size_t encode_config(const ConfigFrame &f, uint8_t *out) {
  uint8_t p[MAX_FRAME_SIZE];
  uint8_t legs = f.n_legs > MAX_LEGS ? MAX_LEGS : f.n_legs;
  p[0] = PROTOCOL_VERSION;
  p[1] = CONFIG_TYPE;
  put_u32(p + 2, f.seq);
  put_u16(p + 6, f.watchdog_ms);
  put_u16(p + 8, f.period_us);
  p[10] = legs;
  for (uint8_t leg = 0; leg < legs; ++leg) {
    put_u16(p + CONFIG_HEAD_SIZE + 6 * leg, f.safe[leg]);
    put_u16(p + CONFIG_HEAD_SIZE + 6 * leg + 2, f.min[leg]);
    put_u16(p + CONFIG_HEAD_SIZE + 6 * leg + 4, f.max[leg]);
  }
  return finish_frame(p, CONFIG_HEAD_SIZE + 6 * legs, out);
}

inline size_t encode_identity(const IdentityFrame &f, uint8_t *out) {
  uint8_t p[MAX_FRAME_SIZE];
  p[0] = f.version;
  p[1] = IDENTITY_TYPE;
  p[2] = f.board;
  p[3] = f.n_legs;
  put_u32(p + 4, static_cast<uint32_t>(f.build_id));
  put_u32(p + 8, static_cast<uint32_t>(f.build_id >> 32));
  return finish_frame(p, IDENTITY_SIZE, out);
}

inline size_t encode_identify(const IdentifyFrame &f, uint8_t *out) {
  uint8_t p[MAX_FRAME_SIZE];
  p[0] = f.version;
  p[1] = IDENTIFY_TYPE;
  return finish_frame(p, IDENTIFY_SIZE, out);
}

// Decode result: which frame (if any) a delimited piece held.
enum DecodeResult {
  DECODED_SENSOR,
  DECODED_COMMAND,
  DECODED_CONFIG,
  DECODED_IDENTITY,
  DECODED_IDENTIFY,
  ERROR_COBS,
  ERROR_CRC,
  ERROR_LENGTH,
  ERROR_VERSION,
  ERROR_TYPE
};

struct AnyFrame {
  SensorFrame sensor;
  CommandFrame command;
  ConfigFrame config;
  IdentityFrame identity;
  IdentifyFrame identify;
};

// Decodes the bytes between two delimiters. A frame is returned only if its
// CRC is right.
inline DecodeResult decode_frame(const uint8_t *encoded, size_t length, AnyFrame &f) {
  uint8_t p[MAX_ENCODED_SIZE];
  if (length == 0 || length > MAX_ENCODED_SIZE) {
    return length == 0 ? ERROR_COBS : ERROR_LENGTH;
  }
  size_t n = cobs_decode(encoded, length, p);
  if (n == 0) {
    return ERROR_COBS;
  }
  if (n < 2 + CRC_SIZE) {
    return ERROR_LENGTH;
  }
  size_t body = n - CRC_SIZE;
  uint16_t crc = static_cast<uint16_t>((static_cast<uint16_t>(p[body]) << 8) | p[body + 1]);
  if (crc16_ccitt_false(p, body) != crc) {
    return ERROR_CRC;
  }
  if (p[1] == IDENTITY_TYPE) {  // any version: the layout never changes
    if (body != IDENTITY_SIZE) return ERROR_LENGTH;
    IdentityFrame &i = f.identity;
    i.version = p[0];
    i.board = p[2];
    i.n_legs = p[3];
    i.build_id = static_cast<uint64_t>(get_u32(p + 4)) | (static_cast<uint64_t>(get_u32(p + 8)) << 32);
    return DECODED_IDENTITY;
  }
  if (p[1] == IDENTIFY_TYPE) {  // any version: the layout never changes
    if (body != IDENTIFY_SIZE) return ERROR_LENGTH;
    f.identify.version = p[0];
    return DECODED_IDENTIFY;
  }
  if (p[0] != PROTOCOL_VERSION) {
    return ERROR_VERSION;
  }
  if (p[1] == SENSOR_TYPE) {
    if (body < SENSOR_HEAD_SIZE) return ERROR_LENGTH;
    uint8_t legs = p[10];
    if (legs < 1 || legs > MAX_LEGS || body != SENSOR_HEAD_SIZE + 8u * legs) return ERROR_LENGTH;
    SensorFrame &s = f.sensor;
    s.seq = get_u32(p + 2);
    s.t_us = get_u32(p + 6);
    s.n_legs = legs;
    s.status = p[11];
    s.safe_mask = p[12];
    s.watchdog_mask = p[13];
    s.rx_errors = get_u16(p + 14);
    s.cmd_seq = get_u32(p + 16);
    for (uint8_t leg = 0; leg < legs; ++leg) {
      for (uint8_t k = 0; k < 4; ++k) {
        s.counts[leg][k] = get_u16(p + SENSOR_HEAD_SIZE + 8 * leg + 2 * k);
      }
    }
    return DECODED_SENSOR;
  }
  if (p[1] == COMMAND_TYPE) {
    if (body < COMMAND_HEAD_SIZE) return ERROR_LENGTH;
    uint8_t legs = p[9];
    if (legs < 1 || legs > MAX_LEGS || body != COMMAND_HEAD_SIZE + 2u * legs) return ERROR_LENGTH;
    CommandFrame &c = f.command;
    c.seq = get_u32(p + 2);
    c.heartbeat = p[6];
    c.enable_mask = p[7];
    c.fresh_mask = p[8];
    c.n_legs = legs;
    for (uint8_t leg = 0; leg < legs; ++leg) {
      c.setpoint[leg] = get_u16(p + COMMAND_HEAD_SIZE + 2 * leg);
    }
    return DECODED_COMMAND;
  }
  if (p[1] == CONFIG_TYPE) {
    if (body < CONFIG_HEAD_SIZE) return ERROR_LENGTH;
    uint8_t legs = p[10];
    if (legs < 1 || legs > MAX_LEGS || body != CONFIG_HEAD_SIZE + 6u * legs) return ERROR_LENGTH;
    ConfigFrame &g = f.config;
    g.seq = get_u32(p + 2);
    g.watchdog_ms = get_u16(p + 6);
    g.period_us = get_u16(p + 8);
    g.n_legs = legs;
    for (uint8_t leg = 0; leg < legs; ++leg) {
      g.safe[leg] = get_u16(p + CONFIG_HEAD_SIZE + 6 * leg);
      g.min[leg] = get_u16(p + CONFIG_HEAD_SIZE + 6 * leg + 2);
      g.max[leg] = get_u16(p + CONFIG_HEAD_SIZE + 6 * leg + 4);
    }
    return DECODED_CONFIG;
  }
  return ERROR_TYPE;
}

// ---------------------------------------------------------------------------
// Incremental receiver: push bytes one by one; at each delimiter the piece is
// decoded. Back in sync at the next 0x00 after any garbage. A piece longer
// than any valid frame is discarded up to the next delimiter (overflow).
class FrameReader {
 public:
  FrameReader() : length_(0), overflow_(false) {}

  // Returns true when `byte` completed a piece; then result() tells what it held.
  bool push(uint8_t byte) {
    if (byte != 0) {
      if (length_ < MAX_ENCODED_SIZE) {
        buffer_[length_++] = byte;
      } else {
        overflow_ = true;
      }
      return false;
    }
    if (overflow_) {
      overflow_ = false;
      length_ = 0;
      result_ = ERROR_LENGTH;
      overflowed_ = true;
      return true;
    }
    if (length_ == 0) {
      return false;  // empty piece: two delimiters in a row
    }
    result_ = decode_frame(buffer_, length_, frame_);
    length_ = 0;
    return true;
  }

  DecodeResult result() const { return result_; }
  const AnyFrame &frame() const { return frame_; }
  // True once after an over-long piece was discarded (reported in the status flags).
  bool take_overflow() {
    bool was = overflowed_;
    overflowed_ = false;
    return was;
  }

 private:
  uint8_t buffer_[MAX_ENCODED_SIZE];
  size_t length_;
  bool overflow_;
  bool overflowed_ = false;
  DecodeResult result_ = ERROR_COBS;
  AnyFrame frame_;
};

// ---------------------------------------------------------------------------
// Valve supervisor: what the valve outputs are, given the frames received and
// the time. The failsafe lives here.
//
// * Until a valid ConfigFrame arrives every leg is safe at `default_safe`
//   (the DAC mid-scale the V/I stage maps to the spool centre) and commands
//   are ignored.
// * A command frame counts only if it is valid (CRC), has this Arduino's leg
//   count and a heartbeat different from the previous command's.
// * Leg i: enable bit clear -> safe at once. Enable and fresh bits set -> the
//   set-point, clamped to [min, max], is applied and leg i's watchdog fed.
// * tick(now): a leg whose last fresh command is more than watchdog_us old
//   goes safe (watchdog bit set). A new fresh command re-enables it.
//
// Times are microseconds of a free-running 32-bit clock (micros()); the
// differences are taken modulo 2^32, so the wrap every 71.6 min is harmless.
class ValveSupervisor {
 public:
  explicit ValveSupervisor(uint8_t n_legs, uint16_t default_safe)
      : n_legs_(n_legs > MAX_LEGS ? MAX_LEGS : n_legs) {
    for (uint8_t i = 0; i < MAX_LEGS; ++i) {
      safe_[i] = default_safe;
      min_[i] = default_safe;
      max_[i] = default_safe;
      output_[i] = default_safe;
      last_us_[i] = 0;
    }
    reset_state();
  }

  // Returns false (and changes nothing) if the configuration is invalid.
  bool on_config(const ConfigFrame &f) {
    if (f.n_legs != n_legs_ || f.watchdog_ms == 0 || f.watchdog_ms > WATCHDOG_CEILING_MS ||
        f.period_us < PERIOD_MIN_US || f.period_us > PERIOD_MAX_US) {
      return false;
    }
    for (uint8_t i = 0; i < n_legs_; ++i) {
      if (!(f.min[i] <= f.safe[i] && f.safe[i] <= f.max[i])) {
        return false;
      }
    }
    for (uint8_t i = 0; i < n_legs_; ++i) {
      safe_[i] = f.safe[i];
      min_[i] = f.min[i];
      max_[i] = f.max[i];
    }
    watchdog_us_ = static_cast<uint32_t>(f.watchdog_ms) * 1000u;
    period_us_ = f.period_us;
    configured_ = true;
    go_safe(0xFF, false);  // a (re)configuration starts safe
    return true;
  }

  // Returns false if the frame was ignored (not configured, wrong leg count,
  // repeated heartbeat).
  bool on_command(const CommandFrame &f, uint32_t now_us) {
    if (!configured_ || f.n_legs != n_legs_) {
      return false;
    }
    if (have_heartbeat_ && f.heartbeat == last_heartbeat_) {
      return false;
    }
    have_heartbeat_ = true;
    last_heartbeat_ = f.heartbeat;
    cmd_seq_ = f.seq;
    for (uint8_t i = 0; i < n_legs_; ++i) {
      uint8_t bit = static_cast<uint8_t>(1u << i);
      if (!(f.enable_mask & bit)) {
        go_safe(bit, false);
      } else if (f.fresh_mask & bit) {
        uint16_t v = f.setpoint[i];
        output_[i] = v < min_[i] ? min_[i] : (v > max_[i] ? max_[i] : v);
        last_us_[i] = now_us;
        active_mask_ |= bit;
        safe_mask_ &= static_cast<uint8_t>(~bit);
        watchdog_mask_ &= static_cast<uint8_t>(~bit);
      }
    }
    return true;
  }

  // The watchdog; call once per sample period (after the received bytes).
  void tick(uint32_t now_us) {
    for (uint8_t i = 0; i < n_legs_; ++i) {
      uint8_t bit = static_cast<uint8_t>(1u << i);
      if ((active_mask_ & bit) && static_cast<uint32_t>(now_us - last_us_[i]) > watchdog_us_) {
        go_safe(bit, true);
      }
    }
  }

  uint16_t output(uint8_t leg) const { return output_[leg]; }
  uint8_t safe_mask() const { return safe_mask_; }
  uint8_t watchdog_mask() const { return watchdog_mask_; }
  bool configured() const { return configured_; }
  uint32_t cmd_seq() const { return cmd_seq_; }
  uint16_t period_us() const { return period_us_; }
  uint8_t n_legs() const { return n_legs_; }

 private:
  void reset_state() {
    configured_ = false;
    have_heartbeat_ = false;
    last_heartbeat_ = 0;
    cmd_seq_ = 0;
    active_mask_ = 0;
    safe_mask_ = static_cast<uint8_t>((1u << n_legs_) - 1u);
    watchdog_mask_ = 0;
    watchdog_us_ = static_cast<uint32_t>(WATCHDOG_CEILING_MS) * 1000u;
    period_us_ = 1000;
  }

  void go_safe(uint8_t bits, bool by_watchdog) {
    for (uint8_t i = 0; i < n_legs_; ++i) {
      uint8_t bit = static_cast<uint8_t>(1u << i);
      if (bits & bit) {
        output_[i] = safe_[i];
        active_mask_ &= static_cast<uint8_t>(~bit);
        safe_mask_ |= bit;
        if (by_watchdog) {
          watchdog_mask_ |= bit;
        } else {
          watchdog_mask_ &= static_cast<uint8_t>(~bit);
        }
      }
    }
  }

  uint8_t n_legs_;
  bool configured_;
  bool have_heartbeat_;
  uint8_t last_heartbeat_;
  uint32_t cmd_seq_;
  uint8_t active_mask_;
  uint8_t safe_mask_;
  uint8_t watchdog_mask_;
  uint32_t watchdog_us_;
  uint16_t period_us_;
  uint16_t safe_[MAX_LEGS];
  uint16_t min_[MAX_LEGS];
  uint16_t max_[MAX_LEGS];
  uint16_t output_[MAX_LEGS];
  uint32_t last_us_[MAX_LEGS];
};

}  // namespace hipwalk

#endif  // HIPWALK_PROTOCOL_H
