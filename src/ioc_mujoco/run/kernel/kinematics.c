/* World poses of an arm's bodies for many joint positions at once (logs/kinematics.py): the
 * Python loop of mj_kinematics, one sample after the other, without its per-sample overhead.
 * The same function on the same qpos, so the same doubles. */
#include <stdint.h>
#include <string.h>

typedef void (*mj_fn)(const void *m, void *d);

/* qs (count, nq) full qpos rows; out: pos (count, nbody - 1, 3), quat (count, nbody - 1, 4) of
 * bodies 1.., tip (count, 3) read at *tip after each call. */
void ioc_poses(mj_fn kinematics, const void *m, void *d, double *qpos, int64_t nq,
               const double *qs, int64_t count, const double *xpos, const double *xquat,
               int64_t nbody, const double *tip, double *pos, double *quat, double *tip_out) {
    int64_t moving = nbody - 1;
    for (int64_t k = 0; k < count; k++) {
        memcpy(qpos, qs + k * nq, (size_t)nq * sizeof(double));
        kinematics(m, d);
        memcpy(pos + k * moving * 3, xpos + 3, (size_t)moving * 3 * sizeof(double));
        memcpy(quat + k * moving * 4, xquat + 4, (size_t)moving * 4 * sizeof(double));
        memcpy(tip_out + k * 3, tip, 3 * sizeof(double));
    }
}
