/* The Gymnasium environments' side of a period (env.py), for B arms in one call: the torques
 * the actions ask for, and after the engine's period the rewards, bounded observations and
 * episode flags. Each repeats env.py's numpy operations in the same order, bit for bit
 * (tests/test_vector_env.py). */
#include <math.h>
#include <stdint.h>

#include "engine.h"

/* np.clip(v, lo, hi) for doubles, comparison for comparison (numpy's _NPY_CLIP: NaN kept,
 * and a bound returned where v equals it, which decides the sign of a zero). */
static double np_clip(double v, double lo, double hi) {
    if (v != v) return v;
    v = v > lo ? v : lo;
    return v < hi ? v : hi;
}

/* The torques of the actions (B, n), as env.torques computes them: ``normalized`` actions are
 * fractions of the limits, clipped to [-1, 1] and scaled; the others are torques, clipped to
 * the limits. Then the engine's period (ioc_period); returns what it returns. */
int64_t ioc_env_act(ioc_engine *E, ioc_pool *pool, const double *actions, int64_t normalized) {
    for (int64_t b = 0; b < E->B; b++) {
        ioc_arm *a = E->arms + b;
        const double *act = actions + b * a->n;
        for (int64_t j = 0; j < a->n; j++) {
            double l = a->limit[j];
            a->u[j] = normalized ? np_clip(act[j], -1.0, 1.0) * l : np_clip(act[j], -l, l);
        }
    }
    return ioc_period(E, pool);
}

/* Every arm's outputs of a period, as env.reward and env.clip_observation give them:
 * - with ``sum_rewards``, the reward -(|q - q_ref|^2 + w |dq - dq_ref|^2) of the true state
 *   (``failed`` where that is not finite), the sums taken in index order (numpy's order for
 *   fewer than 8 terms, which the caller checks); without, ``reward`` holds the rewards;
 * - the terminated (diverged) and truncated (last step) flags, and their union ``done``, of
 *   the arms not in ``resetting`` (their reward 0: they reset instead of stepping); an arm
 *   terminated by torques that are not finite gets ``failed``;
 * - the measured observation with NaN as 0 and infinities as +-1e300, clipped to +-high.
 * Returns the number of arms done. */
int64_t ioc_env_outputs(const ioc_engine *E, const double *high, double w, double failed,
                        const uint8_t *resetting, int64_t sum_rewards, double *reward,
                        double *obs_out, uint8_t *terminated, uint8_t *truncated,
                        uint8_t *done) {
    int64_t n_done = 0, m = 0;
    for (int64_t b = 0; b < E->B; b++) {
        const ioc_arm *a = E->arms + b;
        int64_t n = a->n;
        const double *st = a->state, *o = a->obs, *u = a->u;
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
        int reset = resetting[b] != 0, status = (int)*a->status;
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
        double *out = obs_out + m;
        for (int64_t j = 0; j < 4 * n; j++) {
            double v = o[j], h = high[j];
            if (v != v) v = 0.0;
            else if (v == INFINITY) v = 1e300;
            else if (v == -INFINITY) v = -1e300;
            v = v < -h ? -h : v;
            out[j] = v > h ? h : v;
        }
        m += 4 * n;
    }
    return n_done;
}
