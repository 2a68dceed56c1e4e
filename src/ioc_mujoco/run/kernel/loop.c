/* The 1 kHz closed loop in C: RHONN + EKF identifier and inverse optimal law, or one of the
 * baselines (PD, PID with anti-windup, computed torque, Slotine-Li adaptive), and MuJoCo stepping.
 *
 * A line-by-line transcription of neural_controller.py, ekf.py, inverse_optimal.py, rhonn.py,
 * baselines.py and loop.py, with the same operations in the same order, compiled without floating-point
 * contraction (-ffp-contract=off), so that it gives the same doubles as the Python reference
 * (tests/test_kernel.py checks bit equality). The Python modules stay the readable reference;
 * this file is only the fast path. mj_step is reached through a function pointer handed over by
 * the caller, so nothing here links against MuJoCo or needs its headers.
 */
#include <math.h>
#include <stdint.h>

typedef void (*mj_step_fn)(const void *m, void *d);

enum { KIND_NEURAL = 0, KIND_PD = 1, KIND_PID = 2, KIND_CT = 3, KIND_SLOTINE_LI = 4 };
#define N_THETA 7

typedef struct {
    /* sizes */
    int64_t n, substeps, steps;
    double max_speed;
    int64_t kind;
    /* identifier parameters; beta, p0, q, r per joint */
    double alpha, gamma, trace_max, gain;
    const double *beta, *p0, *qn, *rn; /* (n) each */
    const double *w_fixed; /* (n, 2) */
    const double *eta;     /* (n, 2) */
    const double *pbar;    /* (n, 3): b11, b12, b22 */
    const double *limit;   /* (n) */
    const double *q_ref;   /* (block + 1, n), row 0 = step k_base */
    const double *dq_ref;  /* (block + 1, n) */
    /* state, owned by the caller, kept between blocks */
    double *x;       /* (n, 2) predictions */
    double *w;       /* (2n, 2) weights per neuron */
    double *P;       /* (2n, 3) covariances per neuron */
    double *h_prev;  /* (2n) */
    int64_t *has_prev;
    int64_t *resets; /* (2n) */
    /* MuJoCo */
    const void *model;
    void *data;
    double *qpos, *qvel, *ctrl;
    mj_step_fn mj_step;
    /* output */
    double *rows; /* (block, 17 n), row 0 = step k_base */
    /* optional (NULL: none): measurement noise (block, n) each, disturbance (block, n) */
    const double *noise_q, *noise_dq, *dist;
    double *qfrc_applied;
    /* baselines (kind != 0): gains (n) each, reference acceleration (block + 1, n) */
    const double *kp, *kd, *ki, *lam, *ddq_ref;
    double period;
    double *integ;                           /* PID: integral of the position error (n) */
    const void *ct_model;                    /* computed torque: the nominal model */
    void *ct_data;
    double *ct_qpos, *ct_qvel, *ct_qacc, *ct_qfrc_inverse;
    mj_step_fn mj_inverse;
    double *theta;                           /* Slotine-Li: parameter estimates (7) */
    const double *adapt_gain;                /* (7) */
    double fc_width;
    /* the block's first step: q_ref, dq_ref, ddq_ref, noise, dist and rows are the block's
     * arrays, row 0 being step k_base */
    int64_t k_base;
} ioc_ctx;

static double sigmoid(double x, double a, double b, double g) {
    return a * 0.5 * (1.0 + tanh(0.5 * b * x)) - g;
}

static double quad(double e1, double e2, double b11, double b12, double b22) {
    return b11 * e1 * e1 + 2.0 * b12 * e1 * e2 + b22 * e2 * e2;
}

/* Steps 1-2 of a period for all joints (neural_controller._identify). */
static void identify(ioc_ctx *c, const double *qv, const double *dqv, double *row, double *s_now) {
    int64_t n = c->n;
    for (int64_t i = 0; i < n; i++) {
        double chi[2] = {qv[i], dqv[i]};
        double *x = c->x + 2 * i;
        double e[2] = {chi[0] - x[0], chi[1] - x[1]};
        for (int j = 0; j < 2; j++) {
            int64_t nj = 2 * i + j;
            if (*c->has_prev) {
                double *w = c->w + 2 * nj, *P = c->P + 3 * nj;
                double h1 = c->h_prev[nj], h2 = 1.0;
                double p11 = P[0], p12 = P[1], p22 = P[2];
                double ph1 = p11 * h1 + p12 * h2;
                double ph2 = p12 * h1 + p22 * h2;
                double m = 1.0 / (c->rn[i] + h1 * ph1 + h2 * ph2);
                double k1 = ph1 * m;
                double k2 = ph2 * m;
                double ke = c->eta[nj] * e[j];
                double w0n = w[0] + k1 * ke;
                double w1n = w[1] + k2 * ke;
                double n11 = p11 - k1 * ph1 + c->qn[i];
                double n12 = p12 - k1 * ph2;
                double n22 = p22 - k2 * ph2 + c->qn[i];
                /* bound_trace, blend form as in ekf.py */
                double reset = (n11 + n22) > c->trace_max ? 1.0 : 0.0;
                P[0] = n11 + reset * (c->p0[i] - n11);
                P[1] = n12 - reset * n12;
                P[2] = n22 + reset * (c->p0[i] - n22);
                c->resets[nj] += reset != 0.0;
                w[0] = w0n;
                w[1] = w1n;
            }
            s_now[nj] = sigmoid(chi[j], c->alpha, c->beta[i], c->gamma);
        }
        double *w1 = c->w + 4 * i, *w2 = c->w + 4 * i + 2;
        double *P1 = c->P + 6 * i, *P2 = c->P + 6 * i + 3;
        double *out = row + 2 * n + 10 * i;
        out[0] = x[0];
        out[1] = x[1];
        out[2] = e[0];
        out[3] = e[1];
        out[4] = w1[0];
        out[5] = w1[1];
        out[6] = w2[0];
        out[7] = w2[1];
        out[8] = P1[0] + P1[2];
        out[9] = P2[0] + P2[2];
    }
    for (int64_t nj = 0; nj < 2 * n; nj++) c->h_prev[nj] = s_now[nj];
    *c->has_prev = 1;
}

/* One control period after identification (neural_controller.step). */
static void control(ioc_ctx *c, int64_t k, const double *qv, const double *dqv, const double *s,
                    double *row) {
    int64_t n = c->n;
    const double *rq = c->q_ref + (k - c->k_base) * n, *rdq = c->dq_ref + (k - c->k_base) * n;
    const double *nq = rq + n, *ndq = rdq + n;
    for (int64_t i = 0; i < n; i++) {
        double wf1 = c->w_fixed[2 * i], wf2 = c->w_fixed[2 * i + 1];
        double b11 = c->pbar[3 * i], b12 = c->pbar[3 * i + 1], b22 = c->pbar[3 * i + 2];
        double *w1 = c->w + 4 * i, *w2 = c->w + 4 * i + 2;
        double f1 = w1[0] * s[2 * i] + w1[1] + wf1 * dqv[i];
        double f2 = w2[0] * s[2 * i + 1] + w2[1];
        double rn1 = nq[i], rn2 = ndq[i];
        /* control(): h_and_j, then u = -gain h / (1 + J) */
        double h = wf2 * (b12 * (f1 - rn1) + b22 * (f2 - rn2));
        double jj = 0.5 * wf2 * wf2 * b22;
        double u = -c->gain * h / (1.0 + jj);
        double lim = c->limit[i];
        u = u < -lim ? -lim : (u > lim ? lim : u);
        c->x[2 * i] = f1;
        c->x[2 * i + 1] = f2 + wf2 * u;
        /* cost_terms() */
        double ek1 = qv[i] - rq[i], ek2 = dqv[i] - rdq[i];
        double v = 0.5 * quad(ek1, ek2, b11, b12, b22);
        double e1 = f1 - rn1;
        double e2 = f2 + wf2 * u - rn2;
        double dv = 0.5 * quad(e1, e2, b11, b12, b22) - v;
        double yu = (h + jj * u) * u;
        double ell = 2.0 * v - quad(e1, f2 - rn2, b11, b12, b22);
        double *cost = row + 12 * n + 4 * i;
        cost[0] = v;
        cost[1] = dv;
        cost[2] = yu;
        cost[3] = ell;
        row[16 * n + i] = u;
    }
}

static double clip(double u, double lim) { return u < -lim ? -lim : (u > lim ? lim : u); }

/* The baselines of baselines.py, one control period; writes u (n). */
static void baseline(ioc_ctx *c, int64_t k, const double *qv, const double *dqv, double *u) {
    int64_t n = c->n;
    const double *rq = c->q_ref + (k - c->k_base) * n, *rdq = c->dq_ref + (k - c->k_base) * n;
    if (c->kind == KIND_PD) {
        for (int64_t i = 0; i < n; i++)
            u[i] = clip(c->kp[i] * (rq[i] - qv[i]) + c->kd[i] * (rdq[i] - dqv[i]), c->limit[i]);
    } else if (c->kind == KIND_PID) {
        for (int64_t i = 0; i < n; i++) {
            double e = rq[i] - qv[i];
            double raw = c->kp[i] * e + c->kd[i] * (rdq[i] - dqv[i]) + c->ki[i] * c->integ[i];
            double v = clip(raw, c->limit[i]);
            /* anti-windup by conditional integration: not while the error drives further
             * into saturation */
            if (raw == v || (raw > v && e < 0.0) || (raw < v && e > 0.0))
                c->integ[i] = c->integ[i] + c->period * e;
            u[i] = v;
        }
    } else if (c->kind == KIND_CT) {
        const double *acc = c->ddq_ref + (k - c->k_base) * n;
        for (int64_t i = 0; i < n; i++) {
            c->ct_qpos[i] = qv[i];
            c->ct_qvel[i] = dqv[i];
            c->ct_qacc[i] = acc[i] + c->kd[i] * (rdq[i] - dqv[i]) + c->kp[i] * (rq[i] - qv[i]);
        }
        c->mj_inverse(c->ct_model, c->ct_data);
        for (int64_t i = 0; i < n; i++) u[i] = clip(c->ct_qfrc_inverse[i], c->limit[i]);
    } else { /* KIND_SLOTINE_LI, two joints */
        const double *acc = c->ddq_ref + (k - c->k_base) * n;
        double l1 = c->lam[0], l2 = c->lam[1];
        double e1 = qv[0] - rq[0], e2 = qv[1] - rq[1];
        double de1 = dqv[0] - rdq[0], de2 = dqv[1] - rdq[1];
        double v1 = rdq[0] - l1 * e1, v2 = rdq[1] - l2 * e2;
        double a1 = acc[0] - l1 * de1, a2 = acc[1] - l2 * de2;
        double s1 = de1 + l1 * e1, s2 = de2 + l2 * e2;
        double cq = cos(qv[1]), sq = sin(qv[1]);
        double y1[N_THETA] = {a1, 2.0 * cq * a1 + cq * a2 - sq * (dqv[1] * v1 + (dqv[0] + dqv[1]) * v2),
                              a2, v1, 0.0, tanh(dqv[0] / c->fc_width), 0.0};
        double y2[N_THETA] = {0.0, cq * a1 + sq * dqv[0] * v1, a1 + a2, 0.0, v2, 0.0,
                              tanh(dqv[1] / c->fc_width)};
        double t1 = 0.0, t2 = 0.0;
        for (int j = 0; j < N_THETA; j++) {
            t1 = t1 + y1[j] * c->theta[j];
            t2 = t2 + y2[j] * c->theta[j];
        }
        t1 = t1 - c->kd[0] * s1;
        t2 = t2 - c->kd[1] * s2;
        for (int j = 0; j < N_THETA; j++)
            c->theta[j] = c->theta[j] - c->period * c->adapt_gain[j] * (y1[j] * s1 + y2[j] * s2);
        u[0] = clip(t1, c->limit[0]);
        u[1] = clip(t2, c->limit[1]);
    }
}

/* Steps k0 .. k1-1 (loop.run). Returns 0 when the block ran through, 1 when the run ended at
 * step *last (final state or divergence); *last is the last row written; *diverged is 1 when
 * the run diverged there. */
int64_t ioc_run_block(ioc_ctx *c, int64_t k0, int64_t k1, int64_t *last, int64_t *diverged) {
    int64_t n = c->n, cols = 17 * n;
    double qv[16], dqv[16], s[32];
    if (n > 16) return -1;
    for (int64_t k = k0; k < k1; k++) {
        int64_t kb = k - c->k_base;
        double *row = c->rows + kb * cols;
        int bad = 0;
        for (int64_t i = 0; i < n; i++) {
            qv[i] = c->qpos[i];
            dqv[i] = c->qvel[i];
            row[i] = qv[i];
            row[n + i] = dqv[i];
        }
        for (int64_t i = 0; i < n; i++) bad |= !(fabs(dqv[i]) <= c->max_speed);
        for (int64_t i = 0; i < n; i++) bad |= !(fabs(qv[i]) < INFINITY);
        if (c->noise_q) { /* the controller measures; the row keeps the truth */
            for (int64_t i = 0; i < n; i++) {
                qv[i] = qv[i] + c->noise_q[kb * n + i];
                dqv[i] = dqv[i] + c->noise_dq[kb * n + i];
            }
        }
        if (c->kind == KIND_NEURAL) {
            identify(c, qv, dqv, row, s);
        } else {
            for (int64_t i = 2 * n; i < 16 * n; i++) row[i] = NAN;
        }
        if (bad || k == c->steps) {
            for (int64_t i = (c->kind == KIND_NEURAL ? 12 : 16) * n; i < cols; i++) row[i] = NAN;
            *last = k;
            *diverged = bad;
            return 1;
        }
        if (c->kind == KIND_NEURAL) {
            control(c, k, qv, dqv, s, row);
        } else {
            baseline(c, k, qv, dqv, row + 16 * n);
        }
        int ubad = 0;
        for (int64_t i = 0; i < n; i++) ubad |= !(fabs(row[16 * n + i]) < INFINITY);
        if (ubad) {
            *last = k;
            *diverged = 1;
            return 1;
        }
        if (c->dist)
            for (int64_t i = 0; i < n; i++) c->qfrc_applied[i] = c->dist[kb * n + i];
        for (int64_t i = 0; i < n; i++) c->ctrl[i] = row[16 * n + i];
        for (int64_t j = 0; j < c->substeps; j++) c->mj_step(c->model, c->data);
    }
    *last = k1 - 1;
    *diverged = 0;
    return 0;
}

/* The EKF's gain along a neuron's regressors h_k = S(chi_k), P's recursion only (eq. 32-33 and
 * the trace reset): control.stability.ekf_gain_path, operation by operation. p holds P's upper
 * triangle, in and out. */
int64_t ioc_ekf_gain_path(const double *h, int64_t steps, double p0, double q, double r,
                          double eta, double trace_max, double *lam, double *p) {
    double p11 = p[0], p12 = p[1], p22 = p[2];
    int64_t resets = 0;
    for (int64_t k = 0; k < steps; k++) {
        double hk = h[k];
        double ph1 = p11 * hk + p12, ph2 = p12 * hk + p22;
        double m = 1.0 / (r + hk * ph1 + ph2);
        lam[k] = eta * (hk * ph1 + ph2) * m;
        double n11 = p11 - m * ph1 * ph1 + q, n12 = p12 - m * ph1 * ph2;
        double n22 = p22 - m * ph2 * ph2 + q;
        p11 = n11;
        p12 = n12;
        p22 = n22;
        if (p11 + p22 > trace_max) {
            p11 = p0;
            p12 = 0.0;
            p22 = p0;
            resets++;
        }
    }
    p[0] = p11;
    p[1] = p12;
    p[2] = p22;
    return resets;
}
