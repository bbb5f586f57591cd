/*
 * Reference single-core RK4 of the bearing model of docs/MODEL.md sections 3-4,
 * for benchmarks/bench_sweep.py (built there with `gcc -O2 ... -lm`).
 *
 * The same equations as engine.dynamics.accelerations, in real arithmetic,
 * one scenario at a time (scenario outer loop, RK4 steps inner loop; the state
 * of one scenario lives in registers / L1):
 *
 *   phi_kj(t) = base_kj + omega_c t, E_kj = (cos phi, sin phi)
 *   u, v = x_k - x_h, y_k - y_h (and du, dv)
 *   delta  = u cos + v sin - c_r
 *   ddelta = du cos + dv sin + omega_c (v cos - u sin)
 *   f      = max(0, delta^1.5 (k_b + chi ddelta)) for delta > 0, else 0
 *   m_b x1'' = -k_s (x1 - x2) - q_s (x1' - x2') - f_1x   (and y with +l; bearing 2)
 *   m_h xh'' = f_1x + f_2x - c_h xh' - k_h xh           (when a housing is present)
 *
 * Classical RK4 with stages at t, t + dt/2, t + dt, t = n dt; the record is
 * the measured acceleration (housing y, or bearing 1 y without housing) from
 * the first stage of steps n_settle .. n_settle + n_rec - 1, and
 * rms = sqrt(mean((a - mean a)^2)), also over the two halves of the record.
 * exp(i omega_c t) is evaluated once per stage time (cos, sin of omega_c t,
 * the first stage reusing the previous step's last) and multiplied into the
 * precomputed ball phasors exp(i base_kj), as the engine does.
 *
 * Input on stdin (whitespace separated, doubles in full precision):
 *   n_scen n_b n_settle n_rec dt m_b k_s q_s load c_r has_housing m_h k_h c_h
 *   base angles, 2 n_b values (bearing 1 balls, then bearing 2 balls)
 *   per scenario: omega_c k_b chi x1 y1 x2 y2 xh yh
 * Output on stdout: one line per scenario "index rms rms_first_half rms_second_half",
 * then "seconds <wall> <cpu>": CLOCK_MONOTONIC and CLOCK_PROCESS_CPUTIME_ID around
 * the scenario loop (input parsing and output excluded).
 */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define MAX_BALLS 64

typedef struct {
    int n_b, has_housing;
    double m_b, k_s, q_s, load, c_r, m_h, k_h, c_h;
    double wc, k_b, chi;
    double bc[2][MAX_BALLS], bs[2][MAX_BALLS]; /* cos, sin of base angles */
} Model;

/* Contact force of one bearing: (fx, fy) = sum_j f_j E_j. */
static void contact(const Model *m, int k, double cr, double sr, double u, double v,
                    double du, double dv, double *fx, double *fy) {
    double sx = 0.0, sy = 0.0;
    for (int j = 0; j < m->n_b; j++) {
        double c = m->bc[k][j] * cr - m->bs[k][j] * sr;
        double s = m->bc[k][j] * sr + m->bs[k][j] * cr;
        double delta = u * c + v * s - m->c_r;
        if (delta > 0.0) {
            double rate = du * c + dv * s + m->wc * (v * c - u * s);
            double f = delta * sqrt(delta) * (m->k_b + m->chi * rate);
            if (f > 0.0) {
                sx += f * c;
                sy += f * s;
            }
        }
    }
    *fx = sx;
    *fy = sy;
}

/* y = (x1, y1, x2, y2, xh, yh, vx1, vy1, vx2, vy2, vxh, vyh); dy = its derivative. */
static void rhs(const Model *m, double cr, double sr, const double *y, double *dy) {
    double xh = 0.0, yh = 0.0, vxh = 0.0, vyh = 0.0;
    if (m->has_housing) {
        xh = y[4];
        yh = y[5];
        vxh = y[10];
        vyh = y[11];
    }
    double f1x, f1y, f2x, f2y;
    contact(m, 0, cr, sr, y[0] - xh, y[1] - yh, y[6] - vxh, y[7] - vyh, &f1x, &f1y);
    contact(m, 1, cr, sr, y[2] - xh, y[3] - yh, y[8] - vxh, y[9] - vyh, &f2x, &f2y);
    double cx = m->k_s * (y[0] - y[2]) + m->q_s * (y[6] - y[8]);
    double cy = m->k_s * (y[1] - y[3]) + m->q_s * (y[7] - y[9]);
    double inv_m = 1.0 / m->m_b;
    for (int i = 0; i < 6; i++) dy[i] = y[6 + i];
    dy[6] = (-cx - f1x) * inv_m;
    dy[7] = (m->load - cy - f1y) * inv_m;
    dy[8] = (cx - f2x) * inv_m;
    dy[9] = (m->load + cy - f2y) * inv_m;
    if (m->has_housing) {
        dy[10] = (f1x + f2x - m->c_h * y[10] - m->k_h * y[4]) / m->m_h;
        dy[11] = (f1y + f2y - m->c_h * y[11] - m->k_h * y[5]) / m->m_h;
    } else {
        dy[10] = dy[11] = 0.0;
    }
}

static double rms_of(const double *a, long n) {
    double mean = 0.0, ss = 0.0;
    for (long i = 0; i < n; i++) mean += a[i];
    mean /= (double)n;
    for (long i = 0; i < n; i++) ss += (a[i] - mean) * (a[i] - mean);
    return sqrt(ss / (double)n);
}

static void read_or_die(int ok) {
    if (!ok) {
        fprintf(stderr, "rk4_bearing: malformed input\n");
        exit(2);
    }
}

int main(void) {
    Model m;
    long n_scen, n_settle, n_rec;
    double dt;
    read_or_die(scanf("%ld %d %ld %ld %lf %lf %lf %lf %lf %lf %d %lf %lf %lf", &n_scen, &m.n_b,
                      &n_settle, &n_rec, &dt, &m.m_b, &m.k_s, &m.q_s, &m.load, &m.c_r,
                      &m.has_housing, &m.m_h, &m.k_h, &m.c_h) == 14);
    read_or_die(m.n_b > 0 && m.n_b <= MAX_BALLS && n_scen > 0 && n_rec >= 2);
    for (int k = 0; k < 2; k++)
        for (int j = 0; j < m.n_b; j++) {
            double a;
            read_or_die(scanf("%lf", &a) == 1);
            m.bc[k][j] = cos(a);
            m.bs[k][j] = sin(a);
        }
    double *scen = malloc(sizeof(double) * 9 * (size_t)n_scen);
    double *rec = malloc(sizeof(double) * (size_t)n_rec);
    double *out = malloc(sizeof(double) * 3 * (size_t)n_scen);
    read_or_die(scen && rec && out);
    for (long i = 0; i < 9 * n_scen; i++) read_or_die(scanf("%lf", &scen[i]) == 1);
    int out_index = m.has_housing ? 11 : 7; /* y acceleration of housing / bearing 1 */
    long n_total = n_settle + n_rec;
    double h2 = 0.5 * dt, h6 = dt / 6.0;

    struct timespec t0, t1, c0, c1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c0);
    for (long b = 0; b < n_scen; b++) {
        const double *p = scen + 9 * b;
        m.wc = p[0];
        m.k_b = p[1];
        m.chi = p[2];
        double y[12] = {p[3], p[4], p[5], p[6], p[7], p[8], 0, 0, 0, 0, 0, 0};
        double k1[12], k2[12], k3[12], k4[12], s[12];
        double c0 = 1.0, s0 = 0.0; /* exp(i omega_c t) at t = 0 */
        for (long n = 0; n < n_total; n++) {
            double th = m.wc * ((n + 0.5) * dt), t1a = m.wc * ((n + 1.0) * dt);
            double ch = cos(th), sh = sin(th), c1 = cos(t1a), s1 = sin(t1a);
            rhs(&m, c0, s0, y, k1);
            if (n >= n_settle) rec[n - n_settle] = k1[out_index];
            for (int i = 0; i < 12; i++) s[i] = y[i] + h2 * k1[i];
            rhs(&m, ch, sh, s, k2);
            for (int i = 0; i < 12; i++) s[i] = y[i] + h2 * k2[i];
            rhs(&m, ch, sh, s, k3);
            for (int i = 0; i < 12; i++) s[i] = y[i] + dt * k3[i];
            rhs(&m, c1, s1, s, k4);
            for (int i = 0; i < 12; i++) y[i] += h6 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
            c0 = c1;
            s0 = s1;
        }
        long half = n_rec / 2;
        out[3 * b] = rms_of(rec, n_rec);
        out[3 * b + 1] = rms_of(rec, half);
        out[3 * b + 2] = rms_of(rec + half, n_rec - half);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &c1);
    for (long b = 0; b < n_scen; b++)
        printf("%ld %.17g %.17g %.17g\n", b, out[3 * b], out[3 * b + 1], out[3 * b + 2]);
    printf("seconds %.9f %.9f\n",
           (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec),
           (double)(c1.tv_sec - c0.tv_sec) + 1e-9 * (double)(c1.tv_nsec - c0.tv_nsec));
    free(scen);
    free(rec);
    free(out);
    return 0;
}
