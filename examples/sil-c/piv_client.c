/*
 * piv_client.c: a remote controller for `maglev serve`, in C99 + POSIX sockets, nothing else.
 *
 *     maglev design piv --rate 1000 --json > piv-1000.json      (the law's constants at the twin's rate)
 *     make && ./piv_client 127.0.0.1 47100 piv-1000.json [TIMEOUT_S]
 *
 * The law is maglev's PIV + feed-forward (controllers/piv.py), with the constants `maglev design piv
 * --json` prints, done in the order it prints ("law", "reset"):
 *
 *     e      = r - y
 *     v      = b0*y + z1;  z1 = b1*y - a1*v + z2;  z2 = b2*y - a2*v     (the velocity filter, num_z/den_z)
 *     I_cmd  = ((kff*r + kp*e) + i) - kv*v
 *     i      = min(max(i + ki*dt*e, -limit_A), limit_A)                (after I_cmd: forward Euler)
 *
 * The JSON's numbers are the design's float64 exactly (17 significant digits at most, read back by
 * strtod), the operations are Python's, in its order, and the Makefile forbids fused multiply-adds
 * (-ffp-contract=off), so in lock-step (`--pace none`) the twin's trace equals the in-process
 * `maglev run servo --controller piv --rate HZ` bit for bit (tests/test_sil.py checks 1 kHz, 500 Hz
 * and 250 Hz).  The period is START's; it must be the design's dt_s.
 *
 * The protocol (docs/sil.md), version 3, all little-endian; every datagram both ways ends with the
 * CRC-32 of the bytes before it (uint32; CRC-32/ISO-HDLC, zlib's: crc32("123456789") = 0xCBF43926):
 *   announce   "maglev-sil/3 <what>" + CRC every 100 ms until START comes (the twin may take seconds
 *              to build its run: "connection refused" or silence meanwhile is normal), for TIMEOUT_S
 *   START      68 bytes: seq = 2^64-2, t0, r0, gap0, I0, period_s, budget_s, u32 version, u32 pace, CRC
 *              -> reset at rest at gap0 (a START after the first tick is ignored)
 *   tick       44 bytes: seq = k, t, r, y, I_m, CRC  -> reply 20 bytes: seq = k, I_cmd, CRC
 *              the same k again (the twin re-sent it) -> the same reply again, the law not stepped
 *   END        seq = 2^64-1 -> exit 0;   REFUSED seq = 2^64-3 (another client is served) -> exit 3
 *   a datagram whose CRC does not match: dropped and counted (lock-step re-sends the tick)
 * Exit 1: the twin fell silent for TIMEOUT_S once the run had started; 2: bad arguments or constants,
 * or a twin at another control period; 3: no twin answered within TIMEOUT_S, or it refused us
 * (as `maglev client`).
 */
#define _POSIX_C_SOURCE 200112L
#include <errno.h>
#include <math.h>
#include <netdb.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>

#define END_SEQ UINT64_C(0xFFFFFFFFFFFFFFFF)       /* 2^64 - 1 */
#define START_SEQ UINT64_C(0xFFFFFFFFFFFFFFFE)     /* 2^64 - 2 */
#define REFUSED_SEQ UINT64_C(0xFFFFFFFFFFFFFFFD)   /* 2^64 - 3 */
#define FIRST_CONTROL UINT64_C(0xFFFFFFFFFFFF0000) /* 2^64 - 2^16: control messages from here up */
#define TICK_BYTES 44                              /* 40 + CRC */
#define START_BYTES 68                             /* 64 + CRC */
#define REPLY_BYTES 20                             /* 16 + CRC */
#define DEFAULT_TIMEOUT_S 60.0

/* ---- CRC-32/ISO-HDLC (zlib's): reflected polynomial 0xEDB88320, initial value and final XOR ~0 ---- */
static uint32_t crc_table[256];

static void crc_init(void)
{
    for (uint32_t n = 0; n < 256; n++) {
        uint32_t c = n;
        for (int k = 0; k < 8; k++)
            c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        crc_table[n] = c;
    }
}

static uint32_t crc32_of(const unsigned char *p, size_t n)
{
    uint32_t c = 0xFFFFFFFFu;
    while (n--)
        c = crc_table[(c ^ *p++) & 0xFF] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

/* ---- little-endian fields, whatever this machine's byte order ---- */
static uint64_t get_u64(const unsigned char *p)
{
    uint64_t v = 0;
    for (int i = 7; i >= 0; i--)
        v = (v << 8) | p[i];
    return v;
}

static double get_f64(const unsigned char *p)
{
    uint64_t u = get_u64(p);
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

static void put_u64(unsigned char *p, uint64_t v)
{
    for (int i = 0; i < 8; i++, v >>= 8)
        p[i] = (unsigned char)(v & 0xFF);
}

static void put_u32(unsigned char *p, uint32_t v)
{
    for (int i = 0; i < 4; i++, v >>= 8)
        p[i] = (unsigned char)(v & 0xFF);
}

static uint32_t get_u32(const unsigned char *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

/* the datagram's last 4 bytes are the CRC-32 of the rest */
static int sealed_ok(const unsigned char *p, size_t n)
{
    return n > 4 && crc32_of(p, n - 4) == get_u32(p + n - 4);
}

/* ---- the law's constants, from `maglev design piv --json` ---- */
struct constants {
    double dt, kp, ki, kv, kff, limit, initial, b[3], a[3];
};

/* the first number that follows "key": in the JSON text (skipping a "key" whose value is not a number) */
static int json_number(const char *json, const char *key, double *out)
{
    char quoted[64];
    const char *p = json;
    snprintf(quoted, sizeof quoted, "\"%s\"", key);
    while ((p = strstr(p, quoted)) != NULL) {
        char *end;
        p += strlen(quoted);
        while (*p == ' ' || *p == '\n' || *p == '\t' || *p == '\r')
            p++;
        if (*p != ':')
            continue;
        p++;
        while (*p == ' ' || *p == '\n' || *p == '\t' || *p == '\r')
            p++;
        if (*p != '-' && (*p < '0' || *p > '9'))
            continue;
        *out = strtod(p, &end);
        return end != p;
    }
    return 0;
}

/* "key": [x, y, z] with exactly n numbers */
static int json_array(const char *json, const char *key, double *out, int n)
{
    char quoted[64];
    const char *p;
    snprintf(quoted, sizeof quoted, "\"%s\"", key);
    if ((p = strstr(json, quoted)) == NULL || (p = strchr(p, '[')) == NULL)
        return 0;
    p++;
    for (int i = 0; i < n; i++) {
        char *end;
        out[i] = strtod(p, &end);
        if (end == p)
            return 0;
        p = end;
        while (*p == ' ' || *p == '\n' || *p == '\t' || *p == '\r')
            p++;
        if (*p != (i == n - 1 ? ']' : ','))
            return 0; /* not n numbers: a filter of another order */
        p++;
    }
    return 1;
}

static int read_constants(const char *path, struct constants *c)
{
    static char json[1 << 16];
    FILE *f = fopen(path, "r");
    size_t n;
    if (f == NULL) {
        perror(path);
        return 0;
    }
    n = fread(json, 1, sizeof json - 1, f);
    fclose(f);
    json[n] = '\0';
    if (!(json_number(json, "dt_s", &c->dt) && json_number(json, "kp", &c->kp) && json_number(json, "ki", &c->ki) &&
          json_number(json, "kv", &c->kv) && json_number(json, "kff", &c->kff) &&
          json_number(json, "limit_A", &c->limit) && json_number(json, "initial_A", &c->initial) &&
          json_array(json, "num_z", c->b, 3) && json_array(json, "den_z", c->a, 3))) {
        fprintf(stderr, "piv_client: %s is not `maglev design piv --json` (a second-order velocity filter)\n", path);
        return 0;
    }
    return 1;
}

/* ---- the law (controllers/piv.py), state explicit ---- */
struct piv {
    double z1, z2, integral;
};

/* at rest at the gap y0: the integral at its initial value, the filter's state that of a constant input y0 */
static void piv_reset(const struct constants *c, struct piv *s, double y0)
{
    double dc = (c->b[0] + c->b[1] + c->b[2]) / (c->a[0] + c->a[1] + c->a[2]), v = dc * y0, acc = 0.0;
    s->integral = c->initial;
    s->z1 = s->z2 = 0.0;
    if (y0 != 0.0) {
        acc += c->b[2] * y0 - c->a[2] * v;
        s->z2 = acc;
        acc += c->b[1] * y0 - c->a[1] * v;
        s->z1 = acc;
    }
}

static double piv_step(const struct constants *c, struct piv *s, double r, double y)
{
    double e = r - y, v = c->b[0] * y + s->z1, i = s->integral, next, command;
    s->z1 = c->b[1] * y - c->a[1] * v + s->z2;
    s->z2 = c->b[2] * y - c->a[2] * v;
    command = c->kff * r + c->kp * e + i - c->kv * v;
    next = i + c->ki * c->dt * e;
    s->integral = next < -c->limit ? -c->limit : next > c->limit ? c->limit : next;
    return command;
}

/* a recv waits at most this long (at least 1 µs: 0 would mean for ever) */
static void set_timeout(int fd, double seconds)
{
    struct timeval tv;
    if (!(seconds > 1e-6))
        seconds = 1e-6;
    tv.tv_sec = (time_t)seconds;
    tv.tv_usec = (suseconds_t)((seconds - (double)tv.tv_sec) * 1e6);
    if (tv.tv_sec == 0 && tv.tv_usec == 0)
        tv.tv_usec = 1;
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
}

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    static const char description[] = "maglev-sil/3 PIV (examples/sil-c)";
    unsigned char announcement[sizeof description - 1 + 4], in[2048], reply[REPLY_BYTES];
    struct addrinfo hints, *twin;
    struct constants law;
    struct piv state;
    uint64_t last_seq = 0;
    int fd, answered = 0, started = 0;
    long answered_ticks = 0, corrupt = 0;
    double timeout_s = DEFAULT_TIMEOUT_S, give_up, next_announcement = 0.0;

    if (argc != 4 && argc != 5) {
        fprintf(stderr,
                "usage: %s HOST PORT CONSTANTS.json [TIMEOUT_S]\n"
                "  (HOST PORT: where `maglev serve` listens; CONSTANTS.json: `maglev design piv --rate HZ --json`;\n"
                "   TIMEOUT_S: how long to wait for the twin, and for its next datagram, default %g s)\n",
                argv[0], DEFAULT_TIMEOUT_S);
        return 2;
    }
    if (argc == 5 && !((timeout_s = strtod(argv[4], NULL)) > 0)) {
        fprintf(stderr, "piv_client: TIMEOUT_S = %s: must be a number > 0 s\n", argv[4]);
        return 2;
    }
    crc_init();
    if (!read_constants(argv[3], &law))
        return 2;
    memset(&hints, 0, sizeof hints);
    hints.ai_family = AF_UNSPEC; /* 127.0.0.1 or ::1 */
    hints.ai_socktype = SOCK_DGRAM;
    if (getaddrinfo(argv[1], argv[2], &hints, &twin) != 0) {
        fprintf(stderr, "piv_client: cannot resolve %s port %s\n", argv[1], argv[2]);
        return 2;
    }
    fd = socket(twin->ai_family, SOCK_DGRAM, 0);
    if (fd < 0 || connect(fd, twin->ai_addr, twin->ai_addrlen) != 0) {
        perror("piv_client: socket");
        return 2;
    }
    freeaddrinfo(twin);
    memcpy(announcement, description, sizeof description - 1);
    put_u32(announcement + sizeof description - 1, crc32_of(announcement, sizeof description - 1));

    /* announce every 100 ms until a START whose CRC matches arrives (ticks before it are dropped:
       the twin re-sends tick 0 until it is answered) */
    give_up = now_s() + timeout_s;
    while (!started) {
        double now = now_s();
        ssize_t n;
        if (now >= give_up) {
            fprintf(stderr, "piv_client: no twin answered at %s:%s within %g s\n", argv[1], argv[2], timeout_s);
            return 3;
        }
        if (now >= next_announcement) {
            send(fd, announcement, sizeof announcement, 0); /* refused while the twin is not up: normal */
            next_announcement = now + 0.1;
        }
        set_timeout(fd, fmin(next_announcement, give_up) - now_s());
        n = recv(fd, in, sizeof in, 0);
        if (n < 0)
            continue; /* silence, or "connection refused": not up yet */
        if ((n != TICK_BYTES && n != START_BYTES) || !sealed_ok(in, (size_t)n)) {
            corrupt += n == TICK_BYTES || n == START_BYTES;
            continue;
        }
        if (get_u64(in) == REFUSED_SEQ) {
            fprintf(stderr, "piv_client: the twin refused us: it is serving another controller\n");
            return 3;
        }
        if (get_u64(in) != START_SEQ || n != START_BYTES)
            continue;
        if (fabs(get_f64(in + 40) - law.dt) > 1e-9 * law.dt) {
            fprintf(stderr, "piv_client: the twin ticks every %g ms, these constants are for %g ms: "
                    "`maglev design piv --rate %g --json`\n", get_f64(in + 40) * 1e3, law.dt * 1e3,
                    1.0 / get_f64(in + 40));
            return 2;
        }
        piv_reset(&law, &state, get_f64(in + 24)); /* at rest at the starting gap */
        started = 1;
    }
    set_timeout(fd, timeout_s);

    for (;;) {
        ssize_t n = recv(fd, in, sizeof in, 0);
        uint64_t seq;
        if (n < 0) {
            if (errno == EINTR || errno == ECONNREFUSED)
                continue;
            fprintf(stderr, "piv_client: the twin was silent for %g s\n", timeout_s);
            return 1;
        }
        if (n != TICK_BYTES && n != START_BYTES)
            continue; /* not a datagram of the protocol */
        if (!sealed_ok(in, (size_t)n)) {
            corrupt++; /* dropped: in lock-step the twin re-sends the tick */
            continue;
        }
        seq = get_u64(in);
        if (seq == END_SEQ) {
            printf("piv_client: %ld ticks answered, %ld corrupt datagrams dropped; the twin ended the run\n",
                   answered_ticks, corrupt);
            return 0;
        }
        if (seq == REFUSED_SEQ) {
            fprintf(stderr, "piv_client: the twin refused us: it is serving another controller\n");
            return 3;
        }
        if (seq >= FIRST_CONTROL || n != TICK_BYTES)
            continue; /* START again (an answer to a late announcement), or a message this client does not know */
        if (!answered || seq > last_seq) {
            double command = piv_step(&law, &state, get_f64(in + 16), get_f64(in + 24));
            uint64_t bits;
            put_u64(reply, seq);
            memcpy(&bits, &command, sizeof bits); /* the float64's bits, sent little-endian */
            put_u64(reply + 8, bits);
            put_u32(reply + 16, crc32_of(reply, 16));
            last_seq = seq;
            answered = 1;
            answered_ticks++;
        } else if (seq != last_seq) {
            continue; /* an older tick re-sent late: its reply is already on its way */
        }
        send(fd, reply, sizeof reply, 0); /* a re-sent tick gets the same reply again */
    }
}
