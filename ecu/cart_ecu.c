/* The reference cart (Paper I eq. 2) as an external ECU: no Python, a plain C program on
 * SocketCAN that speaks the project's lockstep CAN protocol (bridges/can) for the
 * ReferenceCart FMU's frame layout. Every frame is packed and unpacked by the encoders and
 * decoders that `cantools generate_c_source` writes from the DBC of that layout
 * (`formation dbc <scenario> cart --out cart.dbc`); see ecu/README.md.
 *
 *   cart_ecu <can interface, e.g. vcan0> [v_r [m/s]]
 *
 * The cart: v_r constant, w_r = 0.15 rad/s on 10..25 s and -0.15 rad/s on 40..55 s (the
 * FMU's default profile), integrated exactly over each step, split at the switch times.
 * Protocol (as bridges/can/node.py): CONTROL (base+0x7E) carries command (1 reset,
 * 2 evaluate, 3 step, 4 terminate, 5 evaluate then step), exchange counter, step number k and
 * dt; the ECU answers its output frames (base+0x20+j, with the exchange counter) then STATUS
 * (base+0x7F). RESET only outside a run (never set up, terminated, or silent for 10 s), or
 * the same RESET again (a master sends it until it hears the answer: answered the same);
 * EVALUATE/STEP only with the next counter; a repeated exchange is answered from the cache;
 * anything else is ignored. STATUS carries two CRC-8/SAE-J1850 (bridges/integrity.py): of the
 * CONTROL frame acted on (the cart has no input frames), and of the output frames' data and
 * STATUS's first 6 bytes: a frame changed on the way stops the master's run.
 */
#include <linux/can.h>
#include <linux/can/raw.h>
#include <math.h>
#include <net/if.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include "cart.h"

#define BASE 0x100
#define N_OUT 4
#define LEASE_S 10.0

static volatile sig_atomic_t stop = 0;
static void on_signal(int s) { (void)s; stop = 1; }

struct cart { double x, y, th, v_r; };
static const double SEG[2][3] = {{10.0, 25.0, 0.15}, {40.0, 55.0, -0.15}};

static double w_at(double t) {
    for (int i = 0; i < 2; i++)
        if (SEG[i][0] <= t && t <= SEG[i][1]) return SEG[i][2];
    return 0.0;
}

static void advance(struct cart *c, double v, double w, double dt) {
    if (fabs(w) < 1e-12) {
        c->x += v * cos(c->th) * dt;
        c->y += v * sin(c->th) * dt;
        return;
    }
    double th1 = c->th + w * dt;
    c->x += v / w * (sin(th1) - sin(c->th));
    c->y -= v / w * (cos(th1) - cos(c->th));
    c->th = th1;
}

/* exact solution of eq. (2) from t to t + h, split where the profile switches */
static void cart_step(struct cart *c, double t, double h) {
    double edges[6] = {t};
    int n = 1;
    for (int i = 0; i < 2; i++)
        for (int j = 0; j < 2; j++) {
            double s = SEG[i][j];
            if (t < s && s < t + h) edges[n++] = s;
        }
    edges[n++] = t + h;
    for (int i = 0; i < n - 1; i++) /* the switch times are in order already */
        advance(c, c->v_r, w_at(0.5 * (edges[i] + edges[i + 1])), edges[i + 1] - edges[i]);
}

struct answer { int n; struct can_frame f[N_OUT + 1]; };

static void put(struct answer *a, canid_t id, const uint8_t *data) {
    struct can_frame *f = &a->f[a->n++];
    memset(f, 0, sizeof *f);
    f->can_id = id;
    f->can_dlc = 8;
    memcpy(f->data, data, 8);
}

/* CRC-8/SAE-J1850: poly 0x1D, init 0xFF, final xor 0xFF (check value 0x4B); reg: the register */
static uint8_t crc8_update(uint8_t reg, const uint8_t *p, size_t n) {
    while (n--) {
        reg ^= *p++;
        for (int b = 0; b < 8; b++) reg = (reg & 0x80) ? (uint8_t)((reg << 1) ^ 0x1D) : (uint8_t)(reg << 1);
    }
    return reg;
}

/* the output frames at time t, then STATUS; ctl: the CONTROL frame's data acted on */
static void outputs(struct answer *a, const struct cart *c, double t, uint8_t counter, uint32_t step, int status,
                    const uint8_t *ctl) {
    uint8_t d[8];
    a->n = 0;
    if (status == 0) {
        struct cart_cart_out_0_t m0 = {.pose_x = cart_cart_out_0_pose_x_encode(c->x),
                                       .pose_y = cart_cart_out_0_pose_y_encode(c->y), .cart_out_0_counter = counter};
        cart_cart_out_0_pack(d, &m0, 8);
        put(a, CART_CART_OUT_0_FRAME_ID, d);
        struct cart_cart_out_1_t m1 = {.pose_theta = cart_cart_out_1_pose_theta_encode(c->th),
                                       .vel_v = cart_cart_out_1_vel_v_encode(c->v_r), .cart_out_1_counter = counter};
        cart_cart_out_1_pack(d, &m1, 8);
        put(a, CART_CART_OUT_1_FRAME_ID, d);
        struct cart_cart_out_2_t m2 = {.vel_w = cart_cart_out_2_vel_w_encode(w_at(t)),
                                       .acc_v_dot = cart_cart_out_2_acc_v_dot_encode(0.0), .cart_out_2_counter = counter};
        cart_cart_out_2_pack(d, &m2, 8);
        put(a, CART_CART_OUT_2_FRAME_ID, d);
        struct cart_cart_out_3_t m3 = {.acc_w_dot = cart_cart_out_3_acc_w_dot_encode(0.0), .cart_out_3_counter = counter};
        cart_cart_out_3_pack(d, &m3, 8);
        put(a, CART_CART_OUT_3_FRAME_ID, d);
    }
    uint8_t out_reg = 0xFF;
    for (int i = 0; i < a->n; i++) out_reg = crc8_update(out_reg, a->f[i].data, 8);
    struct cart_cart_status_t st = {.cart_status_status = (uint8_t)status, .cart_status_counter = counter,
                                    .cart_status_step = step, .cart_status_crc_in = crc8_update(0xFF, ctl, 8) ^ 0xFF};
    cart_cart_status_pack(d, &st, 8);
    st.cart_status_crc_out = crc8_update(out_reg, d, 6) ^ 0xFF;
    cart_cart_status_pack(d, &st, 8);
    put(a, CART_CART_STATUS_FRAME_ID, d);
}

static double now_s(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc < 2) { fprintf(stderr, "usage: cart_ecu <can interface> [v_r]\n"); return 2; }
    int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) { perror("cart_ecu: socket"); return 2; }
    struct ifreq ifr;
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, argv[1], IFNAMSIZ - 1);
    if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) { fprintf(stderr, "cart_ecu: no CAN interface %s\n", argv[1]); return 2; }
    struct sockaddr_can addr = {.can_family = AF_CAN, .can_ifindex = ifr.ifr_ifindex};
    if (bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) { perror("cart_ecu: bind"); return 2; }
    struct can_filter flt = {BASE + 0x7E, CAN_SFF_MASK};  /* only CONTROL: the cart has no inputs */
    setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, &flt, sizeof flt);
    struct timeval tv = {0, 200000};
    setsockopt(s, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);

    struct cart c = {0.0, 0.0, 0.0, argc > 2 ? atof(argv[2]) : 0.8};
    struct answer last = {0};
    int in_run = 0, have_last = 0;
    uint8_t last_counter = 0, last_cmd = 0;
    uint32_t last_step = 0;
    double seen = 0.0, dt = 0.01;
    unsigned long exchanges = 0, ignored = 0;
    printf("cart_ecu: serving the cart on %s, ids 0x%03x-0x%03x\n", argv[1], BASE, BASE + 0x7F);
    fflush(stdout);
    while (!stop) {
        struct can_frame f;
        ssize_t n = read(s, &f, sizeof f);
        if (n != (ssize_t)sizeof f) continue;  /* timeout or signal */
        struct cart_cart_control_t m;
        if (f.can_dlc != 8 || cart_cart_control_unpack(&m, f.data, 8) != 0) { ignored++; continue; }
        uint8_t cmd = m.cart_control_command, counter = m.cart_control_counter;
        uint32_t step = m.cart_control_step;
        double h = cart_cart_control_cart_control_dt_decode(m.cart_control_dt);
        int live = in_run && now_s() - seen < LEASE_S;
        if (cmd == 4) {  /* terminate: the next exchange of the run */
            if (live && have_last && counter == (uint8_t)(last_counter + 1)) in_run = have_last = 0;
            else ignored++;
            continue;
        }
        if (cmd == 1) {  /* reset */
            if (live && have_last && last_cmd == 1 && counter == last_counter && step == last_step) {
                for (int i = 0; i < last.n; i++)  /* sent again until heard (start-up): the same answer */
                    if (write(s, &last.f[i], sizeof last.f[i]) != (ssize_t)sizeof last.f[i]) perror("cart_ecu: write");
                continue;
            }
            if (live) { ignored++; continue; }
            c.x = c.y = c.th = 0.0;
            outputs(&last, &c, step * dt, counter, step, 0, f.data);
            in_run = 1;
        } else if (cmd == 2 || cmd == 3 || cmd == 5) {
            if (have_last && counter == last_counter && step == last_step && cmd == last_cmd) {
                for (int i = 0; i < last.n; i++)  /* repeated: the same answer */
                    if (write(s, &last.f[i], sizeof last.f[i]) != (ssize_t)sizeof last.f[i]) perror("cart_ecu: write");
                continue;
            }
            if (!live || !have_last || counter != (uint8_t)(last_counter + 1)) { ignored++; continue; }
            if (h > 0.0) dt = h;
            double t = step * dt;
            if (cmd == 2) {
                outputs(&last, &c, t, counter, step, 0, f.data);
            } else if (cmd == 3) {
                cart_step(&c, t, dt);
                outputs(&last, &c, t + dt, counter, step, 0, f.data);
            } else {  /* the evaluation at t, then the step */
                outputs(&last, &c, t, counter, step, 0, f.data);
                cart_step(&c, t, dt);
            }
        } else { ignored++; continue; }
        seen = now_s();
        have_last = 1;
        last_counter = counter, last_step = step, last_cmd = cmd;
        for (int i = 0; i < last.n; i++)
            if (write(s, &last.f[i], sizeof last.f[i]) != (ssize_t)sizeof last.f[i]) perror("cart_ecu: write");
        exchanges++;
    }
    printf("cart_ecu: %lu exchanges, %lu frames ignored\n", exchanges, ignored);
    close(s);
    return 0;
}
