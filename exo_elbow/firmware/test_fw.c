/*
 * The core's own tests, for what a link cannot show: the CRC's check value, COBS on the
 * edge cases, a frame fed one byte at a time, and the configuration's integrity check (a
 * corrupted configuration cannot be made from outside, so the conformance suite leaves that
 * rule to this test).
 *
 *   cc -std=c99 -O2 -Wall -Wextra -o test-fw exo_fw.c test_fw.c && ./test-fw
 */
#include "exo_fw.h"

#include <stdio.h>
#include <string.h>

static int failures;
#define CHECK(cond)                                                                                                 \
    do {                                                                                                            \
        if (!(cond)) {                                                                                              \
            printf("FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);                                                  \
            failures++;                                                                                             \
        }                                                                                                           \
    } while (0)

/* A board that keeps what the core sends and reads a forearm at rest. */
static uint8_t sent[65536];
static size_t sent_len;
static void capture(void *ctx, const uint8_t *bytes, size_t n) {
    (void)ctx;
    if (sent_len + n <= sizeof sent) {
        memcpy(sent + sent_len, bytes, n);
        sent_len += n;
    }
}
static void at_rest(void *ctx, uint16_t set_point, bool vent, exo_sensors *out) {
    (void)ctx;
    out->angle_cdeg = 1000;
    out->pressure = vent ? 0 : set_point;
    out->emg_count = EXO_BATCH_SAMPLES;
}

/* The bodies of the frames sent so far, one after another: how many, and the type and
 * payload of the last of a type. */
static int frames_of(uint8_t type, uint8_t payload[EXO_MAX_BODY]) {
    int count = 0;
    size_t begin = 0;
    for (size_t i = 0; i < sent_len; i++) {
        if (sent[i] != 0) continue;
        uint8_t body[EXO_MAX_BODY];
        int n = exo_cobs_decode(sent + begin, i - begin, body, sizeof body);
        begin = i + 1;
        if (n >= 16 && body[1] == type) {
            count++;
            memcpy(payload, body + 12, (size_t)n - 16);
        }
    }
    return count;
}

static size_t frame(uint8_t type, uint32_t session, uint32_t seq, const uint8_t *payload, uint16_t len,
                    uint8_t *wire) {
    uint8_t body[EXO_MAX_BODY] = {EXO_PROTOCOL_VERSION, type, (uint8_t)len, (uint8_t)(len >> 8)};
    for (int i = 0; i < 4; i++) {
        body[4 + i] = (uint8_t)(session >> 8 * i);
        body[8 + i] = (uint8_t)(seq >> 8 * i);
    }
    memcpy(body + 12, payload, len);
    uint32_t crc = exo_crc32c(body, 12u + len);
    for (int i = 0; i < 4; i++) body[12 + len + i] = (uint8_t)(crc >> 8 * i);
    size_t n = exo_cobs_encode(body, 16u + len, wire);
    wire[n] = 0;
    return n + 1;
}

static uint32_t le32(const uint8_t *p) { return (uint32_t)p[0] | p[1] << 8 | p[2] << 16 | (uint32_t)p[3] << 24; }

static void test_crc(void) {
    CHECK(exo_crc32c((const uint8_t *)"123456789", 9) == 0xE3069283u);
    CHECK(exo_crc32c(NULL, 0) == 0);
}

static void test_cobs(void) {
    size_t lengths[] = {0, 1, 253, 254, 255, 256};
    for (int fill = 0; fill < 3; fill++)
        for (size_t k = 0; k < sizeof lengths / sizeof *lengths; k++) {
            uint8_t body[256], wire[260], back[256];
            size_t n = lengths[k];
            for (size_t i = 0; i < n; i++) body[i] = fill == 0 ? 0 : fill == 1 ? 0x11 : (uint8_t)(i * 7);
            size_t w = exo_cobs_encode(body, n, wire);
            CHECK(w <= n + n / 254 + 1);
            CHECK(memchr(wire, 0, w) == NULL);
            CHECK(exo_cobs_decode(wire, w, back, sizeof back) == (int)n);
            CHECK(memcmp(body, back, n) == 0);
            if (n > 1) CHECK(exo_cobs_decode(wire, w, back, n - 1) == -2);
        }
    uint8_t broken[] = {0x05, 0x11, 0x22};
    uint8_t out[8];
    CHECK(exo_cobs_decode(broken, sizeof broken, out, sizeof out) == -1);
}

/* A HELLO fed one byte at a time is answered; then CONFIG, and a corrupted configuration is
 * dropped with CONFIG latched at the next tick. */
static void test_session_and_config_integrity(void) {
    static exo_fw fw;
    exo_board board = {NULL, capture, at_rest, NULL};
    sent_len = 0;
    exo_fw_boot(&fw, &board, 0x1234567u, 7, 8000, 0xABCDu, 0);
    uint8_t wire[EXO_MAX_WIRE], payload[EXO_MAX_BODY];
    CHECK(frames_of(0x81, payload) == 1 && le32(payload) == 0x1234567u);

    uint8_t nonce[4] = {1, 2, 3, 4};
    size_t n = frame(0x01, 0, 100, nonce, 4, wire);
    for (size_t i = 0; i < n; i++) exo_fw_receive(&fw, wire + i, 1, 1000);
    CHECK(frames_of(0x82, payload) == 1);
    uint32_t session = le32(payload + 20);
    CHECK(session != 0 && session == fw.session);

    uint8_t config[16] = {0xB8, 0x0B, 0x24, 0xFA, 0xFF, 0xFF, 0x98, 0x3A, 0, 0, 100, 0, 60, 0, 0xE8, 0xFD};
    n = frame(0x02, session, 101, config, 16, wire);
    exo_fw_receive(&fw, wire, n, 2000);
    CHECK(frames_of(0x83, payload) == 1 && memcmp(payload, config, 16) == 0);
    CHECK(le32(payload + 16) == exo_crc32c(config, 16));
    /* The same CONFIG again is an old frame: refused, not answered. */
    exo_fw_receive(&fw, wire, n, 3000);
    CHECK(frames_of(0x83, payload) == 1 && fw.counters.duplicate_or_old == 1);

    exo_fw_tick(&fw, 20000);
    CHECK(fw.faults == 0);
    fw.config.slew_kpa_s ^= 1; /* a memory fault */
    exo_fw_tick(&fw, 40000);
    CHECK(fw.faults == EXO_FAULT_CONFIG && !fw.configured);
    CHECK(frames_of(0x85, payload) == 1 && le32(payload) == EXO_FAULT_CONFIG);
    CHECK(frames_of(0x84, payload) == 2 && le32(payload + 70) == EXO_FAULT_CONFIG);
}

int main(void) {
    test_crc();
    test_cobs();
    test_session_and_config_integrity();
    printf("%s\n", failures ? "firmware core tests FAILED" : "firmware core tests passed");
    return failures != 0;
}
