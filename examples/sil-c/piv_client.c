/*
 * piv_client.c: a remote controller for `maglev serve`, in C99 + POSIX sockets, nothing else.
 *
 *     make && ./piv_client 127.0.0.1 47100        (while `maglev serve servo --controller piv` waits)
 *
 * The law is maglev's PIV + feed-forward (controllers/piv.py, `maglev design piv`), at 1 kHz:
 *
 *     e      = r - y
 *     v[k]   = b0*y[k] + z0;  z0 = b1*y[k] - a1*v[k] + z1;  z1 = b2*y[k] - a2*v[k]
 *              (the velocity filter s*w^2/(s^2 + 2*zeta*w*s + w^2), w = 2*pi*75 rad/s, zeta = 0.9, Tustin)
 *     I_cmd  = KFF*r + KP*e + i - KV*v,   i[k+1] = clamp(i[k] + KI*T*e, -1 A, +1 A), i[0] = 0
 *
 * with the gains and coefficients maglev designs, written out to the last bit; the operations are
 * done in the order Python does them, and the Makefile forbids fused multiply-adds
 * (-ffp-contract=off), so in lock-step (`--pace none`) the twin's trace equals the in-process
 * `maglev run servo --controller piv` bit for bit (tests/test_sil.py checks it).
 *
 * The protocol (docs/sil.md), all little-endian:
 *   announce   "maglev-sil/2 <what>" every 100 ms until the twin answers (it may take seconds to
 *              bind: "connection refused" meanwhile is normal)
 *   START      64 bytes: seq = 2^64-2, t0, r0, gap0, I0, period_s, budget_s, u32 version, u32 pace
 *              -> reset at rest at gap0 (a START after the first tick is ignored)
 *   tick       40 bytes: seq = k, t, r, y, I_m  -> reply 16 bytes: seq = k, I_cmd
 *              the same k again (the twin re-sent it) -> the same reply again, the law not stepped
 *   END        seq = 2^64-1 -> exit 0;   REFUSED seq = 2^64-3 (another client is served) -> exit 3
 * Exit 1: the twin was silent for 10 s; exit 2: bad arguments, or a twin at another control period.
 */
#define _POSIX_C_SOURCE 200112L
#include <errno.h>
#include <math.h>
#include <netdb.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/time.h>
#include <sys/types.h>
#include <time.h>
#include <unistd.h>

#define END_SEQ UINT64_C(0xFFFFFFFFFFFFFFFF)     /* 2^64 - 1 */
#define START_SEQ UINT64_C(0xFFFFFFFFFFFFFFFE)   /* 2^64 - 2 */
#define REFUSED_SEQ UINT64_C(0xFFFFFFFFFFFFFFFD) /* 2^64 - 3 */
#define FIRST_CONTROL UINT64_C(0xFFFFFFFFFFFF0000) /* 2^64 - 2^16: control messages from here up */
#define SILENCE_S 10                              /* give up after this long without a datagram */

/* `maglev design piv` at 1 kHz: gains [A/m, A/(m*s), A*s/m, A/m], the velocity filter in z^-1 */
static const double T = 0.001;
static const double KP = -194.2126678399512, KI = -489.484805407834, KV = -2.4768555530014176;
static const double KFF = 142.92913514672887, I_LIMIT = 1.0;
static const double B0 = 75.04101327701929, B1 = 0.0, B2 = -75.04101327701939;
static const double A0 = 1.0, A1 = -1.276646859958177, A2 = 0.4267288865122157;

struct piv {
    double z0, z1, integral;
};

/* at rest at the gap y0: the integral 0, the filter's state that of a constant input y0 */
static void piv_reset(struct piv *c, double y0)
{
    double dc = (B0 + B1 + B2) / (A0 + A1 + A2), v = dc * y0, acc = 0.0;
    c->integral = 0.0;
    c->z0 = c->z1 = 0.0;
    if (y0 != 0.0) {
        acc += B2 * y0 - A2 * v;
        c->z1 = acc;
        acc += B1 * y0 - A1 * v;
        c->z0 = acc;
    }
}

static double piv_step(struct piv *c, double r, double y)
{
    double e = r - y, v = B0 * y + c->z0, i = c->integral, next;
    c->z0 = B1 * y - A1 * v + c->z1;
    c->z1 = B2 * y - A2 * v;
    next = i + KI * T * e;
    c->integral = next < -I_LIMIT ? -I_LIMIT : next > I_LIMIT ? I_LIMIT : next;
    return KFF * r + KP * e + i - KV * v;
}

/* little-endian fields, whatever this machine's byte order */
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

static void set_timeout(int fd, long ms)
{
    struct timeval tv = {ms / 1000, (ms % 1000) * 1000};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
}

int main(int argc, char **argv)
{
    static const char announcement[] = "maglev-sil/2 PIV (examples/sil-c)";
    unsigned char in[128], reply[16];
    struct addrinfo hints, *twin;
    struct piv law;
    uint64_t last_seq = 0;
    int fd, answered = 0, started = 0, tries;
    long answered_ticks = 0;

    if (argc != 3) {
        fprintf(stderr, "usage: %s HOST PORT   (the address `maglev serve` listens on)\n", argv[0]);
        return 2;
    }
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

    /* announce every 100 ms until the twin's first datagram (START) is waiting */
    set_timeout(fd, 100);
    for (tries = 0; tries < SILENCE_S * 10; tries++) {
        send(fd, announcement, sizeof announcement - 1, 0);
        if (recv(fd, in, sizeof in, MSG_PEEK) >= 0)
            break;
        if (errno == ECONNREFUSED) { /* nobody listens yet: wait, announce again */
            struct timespec pause = {0, 100000000L};
            nanosleep(&pause, NULL);
        }
    }
    if (tries == SILENCE_S * 10) {
        fprintf(stderr, "piv_client: no twin answered at %s:%s within %d s\n", argv[1], argv[2], SILENCE_S);
        return 1;
    }
    set_timeout(fd, SILENCE_S * 1000L);

    for (;;) {
        ssize_t n = recv(fd, in, sizeof in, 0);
        uint64_t seq;
        if (n < 0) {
            if (errno == EINTR || errno == ECONNREFUSED)
                continue;
            fprintf(stderr, "piv_client: the twin was silent for %d s\n", SILENCE_S);
            return 1;
        }
        if (n != 40 && n != 64)
            continue; /* not a datagram of the protocol */
        seq = get_u64(in);
        if (seq == END_SEQ) {
            printf("piv_client: %ld ticks answered; the twin ended the run\n", answered_ticks);
            return 0;
        }
        if (seq == REFUSED_SEQ) {
            fprintf(stderr, "piv_client: the twin refused us: it is serving another controller\n");
            return 3;
        }
        if (seq == START_SEQ) {
            if (n == 64 && fabs(get_f64(in + 40) - T) > 1e-9 * T) {
                fprintf(stderr, "piv_client: the twin ticks every %g ms, this law every %g ms\n",
                        get_f64(in + 40) * 1e3, T * 1e3);
                return 2;
            }
            if (!answered) {
                piv_reset(&law, get_f64(in + 24)); /* at rest at the starting gap */
                started = 1;
            }
            continue;
        }
        if (seq >= FIRST_CONTROL || n != 40)
            continue; /* a control message this client does not know */
        if (!answered || seq > last_seq) {
            double r = get_f64(in + 16), y = get_f64(in + 24), command;
            uint64_t bits;
            if (!started) { /* START was lost: start at rest at the first measurement */
                piv_reset(&law, y);
                started = 1;
            }
            command = piv_step(&law, r, y);
            put_u64(reply, seq);
            memcpy(&bits, &command, sizeof bits); /* the float64's bits, sent little-endian */
            put_u64(reply + 8, bits);
            last_seq = seq;
            answered = 1;
            answered_ticks++;
        } else if (seq != last_seq) {
            continue; /* an older tick re-sent late: its reply is already on its way */
        }
        send(fd, reply, sizeof reply, 0); /* a re-sent tick gets the same reply again */
    }
}
