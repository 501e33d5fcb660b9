/* Host-side accessors for the Python binding (firmware/ccore.py); not part of a target build.
 * The core struct stays opaque to Python: it is allocated by size and read through these. */
#define _POSIX_C_SOURCE 199309L
#include <stddef.h>
#include <time.h>

#include "ob_core.h"

uint32_t ob_b_sizeof_core(void);
uint32_t ob_b_sizeof(int16_t which);
ob_inputs_t *ob_b_inputs(ob_core_t *c);
ob_command_t *ob_b_command(ob_core_t *c);
ob_telemetry_t *ob_b_telemetry(ob_core_t *c);
ob_params_t *ob_b_params(ob_core_t *c);
ob_law_t *ob_b_law(ob_core_t *c);
uint16_t ob_b_mode(const ob_core_t *c);
uint32_t ob_b_faults(const ob_core_t *c);
uint32_t ob_b_latched(const ob_core_t *c);
int16_t ob_b_arm_reason(const ob_core_t *c);
float ob_b_gain_min_eig(const ob_core_t *c);
float ob_b_u_prev(const ob_core_t *c);
float ob_b_u_max(const ob_core_t *c);
uint32_t ob_b_last_now_us(const ob_core_t *c);
int32_t ob_b_excite(const ob_core_t *c, int16_t what);
double ob_b_sup(const ob_core_t *c, int16_t what);
int32_t ob_b_apply(ob_core_t *c, uint16_t mode, uint16_t event, uint32_t now_us);
float ob_b_est(const ob_core_t *c, int16_t what);
void ob_b_tick_n(ob_core_t *c, const ob_inputs_t *inputs, uint32_t n, uint32_t now0_us, float *u_out);
void ob_b_tick_times(ob_core_t *c, const ob_inputs_t *inputs, uint32_t n, uint32_t now0_us, uint32_t *ns_out);
uint32_t ob_b_layout(int16_t i, const char **what);

uint32_t ob_b_sizeof_core(void)
{
    return (uint32_t)sizeof(ob_core_t);
}

uint32_t ob_b_sizeof(int16_t which)
{
    switch (which) {
    case 0:
        return (uint32_t)sizeof(ob_inputs_t);
    case 1:
        return (uint32_t)sizeof(ob_command_t);
    case 2:
        return (uint32_t)sizeof(ob_telemetry_t);
    case 3:
        return (uint32_t)sizeof(ob_params_t);
    case 4:
        return (uint32_t)offsetof(ob_inputs_t, link);
    case 5:
        return (uint32_t)offsetof(ob_telemetry_t, tick_count);
    default:
        return 0;
    }
}

/* the layout of every struct in ob_core.h, for the ctypes mirror firmware/ccore.py parses from that header
 * (core_state_type): the size of each typedef and the offset of each part of ob_core_t. Entry i: its value,
 * *what its name ("sizeof T" or "offsetof ob_core_t.m"); *what NULL past the end */
#define OB_SZ(t) {"sizeof " #t, (uint32_t)sizeof(t)}
#define OB_OFF(m) {"offsetof ob_core_t." #m, (uint32_t)offsetof(ob_core_t, m)}
typedef struct {
    const char *what;
    uint32_t value;
} ob_b_layout_t;
static const ob_b_layout_t OB_B_LAYOUT[] = {
    OB_SZ(ob_linkage_t), OB_SZ(ob_svf2_t), OB_SZ(ob_echo_t), OB_SZ(ob_limits_t), OB_SZ(ob_estimator_t),
    OB_SZ(ob_prefilter3_t), OB_SZ(ob_reference_t), OB_SZ(ob_observers_t), OB_SZ(ob_adapt_t), OB_SZ(ob_excite_t),
    OB_SZ(ob_law_t), OB_SZ(ob_stuck_t), OB_SZ(ob_ratemon_t), OB_SZ(ob_fresh_t), OB_SZ(ob_supervisor_t),
    OB_SZ(ob_nonce_t), OB_SZ(ob_core_t),
    OB_OFF(p), OB_OFF(inputs), OB_OFF(command), OB_OFF(telemetry), OB_OFF(u_prev), OB_OFF(est), OB_OFF(ref),
    OB_OFF(obs), OB_OFF(adapt), OB_OFF(sup), OB_OFF(law), OB_OFF(fallback), OB_OFF(tick_count), OB_OFF(nonce),
    OB_OFF(op_refuse),
};

uint32_t ob_b_layout(int16_t i, const char **what)
{
    if (i < 0 || (size_t)i >= sizeof(OB_B_LAYOUT) / sizeof(OB_B_LAYOUT[0])) {
        *what = NULL;
        return 0;
    }
    *what = OB_B_LAYOUT[i].what;
    return OB_B_LAYOUT[i].value;
}

ob_inputs_t *ob_b_inputs(ob_core_t *c)
{
    return &c->inputs;
}

ob_command_t *ob_b_command(ob_core_t *c)
{
    return &c->command;
}

ob_telemetry_t *ob_b_telemetry(ob_core_t *c)
{
    return &c->telemetry;
}

ob_params_t *ob_b_params(ob_core_t *c)
{
    return &c->p;
}

ob_law_t *ob_b_law(ob_core_t *c)
{
    return &c->law;
}

uint16_t ob_b_mode(const ob_core_t *c)
{
    return c->sup.mode;
}

uint32_t ob_b_faults(const ob_core_t *c)
{
    return c->sup.faults;
}

uint32_t ob_b_latched(const ob_core_t *c)
{
    return c->sup.latched;
}

int16_t ob_b_arm_reason(const ob_core_t *c)
{
    return c->sup.arm_reason;
}

float ob_b_gain_min_eig(const ob_core_t *c)
{
    return c->gain_min_eig;
}

float ob_b_u_prev(const ob_core_t *c)
{
    return c->u_prev;
}

float ob_b_u_max(const ob_core_t *c)
{
    return c->u_max;
}

uint32_t ob_b_last_now_us(const ob_core_t *c)
{
    return c->last_now_us;
}

/* one row of the mode table from a given mode (tests/test_safety_table.py): the next mode, +256 when refused */
int32_t ob_b_apply(ob_core_t *c, uint16_t mode, uint16_t event, uint32_t now_us)
{
    bool ok;
    c->sup.mode = mode;
    ok = ob_supervisor_apply(&c->sup, event, now_us);
    return (int32_t)c->sup.mode + (ok ? 0 : 256);
}

/* supervisor fields the tools read (core.sup.*); counters and us are exact in a double */
double ob_b_sup(const ob_core_t *c, int16_t what)
{
    const ob_supervisor_t *s = &c->sup;
    switch (what) {
    case 0:
        return s->crit ? 1.0 : 0.0;
    case 1:
        return s->press_bad ? 1.0 : 0.0;
    case 2:
        return s->press_lost ? 1.0 : 0.0;
    case 3:
        return (double)s->peak_spool_err;
    case 4:
        return (double)s->peak_dir_us;
    case 5:
        return (double)s->peak_track_err;
    case 6:
        return (double)s->exceptions;
    case 7:
        return s->degr ? 1.0 : 0.0;
    case 8:
        return (double)s->trip_us;
    case 9:
        return (double)s->peak_stuck_swing;
    case 10:
        return (double)s->refuse;
    case 11:
        return (double)s->ts_result;
    case 12:
        return s->test_ok ? 1.0 : 0.0;
    case 13:
        return (double)s->resets;
    case 14:
        return (double)s->ts_u;
    case 15:
        return (double)s->ts_phase;
    case 16:
        return s->crit_act ? 1.0 : 0.0;
    case 17:
        return (double)s->peak_xt_lie;
    case 18:
        return (double)s->peak_xi;
    case 19:
        return (double)s->xt_side;
    default:
        return 0.0;
    }
}

/* estimator outputs the tools read (core.est.*) */
float ob_b_est(const ob_core_t *c, int16_t what)
{
    const ob_estimator_t *e = &c->est;
    switch (what) {
    case 0:
        return e->zeta_dot;
    case 1:
        return e->zeta;
    case 2:
        return e->beta;
    case 3:
        return e->beta_dot;
    case 4:
        return e->x3;
    case 5:
        return e->tip_l;
    case 6:
        return e->tip_r;
    case 7:
        return e->ground_slope;
    default:
        return 0.0f;
    }
}

int32_t ob_b_excite(const ob_core_t *c, int16_t what)
{
    const ob_excite_t *x = &c->law.ex;
    switch (what) {
    case 0:
        return x->k;
    case 1:
        return x->settle;
    case 2:
        return x->run;
    case 3:
        return x->done ? 1 : 0;
    default:
        return 0;
    }
}

/* n ticks over a prepared input array, 1 ms apart (the raw C tick-time bench) */
void ob_b_tick_n(ob_core_t *c, const ob_inputs_t *inputs, uint32_t n, uint32_t now0_us, float *u_out)
{
    uint32_t i;
    for (i = 0; i < n; i++) {
        c->inputs = inputs[i];
        ob_core_tick(c, now0_us + 1000u * i);
        u_out[i] = c->command.u_v;
    }
}

/* ---- accuracy of ob_fmath against the host's double libm (tests/test_ccore.py) ------------------- */
#include <math.h>

double ob_b_fmath_maxerr(int16_t which, float lo, float hi, uint32_t n, int16_t ulps);

static double ref_of(int16_t which, float x)
{
    switch (which) {
    case 0: return sqrt((double)x);
    case 1: return cbrt((double)x);
    case 2: return atan((double)x);
    case 3: return acos((double)x);
    case 4: return sin((double)x);
    case 5: return cos((double)x);
    case 6: return exp((double)x);
    case 7: return expm1((double)x);
    default: return log((double)x);
    }
}

static float fun_of(int16_t which, float x)
{
    switch (which) {
    case 0: return ob_sqrtf(x);
    case 1: return ob_cbrtf(x);
    case 2: return ob_atanf(x);
    case 3: return ob_acosf(x);
    case 4: return ob_sinf(x);
    case 5: return ob_cosf(x);
    case 6: return ob_expf(x);
    case 7: return ob_expm1f(x);
    default: return ob_logf(x);
    }
}

/* n = 0: every float in [lo, hi); else n points evenly spaced. Error in ulp of the correctly rounded
 * result (ulps != 0) or absolute. */
double ob_b_fmath_maxerr(int16_t which, float lo, float hi, uint32_t n, int16_t ulps)
{
    double worst = 0.0;
    uint32_t i;
    float x = lo;
    for (i = 0; n == 0 ? x < hi : i < n; i++) {
        double r;
        double err;
        if (n != 0) {
            x = lo + (hi - lo) * ((float)i / (float)n);
        }
        r = ref_of(which, x);
        err = fabs((double)fun_of(which, x) - r);
        if (ulps != 0) {
            float rf = (float)r;
            double u = (double)nextafterf(fabsf(rf), INFINITY) - (double)fabsf(rf);
            err = err / u;
        }
        if (err > worst) {
            worst = err;
        }
        if (n == 0) {
            x = nextafterf(x, INFINITY);
        }
    }
    return worst;
}

/* the raw C tick time: n ticks, each timed with CLOCK_MONOTONIC (ns), inputs copied outside the timing */
void ob_b_tick_times(ob_core_t *c, const ob_inputs_t *inputs, uint32_t n, uint32_t now0_us, uint32_t *ns_out)
{
    uint32_t i;
    for (i = 0; i < n; i++) {
        struct timespec t0;
        struct timespec t1;
        c->inputs = inputs[i];
        clock_gettime(CLOCK_MONOTONIC, &t0);
        ob_core_tick(c, now0_us + 1000u * i);
        clock_gettime(CLOCK_MONOTONIC, &t1);
        ns_out[i] = (uint32_t)((t1.tv_sec - t0.tv_sec) * 1000000000L + (t1.tv_nsec - t0.tv_nsec));
    }
}
