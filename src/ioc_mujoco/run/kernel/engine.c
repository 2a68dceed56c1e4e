/* The stepping engine in C: one control period of B arms, stated once.
 *
 *   sense    the true state into the row, the measured state (noise added, then the chain's
 *            encoder, velocity source and delay) and the reference into obs; the state's
 *            bound and the run's last step end the arm
 *   control  a built-in law (controllers.c), or the caller's torques handed over in u
 *   actuate  torques that are not finite end the arm unstepped; the chain's command delay,
 *            rate limit, drive and motor; the disturbance torque
 *   advance  the torques held over the period's mj_step substeps
 *
 * run/engine.py states the same period in Python (the readable reference, and the engine of
 * Euler plants and of a single Python controller); both give the same doubles
 * (tests/test_kernel.py, tests/test_chain.py). Arms with a built-in law run whole blocks in one call
 * (ioc_run_block); arms driven by the caller (a batched controller, a Gymnasium agent) run one
 * period per call for all of them, on a small pool of threads (ioc_period). mj_step and
 * mj_inverse are reached through pointers that the caller hands over, so nothing here links
 * against MuJoCo or needs its headers. */
#define _POSIX_C_SOURCE 200112L /* clock_gettime under -std=c99 */
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <stdlib.h>
#include <time.h>

#include "engine.h"

static double *row_of(const ioc_arm *a, int64_t k) { return a->rows + (k - a->lo) * a->cols; }

/* The chain's sense stages (run/chain.py ChainState.sense): the measured q, dq in m (2n) at
 * step k become what the controller reads. */
static void chain_sense(ioc_chain *c, int64_t n, int64_t k, double *m) {
    if (c->play) { /* the motor's angle follows once the joint crosses the gap */
        for (int64_t j = 0; j < n; j++) {
            double v = m[j], mq = k == 0 ? v : c->motor_q[j], half = 0.5 * c->play[j];
            mq = v - half > mq ? v - half : (v + half < mq ? v + half : mq);
            c->motor_q[j] = mq;
            m[j] = mq;
        }
    }
    if (c->quantum) {
        for (int64_t j = 0; j < n; j++) {
            double q = c->quantum[j];
            if (q > 0.0) m[j] = q * floor(m[j] / q);
        }
    }
    if (c->velocity != VEL_TRUE) {
        for (int64_t j = 0; j < n; j++) {
            double d = k == 0 ? 0.0 : (m[j] - c->q_prev[j]) / c->period;
            if (c->velocity == VEL_FILTERED) {
                d = c->v_filt[j] + c->velocity_alpha * (d - c->v_filt[j]);
                c->v_filt[j] = d;
            }
            m[n + j] = d;
        }
    }
    for (int64_t j = 0; j < n; j++) c->q_prev[j] = m[j];
    if (c->sensor_delay) {
        int64_t ring = c->sensor_delay + 1;
        double *slot = c->meas + (k % ring) * 2 * n;
        for (int64_t j = 0; j < 2 * n; j++) slot[j] = m[j];
        const double *out = c->meas + (k >= c->sensor_delay ? (k - c->sensor_delay) % ring : 0) * 2 * n;
        for (int64_t j = 0; j < 2 * n; j++) m[j] = out[j];
    }
}

/* The chain's actuate stages (run/chain.py ChainState.actuate): the command u at step k into
 * the torque x that reaches the joints, at their true speeds w. */
static void chain_actuate(ioc_chain *c, int64_t n, int64_t k, const double *u, const double *w,
                          double *x) {
    for (int64_t j = 0; j < n; j++) x[j] = c->gain ? c->gain[j] * u[j] : u[j];
    if (c->command_delay) {
        int64_t ring = c->command_delay + 1;
        double *slot = c->cmd + (k % ring) * n;
        for (int64_t j = 0; j < n; j++) slot[j] = x[j];
        if (k >= c->command_delay) {
            const double *out = c->cmd + ((k - c->command_delay) % ring) * n;
            for (int64_t j = 0; j < n; j++) x[j] = out[j];
        } else {
            for (int64_t j = 0; j < n; j++) x[j] = 0.0;
        }
    }
    if (c->rate_step) {
        for (int64_t j = 0; j < n; j++) {
            double r = c->rate_step[j], d = x[j] - c->u_prev[j];
            x[j] = c->u_prev[j] + (d < -r ? -r : (d > r ? r : d));
            c->u_prev[j] = x[j];
        }
    }
    if (c->drive_beta) {
        for (int64_t j = 0; j < n; j++) {
            c->y[j] = c->y[j] + c->drive_beta[j] * (x[j] - c->y[j]);
            x[j] = c->y[j];
        }
    }
    if (c->motor) {
        for (int64_t j = 0; j < n; j++) {
            const double *mo = c->motor + 4 * j;
            double km = mo[0], r = mo[1], v = mo[2], cap = km * mo[3];
            if (!(km > 0.0)) continue;
            double hi = km / r * (v - km * w[j]), lo = km / r * (-v - km * w[j]);
            lo = lo > -cap ? lo : -cap;
            hi = hi < cap ? hi : cap;
            x[j] = x[j] < lo ? lo : (x[j] > hi ? hi : x[j]);
        }
    }
}

/* sense: arm a at its step k. Returns 1 when the arm ended there (its bound broken, or its
 * last step): its row is then complete, with no torque. */
static int sense(ioc_arm *a) {
    int64_t n = a->n, k = *a->k, i = k - a->lo;
    double *row = row_of(a, k), *o = a->obs, *st = a->state;
    const double *qpos = a->qpos, *qvel = a->qvel;
    int bad = 0;
    for (int64_t j = 0; j < n; j++) {
        row[j] = qpos[a->qadr[j]];
        row[n + j] = qvel[a->dadr[j]];
    }
    for (int64_t j = 0; j < n; j++) bad |= !(fabs(row[n + j]) <= a->max_speed);
    for (int64_t j = 0; j < n; j++) bad |= !(fabs(row[j]) < INFINITY);
    const double *rq = a->q_ref + i * n, *rdq = a->dq_ref + i * n;
    for (int64_t j = 0; j < n; j++) {
        st[j] = o[j] = row[j];
        st[n + j] = o[n + j] = row[n + j];
        o[2 * n + j] = rq[j];
        o[3 * n + j] = rdq[j];
    }
    if (a->noise_q) { /* the controller measures; the row keeps the truth */
        const double *nq = a->noise_q + i * n, *ndq = a->noise_dq + i * n;
        for (int64_t j = 0; j < n; j++) {
            o[j] = o[j] + nq[j];
            o[n + j] = o[n + j] + ndq[j];
        }
    }
    if (a->chain) { /* what the controller reads, into its row */
        chain_sense(a->chain, n, k, o);
        for (int64_t j = 0; j < 2 * n; j++) row[a->col_meas + j] = o[j];
    }
    if (bad || k == a->steps) { /* its final row, with no torque */
        for (int64_t j = a->col_u; j < a->cols; j++) row[j] = NAN;
        if (a->chain)
            for (int64_t j = 0; j < 2 * n; j++) row[a->col_meas + j] = o[j];
        if (a->ctl) ioc_control_observe(a, row);
        *a->status = bad ? DIVERGED : ENDED;
        return 1;
    }
    return 0;
}

/* control, actuate and advance: arm a's period from its sensed step k, then sense the next
 * step. Returns 1 when the arm ended or used up its block. */
static int period(const ioc_engine *E, ioc_arm *a) {
    int64_t n = a->n, k = *a->k, i = k - a->lo;
    double *row = row_of(a, k), *u = row + a->col_u;
    if (a->ctl) {
        ioc_control(E, a, k, row);
    } else { /* the caller's torques, clipped to the limits, and its signals */
        for (int64_t j = 0; j < n; j++) {
            double v = a->u[j], l = a->limit[j];
            u[j] = v < -l ? -l : (v > l ? l : v);
        }
        for (int64_t j = 0; j < a->n_ctrl; j++) row[a->col_ctrl + j] = a->extra[j];
    }
    int ubad = 0;
    for (int64_t j = 0; j < n; j++) ubad |= !(fabs(u[j]) < INFINITY);
    if (ubad) { /* diverged: the arm is not stepped */
        if (a->chain)
            for (int64_t j = 0; j < n; j++) row[a->col_applied + j] = NAN;
        *a->status = DIVERGED;
        return 1;
    }
    const double *x = u; /* the torque that reaches the joints */
    if (a->chain) {
        double *applied = row + a->col_applied;
        chain_actuate(a->chain, n, k, u, row + n, applied);
        x = applied;
    }
    if (a->dist) {
        const double *d = a->dist + i * n;
        for (int64_t j = 0; j < n; j++) a->qfrc_applied[a->dadr[j]] = d[j];
    }
    for (int64_t j = 0; j < n; j++) a->ctrl[a->act[j]] = x[j] * a->inv_gear[j];
    for (int64_t s = 0; s < a->substeps; s++) E->mj_step(a->model, a->data);
    *a->k = k + 1;
    if (k + 1 == a->hi) {
        *a->status = NEEDS_BLOCK;
        return 1;
    }
    return sense(a);
}

/* The arms b0..b1-1 that run sensed at their step (a run's start, or a new block). Returns
 * the number that ended there. */
int64_t ioc_sense(ioc_engine *E, int64_t b0, int64_t b1) {
    int64_t ended = 0;
    for (int64_t b = b0; b < b1; b++) {
        ioc_arm *a = E->arms + b;
        if (*a->status == RUNNING) ended += sense(a);
    }
    return ended;
}

/* Arm b, with a built-in law, from its sensed step through its block. Returns its status. */
int64_t ioc_run_block(ioc_engine *E, int64_t b) {
    ioc_arm *a = E->arms + b;
    if (a->n > MAX_JOINTS || !a->ctl) return -1;
    while (*a->status == RUNNING) period(E, a);
    return *a->status;
}

static int64_t periods(ioc_engine *E, int64_t b0, int64_t b1) {
    int64_t changed = 0;
    for (int64_t b = b0; b < b1; b++) {
        ioc_arm *a = E->arms + b;
        if (*a->status == RUNNING) changed += period(E, a);
    }
    return changed;
}

/* A pool of worker threads for the periods of many arms. A period's arms are cut into small
 * shares that the caller's thread and the workers claim one at a time, without a lock: the
 * caller from the first share on, the workers from the last one back, so that from period to
 * period an arm tends to stay on the same core and in its cache. The unclaimed shares
 * front..back are one atomic word (front in the low half, back in the high half), claimed by
 * compare-and-swap. A worker that wakes late (a busy machine) finds the shares taken and
 * waits again, so the pool is never much slower than the caller's thread alone. The caller
 * waits for the last share by spinning, not on a condition: a sleeping thread takes tens of
 * microseconds to wake on a virtual machine, a tenth of a 64-arm period. Which thread steps
 * an arm changes none of its numbers. */
#define MAX_THREADS 64
#define ARMS_PER_SHARE 2 /* about 10 us of two-link physics: the claims' cost stays small */

struct ioc_pool {
    int64_t threads; /* the caller's thread included */
    pthread_t th[MAX_THREADS];
    pthread_mutex_t mu; /* for sleeping workers only */
    pthread_cond_t go;
    uint64_t range; /* unclaimed shares: front | back << 32, empty when front > back */
    int64_t shares, completed, total, quit;
    ioc_engine *E;
};

#define FRONT(r) ((int64_t)(int32_t)(uint32_t)(r))
#define BACK(r) ((int64_t)(int32_t)(uint32_t)((r) >> 32))
#define RANGE(f, b) ((uint64_t)(uint32_t)(int32_t)(f) | ((uint64_t)(uint32_t)(int32_t)(b) << 32))
#define EMPTY RANGE(0, -1)

static int has_shares(ioc_pool *pool) {
    uint64_t r = __atomic_load_n(&pool->range, __ATOMIC_ACQUIRE);
    return FRONT(r) <= BACK(r);
}

/* The next share from the front (the caller) or the back (a worker), or -1 if none is left. */
static int64_t claim(ioc_pool *pool, int from_back) {
    uint64_t r = __atomic_load_n(&pool->range, __ATOMIC_ACQUIRE);
    for (;;) {
        int64_t f = FRONT(r), b = BACK(r);
        if (f > b) return -1;
        uint64_t next = from_back ? RANGE(f, b - 1) : RANGE(f + 1, b);
        if (__atomic_compare_exchange_n(&pool->range, &r, next, 1, __ATOMIC_ACQ_REL,
                                        __ATOMIC_ACQUIRE))
            return from_back ? b : f;
    }
}

/* Claim and run shares until none is left. The period's engine is read after a claim, which
 * orders it after the caller's publication of that period. */
static void work(ioc_pool *pool, int from_back) {
    int64_t index;
    while ((index = claim(pool, from_back)) >= 0) {
        ioc_engine *E = pool->E;
        int64_t b0 = E->B * index / pool->shares, b1 = E->B * (index + 1) / pool->shares;
        __atomic_fetch_add(&pool->total, periods(E, b0, b1), __ATOMIC_RELAXED);
        __atomic_fetch_add(&pool->completed, 1, __ATOMIC_RELEASE);
    }
}

static void relax(int64_t i) {
#if defined(__x86_64__) || defined(__i386__)
    __builtin_ia32_pause();
#endif
    if (i % 64 == 0) sched_yield(); /* the core to any other runnable thread */
}

static int64_t elapsed_ns(const struct timespec *t0) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (t.tv_sec - t0->tv_sec) * 1000000000L + (t.tv_nsec - t0->tv_nsec);
}

/* A worker waits up to SPIN_NS for the next period's shares before sleeping on the condition:
 * the caller's Python between two periods takes tens of microseconds, about what a sleeping
 * thread takes to wake on a virtual machine. The spin yields the core to any other runnable
 * thread, so it costs nothing on a busy machine but the wake-up it saves. */
#define SPIN_NS 200000
static void *worker(void *p) {
    ioc_pool *pool = (ioc_pool *)p;
    for (;;) {
        struct timespec t0;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (int64_t i = 1; !has_shares(pool) && !__atomic_load_n(&pool->quit, __ATOMIC_ACQUIRE);
             i++) {
            relax(i);
            if (i % 64 == 0 && elapsed_ns(&t0) > SPIN_NS) {
                pthread_mutex_lock(&pool->mu); /* the caller publishes under this lock */
                while (!has_shares(pool) && !__atomic_load_n(&pool->quit, __ATOMIC_ACQUIRE))
                    pthread_cond_wait(&pool->go, &pool->mu);
                pthread_mutex_unlock(&pool->mu);
                clock_gettime(CLOCK_MONOTONIC, &t0); /* woken: a full spin before sleeping again */
            }
        }
        if (__atomic_load_n(&pool->quit, __ATOMIC_ACQUIRE)) return NULL;
        work(pool, 1);
    }
}

ioc_pool *ioc_pool_new(int64_t threads) {
    if (threads < 2) return NULL; /* one thread: the caller steps alone */
    if (threads > MAX_THREADS) threads = MAX_THREADS;
    ioc_pool *pool = calloc(1, sizeof(ioc_pool));
    if (!pool) return NULL;
    pool->range = EMPTY;
    pool->threads = threads;
    pthread_mutex_init(&pool->mu, NULL);
    pthread_cond_init(&pool->go, NULL);
    for (int64_t t = 1; t < threads; t++) {
        if (pthread_create(&pool->th[t], NULL, worker, pool) != 0) {
            pool->threads = t; /* the ones started so far */
            break;
        }
    }
    return pool;
}

void ioc_pool_free(ioc_pool *pool) {
    if (!pool) return;
    pthread_mutex_lock(&pool->mu);
    __atomic_store_n(&pool->quit, 1, __ATOMIC_RELEASE);
    pthread_cond_broadcast(&pool->go);
    pthread_mutex_unlock(&pool->mu);
    for (int64_t t = 1; t < pool->threads; t++) pthread_join(pool->th[t], NULL);
    pthread_mutex_destroy(&pool->mu);
    pthread_cond_destroy(&pool->go);
    free(pool);
}

/* One period of every running arm (the caller's torques in their u), shared among the pool's
 * threads (pool NULL: this thread); each arm then sensed at its next step by the thread that
 * stepped it. Returns the number of arms that ended or used up their block. */
int64_t ioc_period(ioc_engine *E, ioc_pool *pool) {
    if (!pool || E->B < pool->threads) return periods(E, 0, E->B);
    int64_t shares = (E->B + ARMS_PER_SHARE - 1) / ARMS_PER_SHARE;
    if (shares < pool->threads) shares = pool->threads;
    pool->E = E;
    pool->shares = shares;
    __atomic_store_n(&pool->total, 0, __ATOMIC_RELAXED);
    __atomic_store_n(&pool->completed, 0, __ATOMIC_RELAXED);
    pthread_mutex_lock(&pool->mu); /* a worker about to sleep sees the shares or the signal */
    __atomic_store_n(&pool->range, RANGE(0, shares - 1), __ATOMIC_RELEASE);
    pthread_cond_broadcast(&pool->go);
    pthread_mutex_unlock(&pool->mu);
    work(pool, 0);
    for (int64_t i = 1; __atomic_load_n(&pool->completed, __ATOMIC_ACQUIRE) < shares; i++)
        relax(i);
    return __atomic_load_n(&pool->total, __ATOMIC_RELAXED);
}
