// Host test program for firmware/hipwalk_arduino/hipwalk_protocol.h (g++, no Arduino).
//
//   host_test selftest           known answers: CRC check value, COBS examples,
//                                resync after garbage, the valve supervisor's rules
//   host_test vectors FILE       every vector of FILE (firmware/test/vectors.txt):
//                                fields -> encode == wire, and wire -> decode == fields
//   host_test encode             stdin: one frame per line in the vector text format
//                                (without wire=); stdout: the wire bytes in hex
//   host_test decode             stdin: hex byte stream per line, fed through one
//                                FrameReader; stdout: one line per piece (frame or error)
//   host_test supervise N SAFE   stdin: "rx T_US HEX" (bytes received at T_US) and
//                                "tick T_US"; stdout per tick: T_US safe_mask
//                                watchdog_mask outputs...
//
// Exit code 0 when everything agreed, 1 on a mismatch, 2 on bad usage/input.
// Text format of a frame (shared with src/hipwalk_driver/test/test_cpp_interop.py):
//   sensor seq=1 t_us=2 status=1 safe=0 watchdog=0 rx_errors=0 cmd_seq=0 legs=1:2:3:4,5:6:7:8
//   command seq=5 heartbeat=7 enable=3 fresh=1 setpoints=2048,100
//   config seq=1 watchdog_ms=50 period_us=1000 legs=2048:0:4095
//   identity version=1 board=1 n_legs=1 build=0123456789abcdef
//   identify version=1
//   error reason=crc
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "../hipwalk_arduino/hipwalk_protocol.h"

using namespace hipwalk;

namespace {

int failures = 0;

void check(bool ok, const char *what) {
  if (!ok) {
    std::printf("FAIL: %s\n", what);
    ++failures;
  }
}

std::string to_hex(const uint8_t *data, size_t n) {
  static const char *digits = "0123456789abcdef";
  std::string s;
  for (size_t i = 0; i < n; ++i) {
    s += digits[data[i] >> 4];
    s += digits[data[i] & 15];
  }
  return s;
}

bool from_hex(const std::string &hex, std::vector<uint8_t> &out) {
  out.clear();
  if (hex.size() % 2) return false;
  for (size_t i = 0; i < hex.size(); i += 2) {
    char byte[3] = {hex[i], hex[i + 1], 0};
    char *end = nullptr;
    unsigned long v = std::strtoul(byte, &end, 16);
    if (*end != 0) return false;
    out.push_back(static_cast<uint8_t>(v));
  }
  return true;
}

std::vector<std::string> split(const std::string &s, char sep) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {
    size_t at = s.find(sep, start);
    parts.push_back(s.substr(start, at == std::string::npos ? std::string::npos : at - start));
    if (at == std::string::npos) break;
    start = at + 1;
  }
  return parts;
}

std::string field(const std::vector<std::string> &tokens, const char *key) {
  std::string prefix = std::string(key) + "=";
  for (size_t i = 1; i < tokens.size(); ++i) {
    if (tokens[i].compare(0, prefix.size(), prefix) == 0) return tokens[i].substr(prefix.size());
  }
  return std::string();
}

bool number(const std::string &text, unsigned long &value) {
  if (text.empty()) return false;
  char *end = nullptr;
  value = std::strtoul(text.c_str(), &end, 0);
  return *end == 0;
}

const char *reason_name(DecodeResult r) {
  switch (r) {
    case ERROR_COBS: return "cobs";
    case ERROR_CRC: return "crc";
    case ERROR_LENGTH: return "length";
    case ERROR_VERSION: return "version";
    case ERROR_TYPE: return "type";
    default: return "none";
  }
}

// Parses one frame line into `f`; returns its kind (or -1).
int parse_frame(const std::string &line, AnyFrame &f) {
  std::vector<std::string> tokens;
  for (const std::string &t : split(line, ' ')) {
    if (!t.empty()) tokens.push_back(t);
  }
  if (tokens.empty()) return -1;
  unsigned long v = 0;
  std::memset(&f, 0, sizeof f);
  if (tokens[0] == "sensor") {
    SensorFrame &s = f.sensor;
    if (!number(field(tokens, "seq"), v)) return -1;
    s.seq = v;
    if (!number(field(tokens, "t_us"), v)) return -1;
    s.t_us = v;
    if (!number(field(tokens, "status"), v)) return -1;
    s.status = v;
    if (!number(field(tokens, "safe"), v)) return -1;
    s.safe_mask = v;
    if (!number(field(tokens, "watchdog"), v)) return -1;
    s.watchdog_mask = v;
    if (!number(field(tokens, "rx_errors"), v)) return -1;
    s.rx_errors = v;
    if (!number(field(tokens, "cmd_seq"), v)) return -1;
    s.cmd_seq = v;
    std::vector<std::string> legs = split(field(tokens, "legs"), ',');
    if (legs.size() < 1 || legs.size() > MAX_LEGS) return -1;
    s.n_legs = legs.size();
    for (size_t i = 0; i < legs.size(); ++i) {
      std::vector<std::string> c = split(legs[i], ':');
      if (c.size() != 4) return -1;
      for (size_t k = 0; k < 4; ++k) {
        if (!number(c[k], v)) return -1;
        s.counts[i][k] = v;
      }
    }
    return DECODED_SENSOR;
  }
  if (tokens[0] == "command") {
    CommandFrame &c = f.command;
    if (!number(field(tokens, "seq"), v)) return -1;
    c.seq = v;
    if (!number(field(tokens, "heartbeat"), v)) return -1;
    c.heartbeat = v;
    if (!number(field(tokens, "enable"), v)) return -1;
    c.enable_mask = v;
    if (!number(field(tokens, "fresh"), v)) return -1;
    c.fresh_mask = v;
    std::vector<std::string> sp = split(field(tokens, "setpoints"), ',');
    if (sp.size() < 1 || sp.size() > MAX_LEGS) return -1;
    c.n_legs = sp.size();
    for (size_t i = 0; i < sp.size(); ++i) {
      if (!number(sp[i], v)) return -1;
      c.setpoint[i] = v;
    }
    return DECODED_COMMAND;
  }
  if (tokens[0] == "config") {
    ConfigFrame &g = f.config;
    if (!number(field(tokens, "seq"), v)) return -1;
    g.seq = v;
    if (!number(field(tokens, "watchdog_ms"), v)) return -1;
    g.watchdog_ms = v;
    if (!number(field(tokens, "period_us"), v)) return -1;
    g.period_us = v;
    std::vector<std::string> legs = split(field(tokens, "legs"), ',');
    if (legs.size() < 1 || legs.size() > MAX_LEGS) return -1;
    g.n_legs = legs.size();
    for (size_t i = 0; i < legs.size(); ++i) {
      std::vector<std::string> c = split(legs[i], ':');
      if (c.size() != 3) return -1;
      unsigned long a, b, d;
      if (!number(c[0], a) || !number(c[1], b) || !number(c[2], d)) return -1;
      g.safe[i] = a; g.min[i] = b; g.max[i] = d;
    }
    return DECODED_CONFIG;
  }
  if (tokens[0] == "identity") {
    IdentityFrame &i = f.identity;
    if (!number(field(tokens, "version"), v) || v > 255) return -1;
    i.version = v;
    if (!number(field(tokens, "board"), v) || v > 255) return -1;
    i.board = v;
    if (!number(field(tokens, "n_legs"), v) || v > 255) return -1;
    i.n_legs = v;
    std::string build = field(tokens, "build");
    if (build.size() != 16) return -1;
    char *end = nullptr;
    i.build_id = std::strtoull(build.c_str(), &end, 16);
    if (*end != 0) return -1;
    return DECODED_IDENTITY;
  }
  if (tokens[0] == "identify") {
    if (!number(field(tokens, "version"), v) || v > 255) return -1;
    f.identify.version = v;
    return DECODED_IDENTIFY;
  }
  return -1;
}

std::string format_frame(DecodeResult kind, const AnyFrame &f) {
  char buf[160];
  std::string s;
  if (kind == DECODED_SENSOR) {
    const SensorFrame &x = f.sensor;
    std::snprintf(buf, sizeof buf, "sensor seq=%lu t_us=%lu status=%u safe=%u watchdog=%u",
                  (unsigned long)x.seq, (unsigned long)x.t_us, x.status, x.safe_mask,
                  x.watchdog_mask);
    s = buf;
    std::snprintf(buf, sizeof buf, " rx_errors=%u cmd_seq=%lu legs=", x.rx_errors,
                  (unsigned long)x.cmd_seq);
    s += buf;
    for (uint8_t i = 0; i < x.n_legs; ++i) {
      std::snprintf(buf, sizeof buf, "%s%u:%u:%u:%u", i ? "," : "", x.counts[i][0], x.counts[i][1],
                    x.counts[i][2], x.counts[i][3]);
      s += buf;
    }
  } else if (kind == DECODED_COMMAND) {
    const CommandFrame &x = f.command;
    std::snprintf(buf, sizeof buf, "command seq=%lu heartbeat=%u enable=%u fresh=%u setpoints=",
                  (unsigned long)x.seq, x.heartbeat, x.enable_mask, x.fresh_mask);
    s = buf;
    for (uint8_t i = 0; i < x.n_legs; ++i) {
      std::snprintf(buf, sizeof buf, "%s%u", i ? "," : "", x.setpoint[i]);
      s += buf;
    }
  } else if (kind == DECODED_CONFIG) {
    const ConfigFrame &x = f.config;
    std::snprintf(buf, sizeof buf, "config seq=%lu watchdog_ms=%u period_us=%u legs=",
                  (unsigned long)x.seq, x.watchdog_ms, x.period_us);
    s = buf;
    for (uint8_t i = 0; i < x.n_legs; ++i) {
      std::snprintf(buf, sizeof buf, "%s%u:%u:%u", i ? "," : "", x.safe[i], x.min[i], x.max[i]);
      s += buf;
    }
  } else if (kind == DECODED_IDENTITY) {
    const IdentityFrame &x = f.identity;
    std::snprintf(buf, sizeof buf, "identity version=%u board=%u n_legs=%u build=%016llx", x.version,
                  x.board, x.n_legs, (unsigned long long)x.build_id);
    s = buf;
  } else if (kind == DECODED_IDENTIFY) {
    std::snprintf(buf, sizeof buf, "identify version=%u", f.identify.version);
    s = buf;
  } else {
    s = std::string("error reason=") + reason_name(kind);
  }
  return s;
}

size_t encode_any(int kind, const AnyFrame &f, uint8_t *out) {
  if (kind == DECODED_SENSOR) return encode_sensor(f.sensor, out);
  if (kind == DECODED_COMMAND) return encode_command(f.command, out);
  if (kind == DECODED_IDENTITY) return encode_identity(f.identity, out);
  if (kind == DECODED_IDENTIFY) return encode_identify(f.identify, out);
  return encode_config(f.config, out);
}

// The frame part of a vector line (everything before " wire=").
std::string strip_wire(const std::string &line, std::string &wire) {
  size_t at = line.find(" wire=");
  if (at == std::string::npos) {
    wire.clear();
    return line;
  }
  wire = line.substr(at + 6);
  while (!wire.empty() && (wire.back() == '\n' || wire.back() == '\r' || wire.back() == ' ')) {
    wire.pop_back();
  }
  return line.substr(0, at);
}

bool read_line(FILE *in, std::string &line) {
  line.clear();
  int c;
  while ((c = std::fgetc(in)) != EOF && c != '\n') line += static_cast<char>(c);
  return c != EOF || !line.empty();
}

// --- modes ------------------------------------------------------------------

int run_selftest() {
  const uint8_t check_input[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  check(crc16_ccitt_false(check_input, 9) == 0x29B1, "CRC-16/CCITT-FALSE check value 0x29B1");
  check(crc16_ccitt_false(check_input, 0) == 0xFFFF, "CRC of nothing is the init value");

  struct CobsCase { std::vector<uint8_t> in, out; };
  std::vector<CobsCase> cases = {
      {{0x00}, {0x01, 0x01}},
      {{0x00, 0x00}, {0x01, 0x01, 0x01}},
      {{0x00, 0x11, 0x00}, {0x01, 0x02, 0x11, 0x01}},
      {{0x11, 0x22, 0x00, 0x33}, {0x03, 0x11, 0x22, 0x02, 0x33}},
      {{0x11, 0x22, 0x33, 0x44}, {0x05, 0x11, 0x22, 0x33, 0x44}},
      {{0x11, 0x00, 0x00, 0x00}, {0x02, 0x11, 0x01, 0x01, 0x01}},
  };
  std::vector<uint8_t> run254, run254_enc, run255, run255_enc;
  for (int i = 1; i <= 254; ++i) run254.push_back(i);
  run254_enc.push_back(0xFF);
  run254_enc.insert(run254_enc.end(), run254.begin(), run254.end());
  cases.push_back({run254, run254_enc});  // 01..FE -> FF 01..FE (no empty block after it)
  for (int i = 1; i <= 255; ++i) run255.push_back(static_cast<uint8_t>(i));
  run255_enc.push_back(0xFF);
  run255_enc.insert(run255_enc.end(), run254.begin(), run254.end());
  run255_enc.push_back(0x02);
  run255_enc.push_back(0xFF);
  cases.push_back({run255, run255_enc});  // 01..FF -> FF 01..FE 02 FF
  for (size_t i = 0; i < cases.size(); ++i) {
    uint8_t enc[600], dec[600];
    size_t n = cobs_encode(cases[i].in.data(), cases[i].in.size(), enc);
    check(n == cases[i].out.size() && std::memcmp(enc, cases[i].out.data(), n) == 0, "COBS example encodes");
    size_t m = cobs_decode(enc, n, dec);
    check(m == cases[i].in.size() && std::memcmp(dec, cases[i].in.data(), m) == 0, "COBS example decodes");
  }
  const uint8_t bad_block[] = {0x05, 0x11, 0x22};
  uint8_t scratch[16];
  check(cobs_decode(bad_block, 3, scratch) == 0, "COBS block past the end is refused");

  // A sensor frame after garbage is found; the damaged piece is reported.
  SensorFrame s;
  std::memset(&s, 0, sizeof s);
  s.seq = 42; s.t_us = 4242; s.n_legs = 2; s.status = STATUS_CONFIGURED;
  s.counts[0][0] = 512; s.counts[1][3] = 1023;
  uint8_t wire[MAX_WIRE_SIZE];
  size_t n = encode_sensor(s, wire);
  check(n == 40, "a 2-leg sensor frame is 40 bytes on the wire");
  FrameReader reader;
  const uint8_t garbage[] = {0x13, 0x37, 0xAB, 0x00, 0x99, 0x98};
  int sensors = 0, errors = 0;
  for (uint8_t b : garbage) if (reader.push(b)) (reader.result() == DECODED_SENSOR ? sensors : errors)++;
  for (size_t i = 0; i < n; ++i) if (reader.push(wire[i])) (reader.result() == DECODED_SENSOR ? sensors : errors)++;
  for (size_t i = 0; i < n; ++i) if (reader.push(wire[i])) (reader.result() == DECODED_SENSOR ? sensors : errors)++;
  check(errors == 2 && sensors == 1, "garbage costs the piece it falls into, then frames are found");
  check(reader.frame().sensor.seq == 42 && reader.frame().sensor.counts[1][3] == 1023, "fields survive");
  // A flipped byte is caught by the CRC.
  wire[5] ^= 0x10;
  for (size_t i = 0; i < n; ++i) reader.push(wire[i]);
  check(reader.result() == ERROR_CRC || reader.result() == ERROR_COBS, "a flipped byte is refused");
  // An over-long piece is discarded and reported.
  for (int i = 0; i < 200; ++i) reader.push(0x55);
  check(reader.push(0) && reader.result() == ERROR_LENGTH && reader.take_overflow(), "overflow reported");

  // Valve supervisor.
  ValveSupervisor sup(2, 2048);
  CommandFrame c;
  std::memset(&c, 0, sizeof c);
  c.n_legs = 2; c.enable_mask = 3; c.fresh_mask = 3; c.setpoint[0] = 3000; c.setpoint[1] = 10;
  c.heartbeat = 1;
  check(!sup.on_command(c, 0) && sup.output(0) == 2048, "commands are ignored until configured");
  ConfigFrame g;
  std::memset(&g, 0, sizeof g);
  g.n_legs = 2; g.watchdog_ms = 50; g.period_us = 1000;
  for (int i = 0; i < 2; ++i) { g.safe[i] = 2048; g.min[i] = 100; g.max[i] = 4000; }
  ConfigFrame too_long = g;
  too_long.watchdog_ms = 51;
  check(!sup.on_config(too_long) && !sup.configured(), "a watchdog above 50 ms is refused");
  check(sup.on_config(g) && sup.configured() && sup.safe_mask() == 3, "configured, still safe");
  uint32_t t0 = 0xFFFFFFFFu - 20000u;  // 20 ms before the 32-bit microsecond clock wraps
  check(sup.on_command(c, t0), "a command is applied");
  check(sup.output(0) == 3000 && sup.output(1) == 100 && sup.safe_mask() == 0, "set-points clamped to [min, max]");
  c.setpoint[0] = 1000;
  check(!sup.on_command(c, t0 + 1000) && sup.output(0) == 3000, "a repeated heartbeat is ignored");
  for (uint32_t t = t0; t != t0 + 50000u; t += 1000u) sup.tick(t);
  sup.tick(t0 + 50000u);
  check(sup.safe_mask() == 0, "50 ms after the last command the valve is still commanded");
  sup.tick(t0 + 51000u);
  check(sup.safe_mask() == 3 && sup.watchdog_mask() == 3 && sup.output(0) == 2048,
        "51 ms after the last command (across the clock wrap) both legs are safe");
  c.heartbeat = 2; c.fresh_mask = 1;
  check(sup.on_command(c, t0 + 52000u) && sup.safe_mask() == 2 && sup.output(0) == 1000,
        "a fresh command re-enables only its leg");
  c.heartbeat = 3; c.enable_mask = 2; c.fresh_mask = 2;
  check(sup.on_command(c, t0 + 53000u) && sup.safe_mask() == 1 && sup.watchdog_mask() == 0 &&
        sup.output(0) == 2048, "a cleared enable bit makes its leg safe at once (not a watchdog trip)");
  CommandFrame one_leg = c;
  one_leg.n_legs = 1; one_leg.heartbeat = 4;
  check(!sup.on_command(one_leg, t0 + 54000u), "a frame with another leg count is ignored");

  std::printf(failures ? "selftest: %d failure(s)\n" : "selftest: ok\n", failures);
  return failures ? 1 : 0;
}

int run_vectors(const char *path) {
  FILE *in = std::fopen(path, "r");
  if (!in) {
    std::printf("cannot open %s\n", path);
    return 2;
  }
  std::string line;
  int count = 0;
  while (read_line(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::string wire_hex;
    std::string text = strip_wire(line, wire_hex);
    std::vector<uint8_t> wire;
    if (!from_hex(wire_hex, wire) || wire.empty()) {
      std::printf("bad vector line: %s\n", line.c_str());
      std::fclose(in);
      return 2;
    }
    ++count;
    AnyFrame expected;
    int kind = parse_frame(text, expected);
    if (kind >= 0) {  // fields -> wire
      uint8_t out[MAX_WIRE_SIZE];
      size_t n = encode_any(kind, expected, out);
      if (to_hex(out, n) != wire_hex) {
        std::printf("encode mismatch: %s\n  got  %s\n", line.c_str(), to_hex(out, n).c_str());
        ++failures;
      }
    }
    // wire -> fields (or the expected error)
    FrameReader reader;
    std::string got = "(no frame)";
    for (uint8_t b : wire) {
      if (reader.push(b)) got = format_frame(reader.result(), reader.frame());
    }
    if (got != text) {
      std::printf("decode mismatch: %s\n  got  %s\n", text.c_str(), got.c_str());
      ++failures;
    }
  }
  std::fclose(in);
  std::printf("vectors: %d checked, %d failure(s)\n", count, failures);
  return failures ? 1 : 0;
}

int run_encode() {
  std::string line;
  while (read_line(stdin, line)) {
    if (line.empty()) continue;
    AnyFrame f;
    int kind = parse_frame(line, f);
    if (kind < 0) {
      std::printf("bad\n");
      continue;
    }
    uint8_t out[MAX_WIRE_SIZE];
    size_t n = encode_any(kind, f, out);
    std::printf("%s\n", to_hex(out, n).c_str());
  }
  return 0;
}

int run_decode() {
  std::string line;
  FrameReader reader;
  while (read_line(stdin, line)) {
    std::vector<uint8_t> bytes;
    if (!from_hex(line, bytes)) {
      std::printf("bad\n");
      return 2;
    }
    for (uint8_t b : bytes) {
      if (reader.push(b)) std::printf("%s\n", format_frame(reader.result(), reader.frame()).c_str());
    }
  }
  return 0;
}

int run_supervise(int n_legs, int default_safe) {
  ValveSupervisor sup(static_cast<uint8_t>(n_legs), static_cast<uint16_t>(default_safe));
  FrameReader reader;
  std::string line;
  while (read_line(stdin, line)) {
    std::vector<std::string> tokens = split(line, ' ');
    unsigned long t = 0;
    if (tokens.size() < 2 || !number(tokens[1], t)) continue;
    if (tokens[0] == "rx" && tokens.size() == 3) {
      std::vector<uint8_t> bytes;
      if (!from_hex(tokens[2], bytes)) return 2;
      for (uint8_t b : bytes) {
        if (!reader.push(b)) continue;
        if (reader.result() == DECODED_CONFIG) sup.on_config(reader.frame().config);
        if (reader.result() == DECODED_COMMAND) sup.on_command(reader.frame().command, t);
      }
    } else if (tokens[0] == "tick") {
      sup.tick(static_cast<uint32_t>(t));
      std::printf("%lu %u %u", t, sup.safe_mask(), sup.watchdog_mask());
      for (int i = 0; i < n_legs; ++i) std::printf(" %u", sup.output(i));
      std::printf("\n");
    }
  }
  return 0;
}

}  // namespace

int main(int argc, char **argv) {
  if (argc >= 2 && std::strcmp(argv[1], "selftest") == 0) return run_selftest();
  if (argc == 3 && std::strcmp(argv[1], "vectors") == 0) return run_vectors(argv[2]);
  if (argc == 2 && std::strcmp(argv[1], "encode") == 0) return run_encode();
  if (argc == 2 && std::strcmp(argv[1], "decode") == 0) return run_decode();
  if (argc == 4 && std::strcmp(argv[1], "supervise") == 0)
    return run_supervise(std::atoi(argv[2]), std::atoi(argv[3]));
  std::fprintf(stderr, "usage: host_test selftest | vectors FILE | encode | decode | supervise N SAFE\n");
  return 2;
}
