/*
 * The exoskeleton's device firmware, protocol version 2: a portable core.
 *
 * The core implements every rule of the book's wire-protocol reference (framing, sessions,
 * the acceptance of frames, the watchdog, a command's life, the host-time check, the cap,
 * the slew, the range of motion and the latched faults) and touches no hardware: a board
 * gives it bytes from the host, calls its tick every 20 ms, and supplies three functions
 * (`exo_board`): send bytes to the host, drive the valve and read the sensors, forward a
 * session mark. `pc_board.c` is one such board, a simulated plant behind a pseudo-terminal,
 * that `mtpilco exo conformance` checks; a lab's board replaces it.
 *
 * C99, no allocation, no floating point, no library beyond <stdint.h>, <stdbool.h> and
 * <stddef.h>: it fits a small microcontroller. Not reentrant: call it from one context
 * (the main loop, or the tick's interrupt with reception queued to it).
 */
#ifndef EXO_FW_H
#define EXO_FW_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define EXO_PROTOCOL_VERSION 2
/* The control tick and the sensor batch's period (µs). */
#define EXO_TICK_US 20000u
/* EMG samples per channel in one batch (20 ms at 250 Hz). */
#define EXO_BATCH_SAMPLES 5
/* The largest frame body and the largest frame on the wire, with its delimiter. */
#define EXO_MAX_BODY 256
#define EXO_MAX_WIRE 259

/* Fault bits (the `faults` field of every batch). */
#define EXO_FAULT_WATCHDOG (1u << 0)
#define EXO_FAULT_ESTOP (1u << 1)
#define EXO_FAULT_OVER_PRESSURE (1u << 2)
#define EXO_FAULT_ENCODER (1u << 3)
#define EXO_FAULT_RANGE_OF_MOTION (1u << 4)
#define EXO_FAULT_SUPPLY (1u << 5)
#define EXO_FAULT_RESET (1u << 6)
#define EXO_FAULT_CONFIG (1u << 7)

/* Status bits. */
#define EXO_STATUS_CONFIGURED (1u << 0)
#define EXO_STATUS_ARMED (1u << 1)
#define EXO_STATUS_VENTED (1u << 2)
#define EXO_STATUS_FAULT_LATCHED (1u << 3)
#define EXO_STATUS_ESTOP (1u << 4)
#define EXO_STATUS_CLAMPED (1u << 5)
#define EXO_STATUS_WATCHDOG_ENABLED (1u << 6)
#define EXO_STATUS_TRIAL_RUNNING (1u << 7)

/* What the sensors read over one tick. Units are the wire's. */
typedef struct {
    int32_t angle_cdeg;        /* joint angle, 0.01° */
    int32_t velocity_cdeg_s;   /* angular velocity, 0.01°/s */
    uint16_t pressure;         /* the muscle's measured pressure, 0.1 kPa */
    uint8_t emg_count;         /* EMG samples this tick, per channel (at most 5) */
    int32_t emg_biceps_nv[EXO_BATCH_SAMPLES];
    int32_t emg_triceps_nv[EXO_BATCH_SAMPLES];
    bool estop;                /* the E-stop is pressed */
    bool encoder_error;        /* the encoder reports an error (magnet lost, parity) */
    bool trial_running;        /* a trial or a recording is running (status bit 7) */
} exo_sensors;

/* A session mark from the host (MARK). */
typedef struct {
    uint8_t kind; /* 1 trial start, 2 trial end, 3 MVC recording */
    uint32_t trial;
    uint16_t steps;
    uint16_t load_g;
    uint32_t amplitude_urad;
    uint64_t noise_seed;
} exo_mark;

/* What the core needs of the board. `ctx` is handed back to every call. */
typedef struct {
    void *ctx;
    /* Bytes for the host: whole frames, delimiters included. Must not block for long. */
    void (*send)(void *ctx, const uint8_t *bytes, size_t n);
    /* Once per tick: drive the valve toward `set_point` (0.1 kPa), or open it to atmosphere
     * when `vent`, then report what the sensors read over the tick. */
    void (*tick)(void *ctx, uint16_t set_point, bool vent, exo_sensors *out);
    /* A MARK (may be NULL: a firmware may ignore marks). */
    void (*mark)(void *ctx, const exo_mark *mark);
} exo_board;

typedef struct {
    uint16_t p_cap;  /* 0.1 kPa */
    int32_t rom_min; /* 0.01° */
    int32_t rom_max;
    uint16_t watchdog_ms;
    uint16_t ttl_ms;
    uint16_t slew_kpa_s;
} exo_config;

/* Frames refused, by reason, and accepted (for a board's log or a debugger). */
typedef struct {
    uint32_t accepted, crc, version, length, payload, framing, oversize;
    uint32_t stale_session, duplicate_or_old, gaps, hello_refused, command_refused;
} exo_counters;

/* The firmware's whole state; treat as opaque. */
typedef struct {
    exo_board board;
    uint32_t boot_id, device_id, fw_hash;
    uint16_t hw_p_cap;
    /* The frame being received. */
    uint8_t rx[EXO_MAX_WIRE - 1];
    size_t rx_len;
    bool rx_overflow;
    /* The session (0: none), the HELLOs taken since boot, the last accepted sequence number
     * and when a frame of the session was last accepted. */
    uint32_t session, hellos, last_seq, tx_seq;
    uint32_t closed_session; /* the one CLOSE ended, never chosen next */
    bool live_at_valid;
    uint64_t live_at_us;
    uint64_t nonce_state;
    bool configured;
    exo_config config;
    uint32_t config_crc;
    bool armed;
    uint32_t faults;
    /* The watchdog's last feed, the command in force and its life. */
    bool fed_valid;
    uint64_t fed_at_us;
    bool command_valid;
    uint64_t command_at_us;
    uint16_t target, life_ms;
    uint32_t last_cmd_id;
    bool clamped;
    /* The applied set-point in 0.1 Pa (a thousandth of the wire's unit), so that a slow slew
     * moves it by whole units. */
    int32_t applied_mpa_e7;
    /* The device clock less host time, over the last TIME_SYNCs. */
    int64_t sync_offsets[8];
    uint8_t sync_count, sync_next;
    /* What the sensors last read. */
    uint16_t pressure;
    int32_t angle;
    bool estop, encoder_error, trial_running;
    bool last_angle_valid;
    int32_t last_angle;
    bool short_since_valid;
    uint64_t short_since_us;
    uint32_t sample_counter;
    /* The last 0.5 s of EMG at rest, for the self-test. */
    int32_t rest_emg[2][125];
    uint8_t rest_count, rest_next;
    exo_counters counters;
} exo_fw;

/*
 * Boots the firmware: vented, unconfigured, sends BOOT. `boot_id` must differ at every boot
 * and never be 0 (a counter in non-volatile memory, or a hardware random number, with its low
 * bit set). `reset_before` is the
 * previous boot's id when this boot follows a reset other than power-on (a brown-out, the
 * chip's own watchdog), 0 after a power-on: RESET is then latched.
 */
void exo_fw_boot(exo_fw *fw, const exo_board *board, uint32_t boot_id, uint32_t device_id, uint16_t hw_p_cap,
                 uint32_t fw_hash, uint32_t reset_before);

/* Bytes from a serial link, received at device time `now_us` (a frame may come in pieces). */
void exo_fw_receive(exo_fw *fw, const uint8_t *bytes, size_t n, uint64_t now_us);

/* One UDP datagram: whole frames only; a frame unfinished at its end is dropped and counted.
 * Binding the session to its peer is the board's (see `exo_fw_session_live`). */
void exo_fw_receive_datagram(exo_fw *fw, const uint8_t *bytes, size_t n, uint64_t now_us);

/* The 20 ms tick ending at `now_us`: watchdog, set-point, valve and sensors, the device's
 * checks, and the sensor batch. */
void exo_fw_tick(exo_fw *fw, uint64_t now_us);

/* Fires the watchdog if its time has come; call it between ticks as often as the board can
 * (at least every millisecond) so the vent is not a tick late. */
void exo_fw_check_watchdog(exo_fw *fw, uint64_t now_us);

/* When the watchdog fires if no command comes first (true, and *deadline_us), or false when
 * it is not running. A board sleeps until the earlier of this and its next tick. */
bool exo_fw_watchdog_deadline(const exo_fw *fw, uint64_t *deadline_us);

/* Whether a session is live at `now_us` (a frame of it accepted within 500 ms). */
bool exo_fw_session_live(const exo_fw *fw, uint64_t now_us);

/* CRC-32C (Castagnoli, reflected 0x82F63B78, init and final XOR 0xFFFFFFFF). */
uint32_t exo_crc32c(const uint8_t *bytes, size_t n);

/* COBS: encodes `n` bytes into `out` (room for n + n/254 + 1), returns the length written. */
size_t exo_cobs_encode(const uint8_t *body, size_t n, uint8_t *out);
/* Decodes a frame without its delimiter into `out` (room for `cap`); -1 if malformed, -2 if
 * longer than `cap`, else the body's length. */
int exo_cobs_decode(const uint8_t *frame, size_t n, uint8_t *out, size_t cap);

#endif
