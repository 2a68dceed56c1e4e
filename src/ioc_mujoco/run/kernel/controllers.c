/* The built-in laws of the engine's control stage: the paper's RHONN + EKF identifier with its
 * inverse optimal law, and the baselines (PD, PID with anti-windup, computed torque, Slotine-Li
 * adaptive).
 *
 * A line-by-line transcription of control/neural.py, paper/ekf.py, paper/inverse_optimal.py,
 * paper/rhonn.py and control/baselines.py, with the same operations in the same order,
 * compiled without floating-point contraction (-ffp-contract=off), so that it gives the same
 * doubles as the Python reference (tests/test_kernel.py checks bit equality). */
#include <math.h>
#include <stdint.h>

#include "engine.h"

#define N_THETA 7

static double sigmoid(double x, double a, double b, double g) {
    return a * 0.5 * (1.0 + tanh(0.5 * b * x)) - g;
}

static double quad(double e1, double e2, double b11, double b12, double b22) {
    return b11 * e1 * e1 + 2.0 * b12 * e1 * e2 + b22 * e2 * e2;
}

static double clip(double u, double lim) { return u < -lim ? -lim : (u > lim ? lim : u); }

/* Steps 1-2 of a period for all joints (neural._identify): ident columns per joint (x, e, w,
 * trace P) at out; S(chi) per neuron into s_now. */
static void identify(ioc_ctrl *c, int64_t n, const double *qv, const double *dqv, double *out,
                     double *s_now) {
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
        double *o = out + 10 * i;
        o[0] = x[0];
        o[1] = x[1];
        o[2] = e[0];
        o[3] = e[1];
        o[4] = w1[0];
        o[5] = w1[1];
        o[6] = w2[0];
        o[7] = w2[1];
        o[8] = P1[0] + P1[2];
        o[9] = P2[0] + P2[2];
    }
    for (int64_t nj = 0; nj < 2 * n; nj++) c->h_prev[nj] = s_now[nj];
    *c->has_prev = 1;
}

/* The law after identification (neural.step): torques into u, cost terms per joint at cost. */
static void neural(ioc_ctrl *c, int64_t n, const double *rq, const double *rdq,
                   const double *qv, const double *dqv, const double *s,
                   const double *limit, double *u, double *cost_out) {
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
        double ui = -c->gain * h / (1.0 + jj);
        double lim = limit[i];
        ui = ui < -lim ? -lim : (ui > lim ? lim : ui);
        c->x[2 * i] = f1;
        c->x[2 * i + 1] = f2 + wf2 * ui;
        /* cost_terms() */
        double ek1 = qv[i] - rq[i], ek2 = dqv[i] - rdq[i];
        double v = 0.5 * quad(ek1, ek2, b11, b12, b22);
        double e1 = f1 - rn1;
        double e2 = f2 + wf2 * ui - rn2;
        double dv = 0.5 * quad(e1, e2, b11, b12, b22) - v;
        double yu = (h + jj * ui) * ui;
        double ell = 2.0 * v - quad(e1, f2 - rn2, b11, b12, b22);
        double *cost = cost_out + 4 * i;
        cost[0] = v;
        cost[1] = dv;
        cost[2] = yu;
        cost[3] = ell;
        u[i] = ui;
    }
}

/* The baselines of baselines.py, one control period; writes u (n). */
static void baseline(const ioc_engine *E, ioc_ctrl *c, int64_t n, const double *rq,
                     const double *rdq, const double *acc, const double *qv, const double *dqv,
                     const double *limit, double *u) {
    if (c->kind == KIND_PD) {
        for (int64_t i = 0; i < n; i++)
            u[i] = clip(c->kp[i] * (rq[i] - qv[i]) + c->kd[i] * (rdq[i] - dqv[i]), limit[i]);
    } else if (c->kind == KIND_PID) {
        for (int64_t i = 0; i < n; i++) {
            double e = rq[i] - qv[i];
            double raw = c->kp[i] * e + c->kd[i] * (rdq[i] - dqv[i]) + c->ki[i] * c->integ[i];
            double v = clip(raw, limit[i]);
            /* anti-windup by conditional integration: not while the error drives further
             * into saturation */
            if (raw == v || (raw > v && e < 0.0) || (raw < v && e > 0.0))
                c->integ[i] = c->integ[i] + c->period * e;
            u[i] = v;
        }
    } else if (c->kind == KIND_CT) {
        for (int64_t i = 0; i < n; i++) {
            int64_t d = c->ct_dadr[i];
            c->ct_qpos[c->ct_qadr[i]] = qv[i];
            c->ct_qvel[d] = dqv[i];
            c->ct_qacc[d] = acc[i] + c->kd[i] * (rdq[i] - dqv[i]) + c->kp[i] * (rq[i] - qv[i]);
        }
        E->mj_inverse(c->ct_model, c->ct_data);
        for (int64_t i = 0; i < n; i++) u[i] = clip(c->ct_qfrc_inverse[c->ct_dadr[i]], limit[i]);
    } else { /* KIND_SLOTINE_LI, two joints */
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
        u[0] = clip(t1, limit[0]);
        u[1] = clip(t2, limit[1]);
    }
}

void ioc_control(const ioc_engine *E, ioc_arm *a, int64_t k, double *row) {
    ioc_ctrl *c = a->ctl;
    int64_t n = a->n, i = k - a->lo;
    const double *qv = a->obs, *dqv = a->obs + n;
    const double *rq = a->q_ref + i * n, *rdq = a->dq_ref + i * n;
    double *u = row + a->col_u;
    if (c->kind == KIND_NEURAL) {
        double s[2 * MAX_JOINTS];
        identify(c, n, qv, dqv, row + a->col_ctrl, s);
        neural(c, n, rq, rdq, qv, dqv, s, a->limit, u, row + a->col_ctrl + 10 * n);
    } else {
        baseline(E, c, n, rq, rdq, a->ddq_ref + i * n, qv, dqv, a->limit, u);
    }
}

void ioc_control_observe(ioc_arm *a, double *row) {
    ioc_ctrl *c = a->ctl;
    if (c->kind == KIND_NEURAL) {
        double s[2 * MAX_JOINTS];
        int64_t n = a->n;
        identify(c, n, a->obs, a->obs + n, row + a->col_ctrl, s);
        for (int64_t j = a->col_ctrl + 10 * n; j < a->col_ctrl + 14 * n; j++) row[j] = NAN;
    }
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
