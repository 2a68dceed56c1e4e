/* The stepping engine's data: B arms, each a MuJoCo plant, a block of inputs and rows, and a
 * controller that is either built in (its state here, its law in controllers.c) or the
 * caller's (its torques handed over in ``u`` between two periods). run/engine.py is the
 * readable reference of the same period; run/kernel/engine.py builds these structures. */
#ifndef IOC_ENGINE_H
#define IOC_ENGINE_H
#include <stdint.h>

typedef void (*mj_fn)(const void *m, void *d);

/* an arm's status; NEEDS_BLOCK: its block of inputs and rows is used up */
enum { RUNNING = 0, ENDED = 1, DIVERGED = 2, NEEDS_BLOCK = 3 };
/* the control stage: the caller's torques, or a built-in law */
enum { KIND_CALLER = -1, KIND_NEURAL = 0, KIND_PD = 1, KIND_PID = 2, KIND_CT = 3, KIND_SLOTINE_LI = 4 };
#define MAX_JOINTS 16

/* A built-in controller's parameters and state (the Python controller's, as arrays). */
typedef struct {
    int64_t kind;
    /* identifier: beta, p0, q, r per joint */
    double alpha, gamma, trace_max, gain;
    const double *beta, *p0, *qn, *rn; /* (n) each */
    const double *w_fixed;             /* (n, 2) */
    const double *eta;                 /* (n, 2) */
    const double *pbar;                /* (n, 3): b11, b12, b22 */
    double *x;                         /* (n, 2) predictions */
    double *w;                         /* (2n, 2) weights per neuron */
    double *P;                         /* (2n, 3) covariances per neuron */
    double *h_prev;                    /* (2n) */
    int64_t *has_prev;
    int64_t *resets; /* (2n) */
    /* baselines: gains (n) each */
    const double *kp, *kd, *ki, *lam;
    double period;
    double *integ;                     /* PID: integral of the position error (n) */
    const void *ct_model;              /* computed torque: the nominal model */
    void *ct_data;
    double *ct_qpos, *ct_qvel, *ct_qacc, *ct_qfrc_inverse;
    const int64_t *ct_qadr, *ct_dadr;  /* the controlled joints in the nominal model */
    double *theta;                     /* Slotine-Li: parameter estimates (7) */
    const double *adapt_gain;          /* (7) */
    double fc_width;
} ioc_ctrl;

/* An arm's signal chain (run/chain.py, the reference): its parameters at the control period
 * (NULL where a stage is ideal) and its state. */
enum { VEL_TRUE = 0, VEL_DIFFERENCE = 1, VEL_FILTERED = 2 };
typedef struct {
    const double *play;         /* (n) backlash, rad */
    const double *quantum;      /* (n) rad per count; 0: exact */
    int64_t sensor_delay, velocity;
    double velocity_alpha, period;
    const double *gain;         /* (n) torque per unit of command */
    int64_t command_delay;
    const double *rate_step;    /* (n) N m per period */
    const double *drive_beta;   /* (n) */
    const double *motor;        /* (n, 4): constant, resistance, voltage, current */
    double *meas;               /* (sensor_delay + 1, 2n) */
    double *cmd;                /* (command_delay + 1, n) */
    double *q_prev, *v_filt, *u_prev, *y, *motor_q; /* (n) each */
} ioc_chain;

/* One arm. Its rows: state (q, dq) at col 0, torques at col_u, with a chain the applied
 * torques at col_applied and the measured state at col_meas, the controller's own columns at
 * col_ctrl (a built-in law's diagnostics, or the caller's extra signals). */
typedef struct {
    int64_t n, substeps, steps;
    double max_speed;
    /* the plant: MuJoCo's model and data; where the controlled joints are */
    const void *model;
    void *data;
    double *qpos, *qvel, *ctrl, *qfrc_applied;
    const int64_t *qadr, *dadr, *act; /* (n) */
    const double *inv_gear, *limit;   /* (n) */
    /* its block: steps lo .. hi - 1, row 0 = step lo; inputs of the block's steps (the
     * references one row more); noise and dist NULL where there are none */
    int64_t lo, hi;
    double *rows;
    int64_t cols, col_u, col_ctrl, n_ctrl;
    const double *q_ref, *dq_ref, *ddq_ref, *noise_q, *noise_dq, *dist;
    /* exchange with the caller: its step and status; the measured state and reference at its
     * step (4n); the true state there (2n); the torques to hold (n) */
    int64_t *k, *status;
    double *obs, *state, *u;
    const double *extra; /* the caller's signals of the period (n_ctrl), or NULL */
    ioc_ctrl *ctl;       /* NULL: the caller's controller */
    ioc_chain *chain;    /* NULL: the ideal chain */
    int64_t col_applied, col_meas; /* the chain's columns: applied torque (n), measured (2n) */
} ioc_arm;

typedef struct {
    int64_t B;
    ioc_arm *arms;
    mj_fn mj_step, mj_inverse;
} ioc_engine;

/* engine.c: the period of every arm the caller drives, on a pool of threads (NULL: none) */
typedef struct ioc_pool ioc_pool;
int64_t ioc_period(ioc_engine *E, ioc_pool *pool);

/* controllers.c: the control stage of a built-in law at step k (the arm's measured state in
 * obs); observe: the last state of a run (the neural identifier learns from it, no torque) */
void ioc_control(const ioc_engine *E, ioc_arm *a, int64_t k, double *row);
void ioc_control_observe(ioc_arm *a, double *row);

#endif
