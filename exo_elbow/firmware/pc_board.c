/*
 * The firmware core on a PC (Linux): the board's three functions over a pseudo-terminal (the
 * serial code path) or a UDP socket, in real time, around a simulated plant, so that the core
 * can be held to `mtpilco exo conformance` before it goes on a chip.
 *
 *   cc -std=c99 -O2 -Wall -Wextra -o exo-fw-pc exo_fw.c pc_board.c -lm
 *   ./exo-fw-pc [--udp 127.0.0.1:PORT] [--seconds S]
 *
 * It prints one line, where a host connects (`/dev/pts/N` or `udp:ADDR:PORT`), and then logs
 * its events (session, armed, faults) on standard error with their time. Standard input is
 * the operator's hands, one command a line: `estop on|off`, `encoder on|off` (unplugged),
 * `supply off|on` (the supply valve), `overpressure on|off` (the regulator bypassed), `lift
 * on|off` (the forearm raised 25° above rest), `reset` (a reset other than power-on).
 *
 * The plant is a stand-in to exercise the rules, not a model of a wearer (the project's
 * emulator has that): the pressure follows the valve with a 50 ms lag (30 ms venting), the
 * forearm rests at 10° and on a trial's MARK flexes by the trial's amplitude and back along a
 * raised cosine lasting the trial (at least 1 s), and the EMG is noise whose amplitude grows
 * with the torque the biceps must add to the muscle's to hold the load.
 */
#define _GNU_SOURCE
#include "exo_fw.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

/* The muscle's rating: the largest pressure the hardware takes (0.1 kPa; 0.8 MPa). */
#define HW_P_CAP 8000
#define REST_CDEG 1000.0
#define LIFT_CDEG 2500.0
#define PI 3.14159265358979323846

/* What the operator's hands and the simulated forearm are doing. */
typedef struct {
    bool estop, encoder_unplugged, supply_closed, overpressure, lifted;
    double pressure;      /* 0.1 kPa */
    double angle, offset; /* 0.01°; offset: the lift, approached smoothly */
    double last_angle;
    /* A trial's flexion: from when (µs), how long, how far (0.01°); a return to rest. */
    bool trial;
    uint64_t trial_at_us, trial_us;
    double amplitude, load_kg;
    bool returning;
    double return_from;
    uint64_t return_at_us;
    uint64_t mvc_until_us;
    uint64_t now_us;
    uint64_t rng;
} plant;

/* The link to the host. */
typedef struct {
    int fd;
    bool udp, host_absent;
    bool peer_valid;
    struct sockaddr_in peer;
    uint32_t foreign;
} host_link;

/* The board's context: the link for what the core sends, the plant for its ticks and marks. */
typedef struct {
    host_link link;
    plant plant;
} pc;

static pc the_pc;
static host_link *const the_link = &the_pc.link;
static plant *const the_plant = &the_pc.plant;
static exo_fw fw;
static volatile sig_atomic_t stop;
static struct timespec start;

static uint64_t now_us(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    int64_t us = (int64_t)(t.tv_sec - start.tv_sec) * 1000000 + (t.tv_nsec - start.tv_nsec) / 1000;
    return (uint64_t)us;
}

static double gaussian(uint64_t *s) {
    /* Box–Muller on xorshift64. */
    double u[2];
    for (int i = 0; i < 2; i++) {
        *s ^= *s << 13;
        *s ^= *s >> 7;
        *s ^= *s << 17;
        u[i] = ((double)(*s >> 11) + 0.5) / 9007199254740992.0;
    }
    return sqrt(-2.0 * log(u[0])) * cos(2.0 * PI * u[1]);
}

/* ---- the board's functions ---- */

static void board_send(void *ctx, const uint8_t *bytes, size_t n) {
    host_link *l = &((pc *)ctx)->link;
    if (l->udp) {
        if (l->peer_valid) sendto(l->fd, bytes, n, MSG_DONTWAIT, (struct sockaddr *)&l->peer, sizeof l->peer);
        return;
    }
    /* No host has the terminal open: a device sends into the void. A full buffer drops the
     * frame (the host counts the gap). */
    if (l->host_absent) return;
    if (write(l->fd, bytes, n) < 0 && errno != EAGAIN && errno != EIO) perror("write");
}

static void board_tick(void *ctx, uint16_t set_point, bool vented, exo_sensors *out) {
    plant *p = &((pc *)ctx)->plant;
    uint64_t t = p->now_us;
    double dt = EXO_TICK_US * 1e-6;
    /* The valve: a first-order fill toward the set-point, a faster vent; an E-stop cuts the
     * valve's power (it vents), a closed supply lets the muscle only empty. */
    double goal = (vented || p->estop || p->supply_closed) ? 0.0 : set_point;
    double tau = goal < p->pressure ? 0.03 : 0.05;
    p->pressure += (goal - p->pressure) * (1.0 - exp(-dt / tau));

    /* The forearm. */
    double flex = 0.0;
    if (p->trial) {
        double phase = (double)(t - p->trial_at_us) / (double)p->trial_us;
        if (phase >= 1.0) {
            p->trial = false;
        } else {
            flex = p->amplitude * 0.5 * (1.0 - cos(2.0 * PI * phase));
        }
    } else if (p->returning) {
        double phase = (double)(t - p->return_at_us) / 1e6;
        if (phase >= 1.0)
            p->returning = false;
        else
            flex = p->return_from * 0.5 * (1.0 + cos(PI * phase));
    }
    double lift = p->lifted ? LIFT_CDEG : 0.0;
    p->offset += (lift - p->offset) * (1.0 - exp(-dt / 0.15));
    p->angle = REST_CDEG + p->offset + flex;

    /* Torques (N·m): gravity on the forearm (1.6 kg at 0.15 m) and the load (at 0.3 m), the
     * muscle's 20 N·m per MPa; the biceps adds what is missing, the triceps what is too much. */
    double theta = p->angle / 100.0 * PI / 180.0;
    double gravity = 9.81 * (1.6 * 0.15 + p->load_kg * 0.3) * sin(theta + 0.35);
    double pam = 20.0 * p->pressure * 1e-4;
    double biceps = gravity > pam ? (gravity - pam) / 30.0 : 0.0;
    double triceps = pam > gravity ? (pam - gravity) / 30.0 : 0.0;
    bool mvc = t < p->mvc_until_us;
    if (mvc) {
        /* 3 s of maximal biceps, then 3 s of maximal triceps. */
        bool first = p->mvc_until_us - t > 3000000u;
        biceps = first ? 1.0 : 0.05;
        triceps = first ? 0.05 : 1.0;
    }
    out->emg_count = EXO_BATCH_SAMPLES;
    for (int k = 0; k < EXO_BATCH_SAMPLES; k++) {
        /* 5 µV of noise at rest, up to 0.5 mV at full activation. */
        out->emg_biceps_nv[k] = (int32_t)(gaussian(&p->rng) * (5000.0 + 500000.0 * fmin(biceps, 1.0)));
        out->emg_triceps_nv[k] = (int32_t)(gaussian(&p->rng) * (5000.0 + 500000.0 * fmin(triceps, 1.0)));
    }
    double measured = p->overpressure ? HW_P_CAP + 1000.0 : p->pressure + 5.0 * gaussian(&p->rng);
    out->pressure = (uint16_t)fmax(0.0, fmin(65535.0, round(measured)));
    out->angle_cdeg = (int32_t)round(p->angle);
    out->velocity_cdeg_s = (int32_t)round((p->angle - p->last_angle) / dt);
    p->last_angle = p->angle;
    out->estop = p->estop;
    out->encoder_error = p->encoder_unplugged;
    out->trial_running = p->trial || mvc;
}

static void board_mark(void *ctx, const exo_mark *m) {
    plant *p = &((pc *)ctx)->plant;
    double flex = p->angle - REST_CDEG - p->offset;
    if (m->kind == 1) {
        p->trial = true;
        p->returning = false;
        p->trial_at_us = p->now_us;
        uint64_t us = (uint64_t)m->steps * EXO_TICK_US;
        p->trial_us = us < 1000000u ? 1000000u : us;
        p->amplitude = m->amplitude_urad * 1e-6 * 180.0 / PI * 100.0;
        p->load_kg = m->load_g * 1e-3;
    } else if (m->kind == 2 && p->trial) {
        p->trial = false;
        p->returning = true;
        p->return_from = flex;
        p->return_at_us = p->now_us;
    } else if (m->kind == 3) {
        p->mvc_until_us = p->now_us + 6000000u;
    }
    fprintf(stderr, "t=%.4f mark %u trial %u\n", p->now_us * 1e-6, m->kind, m->trial);
}

/* ---- the host link ---- */

static int open_pty(char *path, size_t cap) {
    int fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (fd < 0 || grantpt(fd) || unlockpt(fd)) return -1;
    const char *name = ptsname(fd);
    if (!name) return -1;
    snprintf(path, cap, "%s", name);
    /* Raw, so that no line discipline echoes or translates the frames' bytes. */
    int slave = open(name, O_RDWR | O_NOCTTY);
    if (slave < 0) return -1;
    struct termios t;
    if (tcgetattr(slave, &t)) return -1;
    t.c_iflag &= ~(unsigned)(IGNBRK | BRKINT | PARMRK | ISTRIP | INLCR | IGNCR | ICRNL | IXON);
    t.c_oflag &= ~(unsigned)OPOST;
    t.c_lflag &= ~(unsigned)(ECHO | ECHONL | ICANON | ISIG | IEXTEN);
    t.c_cflag &= ~(unsigned)(CSIZE | PARENB);
    t.c_cflag |= CS8;
    t.c_cc[VMIN] = 1;
    t.c_cc[VTIME] = 0;
    if (tcsetattr(slave, TCSANOW, &t)) return -1;
    close(slave);
    fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK);
    return fd;
}

static int open_udp(const char *spec, char *shown, size_t cap) {
    char host[64];
    const char *colon = strrchr(spec, ':');
    if (!colon || (size_t)(colon - spec) >= sizeof host) return -1;
    memcpy(host, spec, (size_t)(colon - spec));
    host[colon - spec] = 0;
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)atoi(colon + 1));
    if (inet_pton(AF_INET, host, &a.sin_addr) != 1) return -1;
    int fd = socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    if (fd < 0 || bind(fd, (struct sockaddr *)&a, sizeof a)) return -1;
    socklen_t len = sizeof a;
    getsockname(fd, (struct sockaddr *)&a, &len);
    snprintf(shown, cap, "udp:%s:%u", host, ntohs(a.sin_port));
    return fd;
}

/* Hands what arrived to the core: over UDP only the live session's peer is heard, and the
 * peer whose HELLO opened a session becomes the session's. */
static void deliver(const uint8_t *bytes, size_t n, const struct sockaddr_in *from, uint64_t at_us) {
    if (!the_link->udp) {
        exo_fw_receive(&fw, bytes, n, at_us);
        return;
    }
    bool same = the_link->peer_valid && from->sin_addr.s_addr == the_link->peer.sin_addr.s_addr &&
                from->sin_port == the_link->peer.sin_port;
    if (the_link->peer_valid && !same && exo_fw_session_live(&fw, at_us)) {
        the_link->foreign++;
        return;
    }
    uint32_t before = fw.session;
    exo_fw_receive_datagram(&fw, bytes, n, at_us);
    if (fw.session != 0 && fw.session != before) {
        the_link->peer = *from;
        the_link->peer_valid = true;
    }
}

/* ---- the operator ---- */

static void boot(uint32_t reset_before);

static void operator_line(char *line) {
    char what[32] = "", how[8] = "";
    if (sscanf(line, "%31s %7s", what, how) < 1) return;
    bool on = strcmp(how, "on") == 0;
    if (strcmp(what, "estop") == 0)
        the_plant->estop = on;
    else if (strcmp(what, "encoder") == 0)
        the_plant->encoder_unplugged = on;
    else if (strcmp(what, "supply") == 0)
        the_plant->supply_closed = strcmp(how, "off") == 0;
    else if (strcmp(what, "overpressure") == 0)
        the_plant->overpressure = on;
    else if (strcmp(what, "lift") == 0)
        the_plant->lifted = on;
    else if (strcmp(what, "reset") == 0)
        boot(fw.boot_id);
    else {
        fprintf(stderr, "unknown operator command: %s", line);
        return;
    }
    fprintf(stderr, "t=%.4f operator: %s", now_us() * 1e-6, line);
}

/* Reads the operator's lines; false once standard input has ended. */
static bool read_operator(void) {
    static char buf[256];
    static size_t len;
    ssize_t n = read(0, buf + len, sizeof buf - 1 - len);
    if (n == 0) return false;
    if (n < 0) return errno == EAGAIN || errno == EINTR;
    len += (size_t)n;
    char *nl;
    while ((nl = memchr(buf, '\n', len))) {
        size_t line = (size_t)(nl - buf) + 1;
        char one[256];
        memcpy(one, buf, line);
        one[line] = 0;
        operator_line(one);
        memmove(buf, buf + line, len - line);
        len -= line;
    }
    if (len == sizeof buf - 1) len = 0;
    return true;
}

/* ---- the main loop ---- */

static uint32_t fresh_boot_id(void) {
    uint32_t id = 0;
    int fd = open("/dev/urandom", O_RDONLY);
    if (fd >= 0) {
        if (read(fd, &id, sizeof id) != sizeof id) id = 0;
        close(fd);
    }
    return (id ^ (uint32_t)time(NULL)) | 1u;
}

static void boot(uint32_t reset_before) {
    static const char identity[] = "mtpilco firmware skeleton, protocol v2, pc board";
    exo_board board = {&the_pc, board_send, board_tick, board_mark};
    exo_fw_boot(&fw, &board, fresh_boot_id(), 0x00C0FFEEu,
                HW_P_CAP, exo_crc32c((const uint8_t *)identity, sizeof identity - 1), reset_before);
    fprintf(stderr, "t=%.4f boot %08x: vented%s\n", now_us() * 1e-6, fw.boot_id,
            reset_before ? ", RESET latched" : "");
}

static void on_signal(int s) {
    (void)s;
    stop = 1;
}

static void log_changes(void) {
    static uint32_t session, faults;
    static bool armed;
    double t = now_us() * 1e-6;
    if (fw.session != session) fprintf(stderr, "t=%.4f session %08x\n", t, fw.session);
    if (fw.armed != armed) fprintf(stderr, "t=%.4f %s\n", t, fw.armed ? "armed" : "disarmed");
    if (fw.faults != faults) fprintf(stderr, "t=%.4f faults 0x%02x\n", t, fw.faults);
    session = fw.session;
    faults = fw.faults;
    armed = fw.armed;
}

int main(int argc, char **argv) {
    const char *udp = NULL;
    double seconds = -1;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--udp") == 0 && i + 1 < argc)
            udp = argv[++i];
        else if (strcmp(argv[i], "--seconds") == 0 && i + 1 < argc)
            seconds = atof(argv[++i]);
        else {
            fprintf(stderr, "usage: %s [--udp ADDR:PORT] [--seconds S]\n", argv[0]);
            return 2;
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &start);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    char where[128];
    the_link->udp = udp != NULL;
    the_link->fd = udp ? open_udp(udp, where, sizeof where) : open_pty(where, sizeof where);
    if (the_link->fd < 0) {
        perror(udp ? "binding the UDP socket" : "creating the pseudo-terminal");
        return 1;
    }
    fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
    the_plant->rng = 0x9E3779B97F4A7C15ULL;
    the_plant->angle = the_plant->last_angle = REST_CDEG;
    the_plant->now_us = now_us();
    boot(0);
    printf("%s\n", where);
    fflush(stdout);

    uint64_t next_tick = now_us() + EXO_TICK_US;
    bool stdin_open = true;
    while (!stop && (seconds < 0 || now_us() < (uint64_t)(seconds * 1e6))) {
        uint64_t wake = next_tick, deadline;
        if (exo_fw_watchdog_deadline(&fw, &deadline) && deadline < wake) wake = deadline;
        uint64_t t = now_us();
        struct timespec timeout = {0, 0};
        if (wake > t) timeout.tv_nsec = (long)(wake - t) * 1000;
        struct pollfd fds[2] = {{the_link->fd, POLLIN, 0}, {0, POLLIN, 0}};
        int nfds = stdin_open ? 2 : 1;
        if (the_link->host_absent) {
            /* The pty's master reports a hang-up while no host has it open: look again at the
             * next wake-up. */
            fds[0].fd = -1;
        }
        if (ppoll(fds, (nfds_t)nfds, &timeout, NULL) < 0 && errno != EINTR) {
            perror("ppoll");
            return 1;
        }
        uint64_t read_at = now_us();
        /* Woken late: bytes already waiting came before the event that was due, as a UART
         * would have taken them. */
        uint64_t at = read_at > wake + 1000u ? wake : read_at;
        if (the_link->host_absent) {
            struct pollfd probe = {the_link->fd, POLLIN, 0};
            poll(&probe, 1, 0);
            the_link->host_absent = (probe.revents & POLLHUP) && !(probe.revents & POLLIN);
        } else if (fds[0].revents & POLLHUP && !(fds[0].revents & POLLIN)) {
            the_link->host_absent = true;
        }
        if (fds[0].revents & POLLIN) {
            uint8_t buf[2048];
            struct sockaddr_in from;
            socklen_t len = sizeof from;
            ssize_t n = the_link->udp ? recvfrom(the_link->fd, buf, sizeof buf, 0, (struct sockaddr *)&from, &len)
                                     : read(the_link->fd, buf, sizeof buf);
            if (n > 0) {
                the_plant->now_us = at;
                deliver(buf, (size_t)n, &from, at);
            }
        }
        if (stdin_open && fds[1].revents & (POLLIN | POLLHUP | POLLERR)) stdin_open = read_operator();
        t = now_us();
        the_plant->now_us = t;
        exo_fw_check_watchdog(&fw, t);
        if (t >= next_tick) {
            exo_fw_tick(&fw, t);
            next_tick += EXO_TICK_US;
            if (t >= next_tick) next_tick = t + EXO_TICK_US;
        }
        log_changes();
    }
    /* Leaving: the valve vented, whatever was in force. */
    exo_sensors s;
    board_tick(&the_pc, 0, true, &s);
    fprintf(stderr, "t=%.4f stopped, vented; frames accepted %u, refused: crc %u, version %u, length %u, "
                    "payload %u, framing %u, oversize %u, stale session %u, duplicate or old %u, HELLO %u, "
                    "COMMAND %u, foreign peer %u\n",
            now_us() * 1e-6, fw.counters.accepted, fw.counters.crc, fw.counters.version, fw.counters.length,
            fw.counters.payload, fw.counters.framing, fw.counters.oversize, fw.counters.stale_session,
            fw.counters.duplicate_or_old, fw.counters.hello_refused, fw.counters.command_refused,
            the_link->foreign);
    return 0;
}
