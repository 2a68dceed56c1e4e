/* B arms in lockstep: the physics of one control period for every arm in C, on a small pool
 * of threads, between two calls of one Python controller for all of them (run/lockstep.py).
 *
 * It does what loop.py does around a user's controller, in the same order and with the same
 * operations (clip, then mj_step substeps; divergence read before the controller runs), so
 * that each arm's rows equal those of its single run bit for bit (tests/test_lockstep.py).
 * Per arm: its own MjModel and MjData, its step k, its block of inputs and of rows.
 */
#define _POSIX_C_SOURCE 200112L /* clock_gettime under -std=c99 */
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdint.h>
#include <stdlib.h>
#include <time.h>

typedef void (*mj_step_fn)(const void *m, void *d);

enum { RUNNING = 0, ENDED = 1, DIVERGED = 2, NEEDS_BLOCK = 3 };
#define N_DIAG 14 /* the neural controller's diagnostic columns per joint, NaN here */

typedef struct {
    int64_t B, n, cols, substeps, n_extra;
    mj_step_fn mj_step;
    /* per arm (B) */
    void **model, **data;
    double **qpos, **qvel, **ctrl, **qfrc_applied;
    const int64_t *simple;           /* qpos = qvel = ctrl = the joints, gear 1 */
    const int64_t *qadr, *dadr, *act; /* (B, n) */
    const double *inv_gear, *limit;   /* (B, n) */
    const double *max_speed;          /* (B) */
    const int64_t *steps;             /* (B) */
    int64_t *k, *status;              /* (B) */
    /* per arm block views, set by the caller at each block: row 0 = step lo */
    const int64_t *lo, *hi;
    double **rows;
    const double **q_ref, **dq_ref, **noise_q, **noise_dq, **dist; /* noise, dist: NULL = none */
    /* lockstep arrays */
    double *obs;        /* (B, 4n): measured q, dq; q_ref, dq_ref at the arm's step */
    double *state;      /* (B, 2n): the true q, dq there */
    const double *u;    /* (B, n) the controller's torques */
    const double *extra; /* (B, n_extra) its signals */
} ioc_lock;

/* Read the state of arms b0..b1-1 at their step: write it into their row, state and obs, and
 * end the arms whose state broke the bound or that reached their last step. Returns the
 * number of arms that ended. */
int64_t ioc_lock_observe(ioc_lock *L, int64_t b0, int64_t b1) {
    int64_t n = L->n, ended = 0;
    for (int64_t b = b0; b < b1; b++) {
        if (L->status[b] != RUNNING) continue;
        int64_t k = L->k[b], i = k - L->lo[b];
        double *row = L->rows[b] + i * L->cols;
        const double *qpos = L->qpos[b], *qvel = L->qvel[b];
        const int64_t *qa = L->qadr + b * n, *da = L->dadr + b * n;
        double *o = L->obs + b * 4 * n;
        int bad = 0;
        for (int64_t j = 0; j < n; j++) {
            row[j] = qpos[qa[j]];
            row[n + j] = qvel[da[j]];
        }
        for (int64_t j = 0; j < n; j++) bad |= !(fabs(row[n + j]) <= L->max_speed[b]);
        for (int64_t j = 0; j < n; j++) bad |= !(fabs(row[j]) < INFINITY);
        for (int64_t j = 2 * n; j < (2 + N_DIAG) * n; j++) row[j] = NAN;
        const double *rq = L->q_ref[b] + i * n, *rdq = L->dq_ref[b] + i * n;
        double *st = L->state + b * 2 * n;
        for (int64_t j = 0; j < n; j++) {
            st[j] = o[j] = row[j];
            st[n + j] = o[n + j] = row[n + j];
            o[2 * n + j] = rq[j];
            o[3 * n + j] = rdq[j];
        }
        if (L->noise_q[b]) { /* the controller measures; the row keeps the truth */
            const double *nq = L->noise_q[b] + i * n, *ndq = L->noise_dq[b] + i * n;
            for (int64_t j = 0; j < n; j++) {
                o[j] = o[j] + nq[j];
                o[n + j] = o[n + j] + ndq[j];
            }
        }
        if (bad || k == L->steps[b]) { /* its final row, with no control */
            for (int64_t j = (2 + N_DIAG) * n; j < L->cols; j++) row[j] = NAN;
            L->status[b] = bad ? DIVERGED : ENDED;
            ended++;
        }
    }
    return ended;
}

/* Hold the controller's torques over one period on arms b0..b1-1: clip, log, step. Arms whose
 * torques are not finite end (diverged); arms whose block is used up wait for the next one.
 * Returns the number of arms that ended or wait. */
int64_t ioc_lock_step(ioc_lock *L, int64_t b0, int64_t b1) {
    int64_t n = L->n, changed = 0, u_col = (2 + N_DIAG) * n;
    for (int64_t b = b0; b < b1; b++) {
        if (L->status[b] != RUNNING) continue;
        int64_t k = L->k[b], i = k - L->lo[b];
        double *row = L->rows[b] + i * L->cols;
        const double *ub = L->u + b * n, *lim = L->limit + b * n;
        int ubad = 0;
        for (int64_t j = 0; j < n; j++) {
            double v = ub[j], l = lim[j];
            row[u_col + j] = v < -l ? -l : (v > l ? l : v);
            ubad |= !(fabs(row[u_col + j]) < INFINITY);
        }
        for (int64_t j = 0; j < L->n_extra; j++) row[u_col + n + j] = L->extra[b * L->n_extra + j];
        if (ubad) {
            L->status[b] = DIVERGED;
            changed++;
            continue;
        }
        const int64_t *da = L->dadr + b * n, *act = L->act + b * n;
        if (L->dist[b]) {
            const double *d = L->dist[b] + i * n;
            for (int64_t j = 0; j < n; j++) L->qfrc_applied[b][da[j]] = d[j];
        }
        double *ctrl = L->ctrl[b];
        if (L->simple[b]) {
            for (int64_t j = 0; j < n; j++) ctrl[j] = row[u_col + j];
        } else {
            const double *g = L->inv_gear + b * n;
            for (int64_t j = 0; j < n; j++) ctrl[act[j]] = row[u_col + j] * g[j];
        }
        for (int64_t s = 0; s < L->substeps; s++) L->mj_step(L->model[b], L->data[b]);
        L->k[b] = k + 1;
        if (k + 1 == L->hi[b]) {
            L->status[b] = NEEDS_BLOCK;
            changed++;
        }
    }
    return changed;
}

/* A pool of worker threads for ioc_lock_step. A period's arms are cut into small shares
 * that the caller's thread and the workers claim one at a time, without a lock: the caller
 * from the first share on, the workers from the last one back, so that from period to period
 * an arm tends to stay on the same core and in its cache. The unclaimed shares front..back
 * are one atomic word (front in the low half, back in the high half), claimed by
 * compare-and-swap. A worker that wakes late (a busy machine) finds the shares taken and
 * waits again, so the pool is never much slower than the caller's thread alone. The caller
 * waits for the last share by spinning, not on a condition: a sleeping thread takes tens of
 * microseconds to wake on a virtual machine, a tenth of a 64-arm period. Which thread steps
 * an arm changes none of its numbers. */
#define MAX_THREADS 64
#define ARMS_PER_SHARE 2 /* about 10 us of two-link physics: the claims' cost stays small */

typedef struct {
    int64_t threads; /* the caller's thread included */
    pthread_t th[MAX_THREADS];
    pthread_mutex_t mu; /* for sleeping workers only */
    pthread_cond_t go;
    uint64_t range; /* unclaimed shares: front | back << 32, empty when front > back */
    int64_t shares, completed, total, quit;
    ioc_lock *L;
} ioc_pool;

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

static void share(int64_t B, int64_t parts, int64_t index, int64_t *b0, int64_t *b1) {
    *b0 = B * index / parts;
    *b1 = B * (index + 1) / parts;
}

/* Claim and step shares until none is left. The period's context is read after a claim,
 * which orders it after the caller's publication of that period. */
static void work(ioc_pool *pool, int from_back) {
    int64_t index;
    while ((index = claim(pool, from_back)) >= 0) {
        ioc_lock *L = pool->L;
        int64_t b0, b1;
        share(L->B, pool->shares, index, &b0, &b1);
        int64_t changed = ioc_lock_step(L, b0, b1);
        changed += ioc_lock_observe(L, b0, b1);
        __atomic_fetch_add(&pool->total, changed, __ATOMIC_RELAXED);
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

/* ioc_lock_step over all arms, shared among the pool's threads (pool NULL: this thread),
 * each arm still running then observed at its new step by the same thread
 * (ioc_lock_observe), so that the observation runs in parallel too. */
int64_t ioc_lock_step_all(ioc_lock *L, ioc_pool *pool) {
    if (!pool || L->B < pool->threads) {
        int64_t changed = ioc_lock_step(L, 0, L->B); /* before the observation, in sequence */
        return changed + ioc_lock_observe(L, 0, L->B);
    }
    int64_t shares = (L->B + ARMS_PER_SHARE - 1) / ARMS_PER_SHARE;
    if (shares < pool->threads) shares = pool->threads;
    pool->L = L;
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

/* np.clip(v, lo, hi) for doubles, comparison for comparison (numpy's _NPY_CLIP: NaN kept,
 * and a bound returned where v equals it, which decides the sign of a zero). */
static double np_clip(double v, double lo, double hi) {
    if (v != v) return v;
    v = v > lo ? v : lo;
    return v < hi ? v : hi;
}

/* The vector env's torques from its actions (B, n), as env.torques computes them in numpy,
 * then ioc_lock_step_all: ``normalized`` actions are fractions of the limits, clipped to
 * [-1, 1] and scaled; the others are torques, clipped to the limits. */
int64_t ioc_lock_act(ioc_lock *L, ioc_pool *pool, const double *a, int64_t normalized) {
    double *u = (double *)L->u;
    for (int64_t i = 0; i < L->B * L->n; i++) {
        double l = L->limit[i];
        u[i] = normalized ? np_clip(a[i], -1.0, 1.0) * l : np_clip(a[i], -l, l);
    }
    return ioc_lock_step_all(L, pool);
}

/* The vector env's per-period outputs for every arm, as its numpy code would give them
 * (env.reward, env.clip_observation), operation for operation:
 * - with ``sum_rewards``, the reward -(|q - q_ref|^2 + w |dq - dq_ref|^2) of the true state
 *   (``failed`` where that is not finite), the sums taken in index order (numpy's order for
 *   fewer than 8 terms, which the caller checks); without, ``reward`` holds the rewards;
 * - the terminated (diverged) and truncated (last step) flags, and their union ``done``, of
 *   the arms not in ``resetting`` (their reward 0: they reset instead of stepping); an arm
 *   terminated by torques that are not finite gets ``failed``;
 * - the measured observation with NaN as 0 and infinities as +-1e300, clipped to +-high.
 * Returns the number of arms done. */
int64_t ioc_lock_outputs(const ioc_lock *L, const double *high, double w, double failed,
                         const uint8_t *resetting, int64_t sum_rewards, double *reward,
                         double *obs_out, uint8_t *terminated, uint8_t *truncated,
                         uint8_t *done) {
    int64_t n = L->n, n_done = 0;
    for (int64_t b = 0; b < L->B; b++) {
        const double *st = L->state + b * 2 * n, *o = L->obs + b * 4 * n, *u = L->u + b * n;
        if (sum_rewards) {
            double s1 = 0.0, s2 = 0.0;
            for (int64_t j = 0; j < n; j++) {
                double e = st[j] - o[2 * n + j];
                s1 += e * e;
            }
            for (int64_t j = 0; j < n; j++) {
                double e = st[n + j] - o[3 * n + j];
                s2 += e * e;
            }
            double err = s1 + w * s2;
            reward[b] = fabs(err) < INFINITY ? -err : failed;
        }
        int reset = resetting[b] != 0, status = (int)L->status[b];
        terminated[b] = !reset && status == DIVERGED;
        truncated[b] = !reset && status == ENDED;
        done[b] = terminated[b] | truncated[b];
        n_done += done[b];
        if (reset) reward[b] = 0.0;
        if (terminated[b]) {
            int ubad = 0;
            for (int64_t j = 0; j < n; j++) ubad |= !(fabs(u[j]) < INFINITY);
            if (ubad) reward[b] = failed;
        }
        double *out = obs_out + b * 4 * n;
        for (int64_t j = 0; j < 4 * n; j++) {
            double v = o[j], h = high[j];
            if (v != v) v = 0.0;
            else if (v == INFINITY) v = 1e300;
            else if (v == -INFINITY) v = -1e300;
            v = v < -h ? -h : v;
            out[j] = v > h ? h : v;
        }
    }
    return n_done;
}
