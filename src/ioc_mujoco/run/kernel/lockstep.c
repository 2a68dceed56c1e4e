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

/* A pool of worker threads for ioc_lock_step. A period's arms are cut into shares that the
 * caller's thread and the workers claim one at a time: a worker that wakes late (a busy
 * machine) finds the shares taken and goes back to sleep, so the pool is never much slower
 * than the caller's thread alone. The caller claims from the first share on, the workers from
 * the last one back, so that from period to period an arm tends to stay on the same core and
 * in its cache. Which thread steps an arm changes none of its numbers. */
#define MAX_THREADS 64
#define SHARES_PER_THREAD 4

typedef struct {
    int64_t threads; /* the caller's thread included */
    pthread_t th[MAX_THREADS];
    pthread_mutex_t mu;
    pthread_cond_t go, done;
    int64_t shares, front, back, completed, total, quit; /* unclaimed: front..back */
    ioc_lock *L;
} ioc_pool;

static void share(int64_t B, int64_t parts, int64_t index, int64_t *b0, int64_t *b1) {
    *b0 = B * index / parts;
    *b1 = B * (index + 1) / parts;
}

/* Claim and step shares until none is left (from the front for the caller, from the back
 * for a worker); called and returning with the lock held. */
static void work(ioc_pool *pool, int from_back) {
    while (pool->front <= pool->back) {
        int64_t index = from_back ? __atomic_fetch_sub(&pool->back, 1, __ATOMIC_RELEASE)
                                  : __atomic_fetch_add(&pool->front, 1, __ATOMIC_RELEASE);
        int64_t parts = pool->shares, b0, b1;
        ioc_lock *L = pool->L;
        pthread_mutex_unlock(&pool->mu);
        share(L->B, parts, index, &b0, &b1);
        int64_t changed = ioc_lock_step(L, b0, b1);
        changed += ioc_lock_observe(L, b0, b1);
        pthread_mutex_lock(&pool->mu);
        pool->total += changed;
        if (++pool->completed == pool->shares) pthread_cond_signal(&pool->done);
    }
}

/* Wait up to SPIN_NS for the next period's shares before sleeping on the condition: the
 * caller's Python between two periods takes tens of microseconds, about what a sleeping thread
 * takes to wake on a virtual machine (measured with 64 arms, alternated: the C step of a
 * period a median of 219 us with the spin, 274 without; scripts/bench_vector_parts.py). The spin
 * yields the core to any other runnable thread, so it costs nothing on a busy machine but
 * the wake-up it saves. The shared indices are written with atomics for this lock-free read;
 * the claim itself stays under the lock. Called and returning with the lock held. */
#define SPIN_NS 200000
static void spin(ioc_pool *pool) {
    struct timespec t0, t;
    pthread_mutex_unlock(&pool->mu);
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int64_t i = 1;; i++) {
        int64_t front = __atomic_load_n(&pool->front, __ATOMIC_ACQUIRE);
        if (front <= __atomic_load_n(&pool->back, __ATOMIC_ACQUIRE) ||
            __atomic_load_n(&pool->quit, __ATOMIC_ACQUIRE))
            break;
#if defined(__x86_64__) || defined(__i386__)
        __builtin_ia32_pause();
#endif
        if (i % 64 == 0) {
            sched_yield();
            clock_gettime(CLOCK_MONOTONIC, &t);
            if ((t.tv_sec - t0.tv_sec) * 1000000000L + (t.tv_nsec - t0.tv_nsec) > SPIN_NS) break;
        }
    }
    pthread_mutex_lock(&pool->mu);
}

static void *worker(void *p) {
    ioc_pool *pool = (ioc_pool *)p;
    pthread_mutex_lock(&pool->mu);
    for (;;) {
        if (!pool->quit && pool->front > pool->back) spin(pool);
        while (!pool->quit && pool->front > pool->back) pthread_cond_wait(&pool->go, &pool->mu);
        if (pool->quit) break;
        work(pool, 1);
    }
    pthread_mutex_unlock(&pool->mu);
    return NULL;
}

ioc_pool *ioc_pool_new(int64_t threads) {
    if (threads < 2) return NULL; /* one thread: the caller steps alone */
    if (threads > MAX_THREADS) threads = MAX_THREADS;
    ioc_pool *pool = calloc(1, sizeof(ioc_pool));
    if (!pool) return NULL;
    pool->back = -1; /* no share to claim yet */
    pool->threads = threads;
    pthread_mutex_init(&pool->mu, NULL);
    pthread_cond_init(&pool->go, NULL);
    pthread_cond_init(&pool->done, NULL);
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
    pthread_cond_destroy(&pool->done);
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
    int64_t parts = pool->threads * SHARES_PER_THREAD;
    pthread_mutex_lock(&pool->mu);
    pool->L = L;
    pool->shares = parts < L->B ? parts : L->B;
    pool->completed = pool->total = 0;
    __atomic_store_n(&pool->front, 0, __ATOMIC_RELEASE);
    __atomic_store_n(&pool->back, pool->shares - 1, __ATOMIC_RELEASE);
    pthread_cond_broadcast(&pool->go);
    work(pool, 0);
    while (pool->completed < pool->shares) pthread_cond_wait(&pool->done, &pool->mu);
    int64_t changed = pool->total;
    pthread_mutex_unlock(&pool->mu);
    return changed;
}

/* The vector env's per-period outputs for every arm, as env.reward and env.clip_observation
 * compute them in numpy, operation for operation: the reward -(|q - q_ref|^2 + w |dq -
 * dq_ref|^2) of the true state (``failed`` where that is not finite), the sums taken in index
 * order (numpy's order for fewer than 8 terms, which the caller checks), and the measured
 * observation with NaN as 0 and infinities as +-1e300, clipped to +-high. */
void ioc_lock_outputs(const ioc_lock *L, const double *high, double w, double failed,
                      double *reward, double *obs_out) {
    int64_t n = L->n;
    for (int64_t b = 0; b < L->B; b++) {
        const double *st = L->state + b * 2 * n, *o = L->obs + b * 4 * n;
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
}
