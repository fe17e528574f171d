/*
 * The firmware's rules, in the order of the book's wire-protocol reference: framing and the
 * acceptance of frames, sessions, the host's requests, the tick. See exo_fw.h for the board's
 * side.
 */
#include "exo_fw.h"

#include <string.h>

enum {
    HEADER_LEN = 12,
    /* Host to device. */
    T_HELLO = 0x01, T_CONFIG = 0x02, T_ARM = 0x03, T_COMMAND = 0x04, T_DISARM = 0x05,
    T_CLEAR_FAULT = 0x06, T_SELFTEST = 0x07, T_TIME_SYNC = 0x08, T_MARK = 0x09, T_CLOSE = 0x0A,
    /* Device to host. */
    T_BOOT = 0x81, T_HELLO_ACK = 0x82, T_CONFIG_ACK = 0x83, T_SENSOR_BATCH = 0x84, T_FAULT = 0x85,
    T_SELFTEST_RESULT = 0x86, T_TIME_SYNC_REPLY = 0x87, T_ACK = 0x88,
    /* ACK results. */
    R_DONE = 0, R_CAP = 1, R_ROM = 2, R_WATCHDOG = 3, R_TTL = 4, R_SLEW = 5, R_NOT_CONFIGURED = 16,
    R_CONFIG_CRC = 17, R_FAULT_LATCHED = 18, R_NOT_SYNCED = 19, R_OUTSIDE_ROM = 20, R_CAUSE_PRESENT = 21,
};

#define WATCHDOG_MIN_MS 40u
#define WATCHDOG_MAX_MS 100u
#define SESSION_HOLD_US 500000u
#define FUTURE_TOLERANCE_US 5000
/* A jump of more than 0.5 rad between two readings is an encoder fault (0.01°). */
#define ENCODER_JUMP_CDEG 2865
/* Measured pressure this far above the cap (0.1 kPa) is over-pressure: 0.05 MPa. */
#define OVER_PRESSURE_MARGIN 500
/* Measured pressure this far below the set-point (0.1 kPa) for SUPPLY_US is a lost supply. */
#define SUPPLY_SHORTFALL 1000
#define SUPPLY_US 500000u
#define SYNC_WINDOW 8

/* ---- bytes ---- */

static uint16_t get16(const uint8_t *p) { return (uint16_t)(p[0] | p[1] << 8); }
static uint32_t get32(const uint8_t *p) { return (uint32_t)get16(p) | (uint32_t)get16(p + 2) << 16; }
static uint64_t get64(const uint8_t *p) { return (uint64_t)get32(p) | (uint64_t)get32(p + 4) << 32; }
static void put16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static void put32(uint8_t *p, uint32_t v) { put16(p, (uint16_t)v); put16(p + 2, (uint16_t)(v >> 16)); }
static void put64(uint8_t *p, uint64_t v) { put32(p, (uint32_t)v); put32(p + 4, (uint32_t)(v >> 32)); }

uint32_t exo_crc32c(const uint8_t *bytes, size_t n) {
    /* Bitwise: 8 shifts a byte, fast enough at 50 frames a second; a table or the chip's CRC
     * unit does the same. */
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        c ^= bytes[i];
        for (int k = 0; k < 8; k++) c = (c & 1u) ? (c >> 1) ^ 0x82F63B78u : c >> 1;
    }
    return ~c;
}

size_t exo_cobs_encode(const uint8_t *body, size_t n, uint8_t *out) {
    size_t code_at = 0, written = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (body[i] == 0) {
            out[code_at] = code;
            code_at = written++;
            code = 1;
        } else {
            out[written++] = body[i];
            if (++code == 0xFF) {
                out[code_at] = code;
                code_at = written++;
                code = 1;
            }
        }
    }
    out[code_at] = code;
    return written;
}

int exo_cobs_decode(const uint8_t *frame, size_t n, uint8_t *out, size_t cap) {
    size_t read = 0, written = 0;
    while (read < n) {
        size_t code = frame[read];
        if (code == 0 || read + code > n) return -1;
        read++;
        for (size_t i = 1; i < code; i++) {
            if (frame[read] == 0) return -1;
            if (written >= cap) return -2;
            out[written++] = frame[read++];
        }
        if (code != 0xFF && read < n) {
            if (written >= cap) return -2;
            out[written++] = 0;
        }
    }
    return (int)written;
}

/* ---- sending ---- */

static void send(exo_fw *fw, uint8_t type, const uint8_t *payload, uint16_t len) {
    uint8_t body[EXO_MAX_BODY];
    uint8_t wire[EXO_MAX_WIRE];
    body[0] = EXO_PROTOCOL_VERSION;
    body[1] = type;
    put16(body + 2, len);
    put32(body + 4, fw->session);
    put32(body + 8, fw->tx_seq++);
    memcpy(body + HEADER_LEN, payload, len);
    put32(body + HEADER_LEN + len, exo_crc32c(body, HEADER_LEN + (size_t)len));
    size_t n = exo_cobs_encode(body, HEADER_LEN + (size_t)len + 4, wire);
    wire[n++] = 0;
    fw->board.send(fw->board.ctx, wire, n);
}

static void ack(exo_fw *fw, uint8_t type, uint32_t seq, uint8_t result, uint32_t detail) {
    uint8_t p[10];
    p[0] = type;
    put32(p + 1, seq);
    p[5] = result;
    put32(p + 6, detail);
    send(fw, T_ACK, p, sizeof p);
}

static void vent(exo_fw *fw) {
    fw->armed = false;
    fw->target = 0;
    fw->applied_mpa_e7 = 0;
    fw->short_since_valid = false;
}

/* Latches `bits`: vents at once, and sends one FAULT the first time. */
static void latch(exo_fw *fw, uint32_t bits, uint32_t detail) {
    if ((fw->faults & bits) != bits) {
        uint8_t p[8];
        put32(p, bits);
        put32(p + 4, detail);
        send(fw, T_FAULT, p, sizeof p);
    }
    fw->faults |= bits;
    vent(fw);
}

/* ---- configuration ---- */

static void config_bytes(const exo_config *c, uint8_t p[16]) {
    put16(p, c->p_cap);
    put32(p + 2, (uint32_t)c->rom_min);
    put32(p + 6, (uint32_t)c->rom_max);
    put16(p + 10, c->watchdog_ms);
    put16(p + 12, c->ttl_ms);
    put16(p + 14, c->slew_kpa_s);
}

static uint32_t config_crc(const exo_config *c) {
    uint8_t p[16];
    config_bytes(c, p);
    return exo_crc32c(p, sizeof p);
}

/* Why a CONFIG is refused (its code, and *detail), or R_DONE. */
static uint8_t config_refusal(const exo_fw *fw, const exo_config *c, uint32_t *detail) {
    *detail = 0;
    if (c->p_cap == 0 || c->p_cap > fw->hw_p_cap) {
        *detail = fw->hw_p_cap;
        return R_CAP;
    }
    if (c->rom_min >= c->rom_max) return R_ROM;
    if (c->watchdog_ms < WATCHDOG_MIN_MS || c->watchdog_ms > WATCHDOG_MAX_MS) {
        *detail = WATCHDOG_MIN_MS | WATCHDOG_MAX_MS << 16;
        return R_WATCHDOG;
    }
    if (c->ttl_ms == 0 || c->ttl_ms >= c->watchdog_ms) {
        *detail = c->watchdog_ms;
        return R_TTL;
    }
    if (c->slew_kpa_s == 0) return R_SLEW;
    return R_DONE;
}

static bool inside_rom(const exo_fw *fw, int32_t angle) {
    return angle >= fw->config.rom_min && angle <= fw->config.rom_max;
}

/* The cap over-pressure is judged against: the configured one, the hardware's before. */
static uint16_t pressure_cap(const exo_fw *fw) { return fw->configured ? fw->config.p_cap : fw->hw_p_cap; }

/* The latched faults whose cause is still present (a clear keeps them). */
static uint32_t causes_present(const exo_fw *fw) {
    uint32_t bits = 0;
    if (fw->estop) bits |= EXO_FAULT_ESTOP;
    if (fw->encoder_error) bits |= EXO_FAULT_ENCODER;
    if (fw->configured && !inside_rom(fw, fw->angle)) bits |= EXO_FAULT_RANGE_OF_MOTION;
    if (fw->pressure > pressure_cap(fw) + OVER_PRESSURE_MARGIN) bits |= EXO_FAULT_OVER_PRESSURE;
    return bits;
}

/* ---- sessions ---- */

bool exo_fw_session_live(const exo_fw *fw, uint64_t now_us) {
    return fw->session != 0 && fw->live_at_valid && now_us - fw->live_at_us < SESSION_HOLD_US;
}

/* A new session id: never 0, never the one before, from the boot id, the HELLOs since boot,
 * the host's nonce and a fresh nonce of the device's (xorshift64*), so that a replayed HELLO
 * never names a recorded session. */
static uint32_t next_session(exo_fw *fw, uint32_t host_nonce) {
    uint64_t x = fw->nonce_state;
    x ^= x >> 12;
    x ^= x << 25;
    x ^= x >> 27;
    fw->nonce_state = x;
    uint64_t device_nonce = x * 0x2545F4914F6CDD1DULL;
    fw->hellos++;
    uint8_t b[20];
    put32(b, fw->boot_id);
    put32(b + 4, fw->hellos);
    put32(b + 8, host_nonce);
    put64(b + 12, device_nonce);
    uint32_t s = exo_crc32c(b, sizeof b);
    bool before = s == fw->session || s == fw->closed_session;
    return (s == 0 || before) ? ((s + 2) | 1u) : s;
}

/* Forgets the session's configuration, arming, command and clock estimate. */
static void forget_session_state(exo_fw *fw) {
    fw->configured = false;
    vent(fw);
    fw->fed_valid = false;
    fw->command_valid = false;
    fw->sync_count = 0;
    fw->sync_next = 0;
}

static void hello(exo_fw *fw, uint32_t session, uint32_t seq, uint32_t nonce, uint64_t now_us) {
    if (session != 0) {
        fw->counters.stale_session++;
        return;
    }
    if (exo_fw_session_live(fw, now_us)) {
        fw->counters.hello_refused++;
        return;
    }
    fw->session = next_session(fw, nonce);
    fw->last_seq = seq;
    fw->counters.accepted++;
    fw->live_at_valid = true;
    fw->live_at_us = now_us;
    forget_session_state(fw);
    fw->tx_seq = 0;
    uint8_t p[24];
    put32(p, nonce);
    put16(p + 4, EXO_PROTOCOL_VERSION);
    put32(p + 6, fw->device_id);
    put16(p + 10, fw->hw_p_cap);
    put32(p + 12, fw->boot_id);
    put32(p + 16, fw->fw_hash);
    put32(p + 20, fw->session);
    send(fw, T_HELLO_ACK, p, sizeof p);
}

/* Whether a frame of this session, newer than the last accepted, may be applied. */
static bool admit(exo_fw *fw, uint32_t session, uint32_t seq) {
    if (fw->session == 0 || session != fw->session) {
        fw->counters.stale_session++;
        return false;
    }
    int32_t ahead = (int32_t)(seq - fw->last_seq);
    if (ahead <= 0) {
        fw->counters.duplicate_or_old++;
        return false;
    }
    fw->counters.gaps += (uint32_t)(ahead - 1);
    fw->last_seq = seq;
    fw->counters.accepted++;
    return true;
}

/* ---- the host's requests ---- */

/* How old a host stamp is at device time `now_us` (µs), by the fastest of the last syncs;
 * false before any TIME_SYNC. */
static bool host_stamp_age(const exo_fw *fw, uint64_t now_us, uint64_t host_us, int64_t *age) {
    if (fw->sync_count == 0) return false;
    int64_t best = fw->sync_offsets[0];
    for (uint8_t i = 1; i < fw->sync_count; i++)
        if (fw->sync_offsets[i] < best) best = fw->sync_offsets[i];
    *age = (int64_t)now_us - (int64_t)host_us - best;
    return true;
}

static uint16_t min16(uint16_t a, uint16_t b) { return a < b ? a : b; }

static void command(exo_fw *fw, const uint8_t *p, uint64_t now_us) {
    uint32_t cmd_id = get32(p);
    uint16_t p_target = get16(p + 4), ttl_ms = get16(p + 6);
    uint64_t host_time_us = get64(p + 8);
    if (ttl_ms == 0) {
        fw->counters.command_refused++;
        return;
    }
    uint16_t life = fw->configured ? min16(ttl_ms, fw->config.ttl_ms) : ttl_ms;
    int64_t age;
    if (host_stamp_age(fw, now_us, host_time_us, &age) &&
        (age > (int64_t)life * 1000 || age < -FUTURE_TOLERANCE_US)) {
        fw->counters.command_refused++;
        return;
    }
    fw->fed_valid = true;
    fw->fed_at_us = now_us;
    if (fw->armed && fw->configured) {
        fw->clamped = p_target > fw->config.p_cap;
        fw->target = min16(p_target, fw->config.p_cap);
        fw->life_ms = life;
        fw->command_valid = true;
        fw->command_at_us = now_us;
        fw->last_cmd_id = cmd_id;
    }
}

/* Why an ARM is refused (its code, and *detail), or R_DONE. */
static uint8_t arm_refusal(const exo_fw *fw, uint32_t crc, uint32_t *detail) {
    *detail = 0;
    if (!fw->configured) return R_NOT_CONFIGURED;
    if (config_crc(&fw->config) != crc) {
        *detail = config_crc(&fw->config);
        return R_CONFIG_CRC;
    }
    if (fw->faults != 0 || fw->estop) {
        *detail = fw->faults | (fw->estop ? EXO_FAULT_ESTOP : 0);
        return R_FAULT_LATCHED;
    }
    if (fw->sync_count == 0) return R_NOT_SYNCED;
    if (!inside_rom(fw, fw->angle)) {
        *detail = (uint32_t)fw->angle;
        return R_OUTSIDE_ROM;
    }
    return R_DONE;
}

static uint32_t isqrt64(uint64_t v) {
    uint64_t r = 0, bit = 1ULL << 62;
    while (bit > v) bit >>= 2;
    while (bit) {
        if (v >= r + bit) {
            v -= r + bit;
            r = (r >> 1) + bit;
        } else {
            r >>= 1;
        }
        bit >>= 2;
    }
    return (uint32_t)r;
}

static int32_t rest_rms(const exo_fw *fw, int channel) {
    if (fw->rest_count == 0) return 0;
    uint64_t sum = 0;
    for (uint8_t i = 0; i < fw->rest_count; i++) {
        int64_t v = fw->rest_emg[channel][i];
        sum += (uint64_t)(v * v) / fw->rest_count;
    }
    return (int32_t)isqrt64(sum);
}

static void self_test(exo_fw *fw, uint8_t kind) {
    uint8_t p[18];
    int32_t v[4] = {0, 0, 0, 0};
    bool pass = false;
    if (kind == 1) {
        /* Sensors at rest: a question for a vented device. */
        v[0] = fw->pressure;
        v[1] = fw->angle;
        v[2] = rest_rms(fw, 0);
        v[3] = rest_rms(fw, 1);
        pass = !fw->armed && fw->applied_mpa_e7 == 0;
    } else if (kind == 2) {
        /* The clamp: what a target of 65535 would become. */
        uint16_t cap = fw->configured ? fw->config.p_cap : 0;
        v[0] = min16(0xFFFF, cap);
        v[1] = cap;
        pass = v[0] <= v[1];
    }
    p[0] = kind;
    p[1] = pass;
    for (int i = 0; i < 4; i++) put32(p + 2 + 4 * i, (uint32_t)v[i]);
    send(fw, T_SELFTEST_RESULT, p, sizeof p);
}

static void clear_fault(exo_fw *fw, uint32_t seq, uint32_t mask, uint64_t now_us) {
    uint32_t kept = causes_present(fw);
    uint32_t clear = mask & ~kept;
    if (clear & fw->faults & EXO_FAULT_WATCHDOG) {
        /* The watchdog's window starts again, or it would fire again at once. */
        fw->fed_valid = true;
        fw->fed_at_us = now_us;
    }
    uint32_t still = fw->faults & mask & kept;
    fw->faults &= ~clear;
    ack(fw, T_CLEAR_FAULT, seq, still ? R_CAUSE_PRESENT : R_DONE, still);
}

static void time_sync(exo_fw *fw, uint64_t t1, uint64_t now_us) {
    fw->sync_offsets[fw->sync_next] = (int64_t)now_us - (int64_t)t1;
    fw->sync_next = (uint8_t)((fw->sync_next + 1) % SYNC_WINDOW);
    if (fw->sync_count < SYNC_WINDOW) fw->sync_count++;
    uint8_t p[24];
    put64(p, t1);
    put64(p + 8, now_us);
    put64(p + 16, now_us);
    send(fw, T_TIME_SYNC_REPLY, p, sizeof p);
}

static void mark(exo_fw *fw, const uint8_t *p) {
    exo_mark m = {p[0], get32(p + 1), get16(p + 5), get16(p + 7), get32(p + 9), get64(p + 13)};
    if (fw->board.mark) fw->board.mark(fw->board.ctx, &m);
}

/* The payload length of a type, or -1 for a type that does not exist. */
static int payload_len(uint8_t type) {
    switch (type) {
    case T_HELLO: case T_ARM: case T_CLEAR_FAULT: return 4;
    case T_CONFIG: case T_COMMAND: return 16;
    case T_DISARM: case T_CLOSE: return 0;
    case T_SELFTEST: return 1;
    case T_TIME_SYNC: case T_BOOT: case T_FAULT: return 8;
    case T_MARK: return 21;
    case T_HELLO_ACK: case T_TIME_SYNC_REPLY: return 24;
    case T_CONFIG_ACK: return 20;
    case T_SENSOR_BATCH: return 74;
    case T_SELFTEST_RESULT: return 18;
    case T_ACK: return 10;
    default: return -1;
    }
}

/* One frame body (COBS removed): checked, then applied. */
static void handle_body(exo_fw *fw, const uint8_t *body, size_t n, uint64_t now_us) {
    if (n < HEADER_LEN + 4) {
        fw->counters.length++;
        return;
    }
    if (exo_crc32c(body, n - 4) != get32(body + n - 4)) {
        fw->counters.crc++;
        return;
    }
    if (body[0] != EXO_PROTOCOL_VERSION) {
        fw->counters.version++;
        return;
    }
    uint8_t type = body[1];
    uint16_t len = get16(body + 2);
    uint32_t session = get32(body + 4), seq = get32(body + 8);
    if (HEADER_LEN + (size_t)len + 4 != n) {
        fw->counters.length++;
        return;
    }
    if (payload_len(type) != (int)len) {
        fw->counters.payload++;
        return;
    }
    const uint8_t *p = body + HEADER_LEN;
    if (type == T_HELLO) {
        hello(fw, session, seq, get32(p), now_us);
        return;
    }
    if (!admit(fw, session, seq)) return;
    fw->live_at_valid = true;
    fw->live_at_us = now_us;
    uint32_t detail;
    uint8_t result;
    switch (type) {
    case T_CONFIG: {
        exo_config c = {get16(p), (int32_t)get32(p + 2), (int32_t)get32(p + 6), get16(p + 10), get16(p + 12),
                        get16(p + 14)};
        result = config_refusal(fw, &c, &detail);
        if (result != R_DONE) {
            ack(fw, type, seq, result, detail);
            break;
        }
        fw->config = c;
        fw->configured = true;
        fw->config_crc = config_crc(&c);
        vent(fw);
        /* The watchdog runs from an accepted CONFIG on, armed or not. */
        fw->fed_valid = true;
        fw->fed_at_us = now_us;
        uint8_t a[20];
        config_bytes(&c, a);
        put32(a + 16, fw->config_crc);
        send(fw, T_CONFIG_ACK, a, sizeof a);
        break;
    }
    case T_ARM:
        result = arm_refusal(fw, get32(p), &detail);
        if (result == R_DONE) {
            fw->armed = true;
            fw->target = 0;
            fw->applied_mpa_e7 = 0;
            fw->command_valid = false;
        }
        ack(fw, type, seq, result, detail);
        break;
    case T_COMMAND: command(fw, p, now_us); break;
    case T_DISARM:
        vent(fw);
        ack(fw, type, seq, R_DONE, 0);
        break;
    case T_CLOSE:
        ack(fw, type, seq, R_DONE, 0);
        fw->closed_session = fw->session;
        fw->session = 0;
        fw->live_at_valid = false;
        forget_session_state(fw);
        break;
    case T_CLEAR_FAULT: clear_fault(fw, seq, get32(p), now_us); break;
    case T_SELFTEST: self_test(fw, p[0]); break;
    case T_TIME_SYNC: time_sync(fw, get64(p), now_us); break;
    case T_MARK: mark(fw, p); break;
    default: break; /* A device's own messages sent to it: ignored. */
    }
}

/* One byte of a serial stream; a delimiter ends the frame. */
static void receive_byte(exo_fw *fw, uint8_t byte, uint64_t now_us) {
    if (byte != 0) {
        if (fw->rx_len < sizeof fw->rx)
            fw->rx[fw->rx_len++] = byte;
        else
            fw->rx_overflow = true;
        return;
    }
    size_t len = fw->rx_len;
    bool overflow = fw->rx_overflow;
    fw->rx_len = 0;
    fw->rx_overflow = false;
    if (overflow) {
        fw->counters.oversize++;
        return;
    }
    if (len == 0) return;
    uint8_t body[EXO_MAX_BODY];
    int n = exo_cobs_decode(fw->rx, len, body, sizeof body);
    if (n == -1)
        fw->counters.framing++;
    else if (n == -2)
        fw->counters.oversize++;
    else
        handle_body(fw, body, (size_t)n, now_us);
}

void exo_fw_receive(exo_fw *fw, const uint8_t *bytes, size_t n, uint64_t now_us) {
    for (size_t i = 0; i < n; i++) receive_byte(fw, bytes[i], now_us);
}

void exo_fw_receive_datagram(exo_fw *fw, const uint8_t *bytes, size_t n, uint64_t now_us) {
    fw->rx_len = 0;
    fw->rx_overflow = false;
    exo_fw_receive(fw, bytes, n, now_us);
    if (fw->rx_len > 0 || fw->rx_overflow) fw->counters.framing++;
    fw->rx_len = 0;
    fw->rx_overflow = false;
}

/* ---- the tick ---- */

bool exo_fw_watchdog_deadline(const exo_fw *fw, uint64_t *deadline_us) {
    if (!fw->configured || !fw->fed_valid || (fw->faults & EXO_FAULT_WATCHDOG)) return false;
    *deadline_us = fw->fed_at_us + (uint64_t)fw->config.watchdog_ms * 1000u;
    return true;
}

void exo_fw_check_watchdog(exo_fw *fw, uint64_t now_us) {
    uint64_t deadline;
    if (exo_fw_watchdog_deadline(fw, &deadline) && now_us >= deadline)
        latch(fw, EXO_FAULT_WATCHDOG, (uint32_t)((now_us - fw->fed_at_us) / 1000u));
}

/* The set-point for the tick ending at `now_us` (0.1 kPa): the command in force while it
 * lives, approached by at most slew × 20 ms; 0 and vented unless armed, configured and not
 * faulted. */
static uint16_t set_point(exo_fw *fw, uint64_t now_us, bool *vented) {
    *vented = fw->faults != 0 || !fw->configured || !fw->armed;
    if (*vented) {
        fw->applied_mpa_e7 = 0;
        return 0;
    }
    bool live = fw->command_valid && now_us - fw->command_at_us <= (uint64_t)fw->life_ms * 1000u;
    int32_t goal = live ? (int32_t)fw->target * 1000 : 0;
    /* slew kPa/s × 0.02 s = slew × 20 Pa = slew × 200 in 0.1 Pa. */
    int32_t step = (int32_t)fw->config.slew_kpa_s * 200;
    int32_t move = goal - fw->applied_mpa_e7;
    if (move > step) move = step;
    if (move < -step) move = -step;
    fw->applied_mpa_e7 += move;
    return (uint16_t)((fw->applied_mpa_e7 + 500) / 1000);
}

/* The device's own checks of what the sensors read this tick. */
static void check_sensors(exo_fw *fw, uint64_t now_us) {
    if (fw->estop) latch(fw, EXO_FAULT_ESTOP, 0);
    if (fw->configured && config_crc(&fw->config) != fw->config_crc) {
        uint32_t recomputed = config_crc(&fw->config);
        fw->configured = false;
        latch(fw, EXO_FAULT_CONFIG, recomputed);
    }
    if (fw->pressure > pressure_cap(fw) + OVER_PRESSURE_MARGIN) latch(fw, EXO_FAULT_OVER_PRESSURE, fw->pressure);
    if (fw->encoder_error) {
        latch(fw, EXO_FAULT_ENCODER, 0xFFFFFFFFu);
    } else if (fw->last_angle_valid) {
        int32_t jump = fw->angle - fw->last_angle;
        if (jump < 0) jump = -jump;
        if (jump > ENCODER_JUMP_CDEG) latch(fw, EXO_FAULT_ENCODER, (uint32_t)jump);
    }
    fw->last_angle = fw->angle;
    fw->last_angle_valid = true;
    if (fw->armed && fw->configured && !inside_rom(fw, fw->angle))
        latch(fw, EXO_FAULT_RANGE_OF_MOTION, (uint32_t)fw->angle);
    if (fw->armed && fw->applied_mpa_e7 - (int32_t)fw->pressure * 1000 > SUPPLY_SHORTFALL * 1000) {
        if (!fw->short_since_valid) {
            fw->short_since_valid = true;
            fw->short_since_us = now_us;
        }
        if (now_us - fw->short_since_us >= SUPPLY_US) latch(fw, EXO_FAULT_SUPPLY, fw->pressure);
    } else {
        fw->short_since_valid = false;
    }
}

static uint16_t status(const exo_fw *fw) {
    uint16_t s = 0;
    if (fw->configured) s |= EXO_STATUS_CONFIGURED | EXO_STATUS_WATCHDOG_ENABLED;
    if (fw->armed) s |= EXO_STATUS_ARMED;
    if (fw->faults != 0 || !fw->armed) s |= EXO_STATUS_VENTED;
    if (fw->faults != 0) s |= EXO_STATUS_FAULT_LATCHED;
    if (fw->estop) s |= EXO_STATUS_ESTOP;
    if (fw->clamped) s |= EXO_STATUS_CLAMPED;
    if (fw->trial_running) s |= EXO_STATUS_TRIAL_RUNNING;
    return s;
}

void exo_fw_tick(exo_fw *fw, uint64_t now_us) {
    exo_fw_check_watchdog(fw, now_us);
    bool vented;
    uint16_t sp = set_point(fw, now_us, &vented);
    exo_sensors s;
    memset(&s, 0, sizeof s);
    fw->board.tick(fw->board.ctx, sp, vented, &s);
    fw->pressure = s.pressure;
    fw->angle = s.angle_cdeg;
    fw->estop = s.estop;
    fw->encoder_error = s.encoder_error;
    fw->trial_running = s.trial_running;
    check_sensors(fw, now_us);

    uint8_t p[74];
    uint8_t n = s.emg_count < EXO_BATCH_SAMPLES ? s.emg_count : EXO_BATCH_SAMPLES;
    memset(p, 0, sizeof p);
    put32(p, fw->sample_counter);
    put64(p + 4, now_us);
    for (int k = 0; k < n; k++) {
        put32(p + 12 + 4 * k, (uint32_t)s.emg_biceps_nv[k]);
        put32(p + 32 + 4 * k, (uint32_t)s.emg_triceps_nv[k]);
    }
    put32(p + 52, (uint32_t)s.angle_cdeg);
    put32(p + 56, (uint32_t)s.velocity_cdeg_s);
    put16(p + 60, s.pressure);
    put16(p + 62, sp);
    put32(p + 64, fw->last_cmd_id);
    put16(p + 68, status(fw));
    put32(p + 70, fw->faults);
    fw->sample_counter += n;
    if (!s.trial_running) {
        /* The last 0.5 s at rest, for the self-test. */
        for (int k = 0; k < n; k++) {
            fw->rest_emg[0][fw->rest_next] = s.emg_biceps_nv[k];
            fw->rest_emg[1][fw->rest_next] = s.emg_triceps_nv[k];
            fw->rest_next = (uint8_t)((fw->rest_next + 1) % 125);
            if (fw->rest_count < 125) fw->rest_count++;
        }
    }
    send(fw, T_SENSOR_BATCH, p, sizeof p);
}

void exo_fw_boot(exo_fw *fw, const exo_board *board, uint32_t boot_id, uint32_t device_id, uint16_t hw_p_cap,
                 uint32_t fw_hash, uint32_t reset_before) {
    memset(fw, 0, sizeof *fw);
    fw->board = *board;
    fw->boot_id = boot_id;
    fw->device_id = device_id;
    fw->hw_p_cap = hw_p_cap;
    fw->fw_hash = fw_hash;
    fw->nonce_state = (uint64_t)boot_id << 32 | device_id | 1u;
    uint8_t p[8];
    put32(p, boot_id);
    put32(p + 4, fw_hash);
    send(fw, T_BOOT, p, sizeof p);
    if (reset_before != 0) latch(fw, EXO_FAULT_RESET, reset_before);
}
