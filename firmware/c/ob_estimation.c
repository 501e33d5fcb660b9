/* estimation.py: joint angle, rates, boom angle, x3, hydraulic terms, ground angle (eq. 1-3, 5, 9, 12, 13). */
#include "ob_estimation.h"
#include "ob_fmath.h"

void ob_svf2_init(ob_svf2_t *s, float w)
{
    float h = OB_H_S;
    s->h = h;
    s->w2h = w * w * h;
    s->den = 1.0f + 2.0f * w * h + w * w * h * h;
    s->e = 0.0f;
    s->yd = 0.0f;
    s->u_last = 0.0f;
}

void ob_svf2_reset(ob_svf2_t *s, float y)
{
    s->u_last = y;
    s->e = 0.0f;
    s->yd = 0.0f;
}

/* Python: yd = (yd + w2h (u - y)) / den; y += h yd. Here e = u - y before and after the step. */
void ob_svf2_step(ob_svf2_t *s, float u)
{
    float e = s->e + (u - s->u_last);
    float yd = (s->yd + s->w2h * e) / s->den; /* den >= 1 */
    s->u_last = u;
    s->yd = yd;
    s->e = e - s->h * yd;
}

float ob_svf2_y(const ob_svf2_t *s)
{
    return s->u_last - s->e;
}

/* estimation.py Limits (the reasons are given there) */
void ob_limits_init(ob_limits_t *l, const ob_params_t *p)
{
    l->th = 2.0f * p->beta_max_rad + p->zeta_max_rad;
    l->rate = OB_TWO_PI_F * l->th;
    l->zd = 2.0f * p->zeta_dot_max_rad_s;
    l->p = 2.0f * p->ps_pa;
    l->x3 = (p->a1_m2 + p->a2_m2) * l->p / p->i_p_kgm2; /* i_p > 0 by the parameter range */
    l->tip = 2.0f * p->half_span_m;
    l->bias = p->plaus_rate_tol_rad_s;
    l->bd = l->zd + l->rate + l->bias; /* beta_dot: the gyro less the tracked bias (eq. 3) */
    {
        float s20 = p->stroke_at_l20_m;
        float a1 = p->a1_m2;
        float a2 = p->a2_m2;
        float l2min = p->l20_m - s20;
        float v1 = p->v01_m3 - a1 * s20;
        float v2 = p->v02_m3 - a2 * (p->stroke_max_m - s20);
        float ad = 1.0f + p->adapt_max;
        l2min = l2min > 1e-3f ? l2min : 1e-3f;
        v1 = v1 > 1e-7f ? v1 : 1e-7f;
        v2 = v2 > 1e-7f ? v2 : 1e-7f;
        l->g1 = p->l_pq_m * p->l_pr_m / l2min;
        l->rv = a1 / v1 + a2 / v2;
        l->f31 = l->rv * ob_sqrtf(p->ps_pa + l->p);
        l->c32 = a1 * a1 / v1 + a2 * a2 / v2;
        l->f33 = l->rv * 2.0f * l->p;
        l->m3 = ad * p->theta4 * l->f31 * p->u_max_v + ad * p->theta5 * p->f32_comp * l->c32 * l->g1 * l->bd +
                p->theta6 * l->f33;
    }
}

static void echo_init(ob_echo_t *w)
{
    int16_t i;
    for (i = 0; i < OB_ECHO_MAX; i++) {
        w->buf[i] = 0.0f;
    }
    w->n = 1;
    w->k = w->fill = 0;
    w->nk = 1;
    w->count = 0U;
    w->primed = false;
    w->top_primed = false;
    w->near = w->far = w->a = w->top = 0.0f;
}

static void echo_configure(ob_echo_t *w, int32_t n, int32_t nk, float lpf_rad_s)
{
    w->n = (int16_t)(n >= 1 && n <= OB_ECHO_MAX ? n : OB_ECHO_MAX);
    w->nk = (int16_t)(nk >= 1 && nk <= w->n ? nk : w->n);
    w->a = lpf_rad_s * OB_H_S;
    w->k = w->fill = 0;
    w->primed = false;
    w->top_primed = false;
}

/* estimation.py EchoWindow.track: every tick, the low-passed canopy top */
static float echo_track(ob_echo_t *w)
{
    if (!w->top_primed) {
        w->top = w->near;
        w->top_primed = true;
    } else {
        w->top += w->a * (w->near - w->top);
    }
    return w->top;
}

/* estimation.py EchoWindow.push: on a new reading (its count) into the ring, then its nearest and farthest */
static void echo_push(ob_echo_t *w, float v, uint32_t count)
{
    float hi;
    float acc;
    int16_t i;
    int16_t m;
    int16_t nk;
    bool used[OB_ECHO_MAX];
    if (w->primed && count == w->count && w->fill > 0) {
        return;
    }
    w->primed = true;
    w->count = count;
    w->buf[w->k] = v;
    w->k = (int16_t)(w->k + 1 < w->n ? w->k + 1 : 0);
    if (w->fill < w->n) {
        w->fill++;
    }
    hi = w->buf[0];
    for (i = 0; i < w->fill; i++) {
        used[i] = false;
        if (w->buf[i] > hi) {
            hi = w->buf[i];
        }
    }
    nk = w->nk < w->fill ? w->nk : w->fill; /* the mean of the nk nearest */
    acc = 0.0f;
    for (m = 0; m < nk; m++) {
        int16_t j = -1;
        for (i = 0; i < w->fill; i++) {
            if (!used[i] && (j < 0 || w->buf[i] < w->buf[j])) {
                j = i;
            }
        }
        /* j >= 0: m < nk <= fill, so an unused index remains on every pass (cppcheck assumes none) */
        /* cppcheck-suppress negativeIndex */
        used[j] = true;
        /* cppcheck-suppress negativeIndex */
        acc += w->buf[j];
    }
    w->near = acc / (float)nk;
    w->far = hi;
}

void ob_estimator_init(ob_estimator_t *e, const ob_params_t *p)
{
    ob_svf2_init(&e->svf_l2, p->svf_rad_s);
    ob_svf2_init(&e->svf_roll, 40.0f);
    ob_svf2_init(&e->svf_gyro, 40.0f);
    e->primed = false;
    e->l2 = e->x_l = e->zeta = e->zeta_dot = 0.0f;
    e->g1 = 0.5f;
    e->dg1 = 0.0f;
    e->vartheta = e->vartheta_dot = e->vartheta_ddot = e->beta = e->beta_dot = 0.0f;
    e->p1 = e->p2 = e->x3 = 0.0f;
    e->f31_pos = e->f31_neg = 1.0f;
    e->c32 = e->f33 = 0.0f;
    e->tip_l = e->tip_r = 0.0f;
    e->clear_l = e->clear_r = e->half_span = 0.0f;
    e->ground_angle = e->ground_slope = e->roll_rate_diff = 0.0f;
    e->gyro_bias = 0.0f;
    echo_init(&e->echo_l);
    echo_init(&e->echo_r);
    ob_estimator_configure(e, p);
}

void ob_estimator_configure(ob_estimator_t *e, const ob_params_t *p)
{
    ob_linkage_init(&e->lk, p->l_pq_m, p->l_pr_m, p->l20_m, p->stroke_at_l20_m);
    e->a1 = p->a1_m2;
    e->a2 = p->a2_m2;
    e->smax = p->stroke_max_m;
    e->v01 = p->v01_m3;
    e->v02 = p->v02_m3;
    e->ps = p->ps_pa;
    e->pr = p->pr_pa;
    e->inv_ip = 1.0f / p->i_p_kgm2;
    e->tip_off_l = p->tip_left_offset_m;
    e->tip_off_r = p->tip_right_offset_m;
    e->imu_off = p->imu_offset_rad;
    e->gyro_off = p->imu_rate_offset_rad_s;
    e->p_off_a = p->p_a_offset_pa;
    e->p_off_b = p->p_b_offset_pa;
    e->inv_span = 0.5f / p->half_span_m;
    e->half_span = p->half_span_m;
    e->crop = ob_choice(p->canopy_mode) == 1;
    echo_configure(&e->echo_l, ob_choice(p->canopy_n), ob_choice(p->canopy_k), p->canopy_lpf_rad_s);
    echo_configure(&e->echo_r, ob_choice(p->canopy_n), ob_choice(p->canopy_k), p->canopy_lpf_rad_s);
    e->bias_a = p->gyro_bias_tau_s > 0.0f ? OB_H_S / p->gyro_bias_tau_s : 0.0f;
    ob_limits_init(&e->lim, p);
    ob_svf2_init(&e->svf_l2, p->svf_rad_s);
    e->primed = false;
}

/* eq. 1 (corrected #1) and eq. 5 with dg1/dzeta: zeta, g1, dg1 from the stroke (ob_linkage) */
void ob_estimator_kinematics(ob_estimator_t *e, float stroke)
{
    const ob_linkage_t *lk = &e->lk;
    float x_l;
    float l2;
    float c;
    float s;
    float g1;
    float l2g;
    /* clamped to the usable stroke (a reading beyond it is the supervisor's BOOM_LIMIT) */
    stroke = ob_clampf(stroke, 0.0f, e->smax);
    x_l = stroke - lk->stroke_at_l20_m;
    l2 = ob_linkage_l2_m(lk, stroke);
    e->l2 = l2;
    e->x_l = x_l;
    e->zeta = ob_linkage_zeta_rad(lk, x_l, &c, &s);
    /* floors (never reached on the linkage's stroke, g1 ~ 0.53 m there): no division by zero here, in
     * zeta_dot or in the laws' 1/g1 */
    l2g = l2 > 1e-3f ? l2 : 1e-3f;
    g1 = ob_linkage_g1_m_rad(lk, s, l2g);
    if (g1 < OB_G1_MIN_M) {
        g1 = OB_G1_MIN_M;
    }
    e->g1 = g1;
    e->dg1 = ob_linkage_dg1_m(lk, c, g1, l2g);
}

void ob_estimator_update(ob_estimator_t *e, const ob_inputs_t *inp)
{
    float stroke = inp->stroke_m.value;
    float g1;
    float zd;
    float th;
    float thd;
    float p1;
    float p2;
    float a1;
    float a2;
    float xl;
    float v1;
    float v2;
    float r1v;
    float r2v;
    float ps;
    float pr;
    float dps1;
    float dp1r;
    float dp2r;
    float dps2;
    float s_ps1;
    float s_p1r;
    float s_p2r;
    float s_ps2;
    float f31p;
    float f31n;
    float fmin;
    float hl;
    float hr;
    float ga;
    const ob_limits_t *lim = &e->lim; /* every input saturated to its designed range before it reaches a state */
    stroke = ob_clampf(stroke, 0.0f, e->smax); /* see kinematics */
    th = ob_satf(inp->imu_roll_rad.value - e->imu_off, lim->th);
    thd = ob_satf(inp->imu_rate_rad_s.value - e->gyro_off, lim->rate);
    if (!e->primed) {
        ob_svf2_reset(&e->svf_l2, stroke - e->lk.stroke_at_l20_m); /* filters x_L = l2 - l20: same derivative */
        ob_svf2_reset(&e->svf_roll, th);
        ob_svf2_reset(&e->svf_gyro, thd);
        e->gyro_bias = 0.0f;
        e->primed = true;
    }
    ob_estimator_kinematics(e, stroke);
    ob_svf2_step(&e->svf_l2, e->x_l);
    g1 = e->g1;
    zd = ob_satf(e->svf_l2.yd / g1, lim->zd); /* eq. 2 inverted; g1 >= OB_G1_MIN_M */
    e->zeta_dot = zd;
    e->vartheta = th;
    e->vartheta_dot = thd - e->gyro_bias; /* residual bias (drift since `zero`) tracked below */
    e->beta = e->zeta + th; /* eq. 3 */
    e->beta_dot = zd + e->vartheta_dot; /* eq. 3 with the bias-corrected gyro (estimation.py) */
    ob_svf2_step(&e->svf_roll, th);
    ob_svf2_step(&e->svf_gyro, thd);
    e->roll_rate_diff = ob_svf2_y(&e->svf_gyro) - e->svf_roll.yd;
    e->vartheta_ddot = e->svf_gyro.yd; /* the gyro low-pass's derivative: pendulum acceleration (zeta'') */
    /* gyro bias drift: gyro minus differentiated roll (equal filters: real motion cancels), low-passed with
     * gyro_bias_tau_s, subtracted next tick; not fed back into roll_rate_diff (plausibility sees the raw gyro) */
    e->gyro_bias = ob_satf(e->gyro_bias + e->bias_a * (e->roll_rate_diff - e->gyro_bias), lim->bias);
    p1 = ob_satf(inp->p_a_pa.value - e->p_off_a, lim->p);
    p2 = ob_satf(inp->p_b_pa.value - e->p_off_b, lim->p);
    e->p1 = p1;
    e->p2 = p2;
    a1 = e->a1;
    a2 = e->a2;
    e->x3 = (a1 * p1 - a2 * p2) * e->inv_ip; /* eq. 12 */
    xl = e->x_l;
    v1 = e->v01 + a1 * xl;
    v2 = e->v02 - a2 * xl;
    if (v1 < 1e-7f) {
        v1 = 1e-7f;
    }
    if (v2 < 1e-7f) {
        v2 = 1e-7f;
    }
    r1v = a1 / v1;
    r2v = a2 / v2;
    ps = e->ps;
    pr = e->pr;
    dps1 = ps - p1;
    dp1r = p1 - pr;
    dp2r = p2 - pr;
    dps2 = ps - p2;
    s_ps1 = dps1 > 0.0f ? ob_sqrtf(dps1) : 0.0f;
    s_p1r = dp1r > 0.0f ? ob_sqrtf(dp1r) : 0.0f;
    s_p2r = dp2r > 0.0f ? ob_sqrtf(dp2r) : 0.0f;
    s_ps2 = dps2 > 0.0f ? ob_sqrtf(dps2) : 0.0f;
    f31p = r1v * s_ps1 + r2v * s_p2r; /* eq. 9, u >= 0 */
    f31n = r1v * s_p1r + r2v * s_ps2; /* u < 0 */
    fmin = 1e-3f * (r1v + r2v) * ob_sqrtf(ps);
    e->f31_pos = f31p > fmin ? f31p : fmin;
    e->f31_neg = f31n > fmin ? f31n : fmin;
    e->c32 = a1 * r1v + a2 * r2v;
    e->f33 = (r1v + r2v) * (p1 - p2);
    hl = ob_satf(inp->tip_left_m.value - e->tip_off_l, lim->tip);
    hr = ob_satf(inp->tip_right_m.value - e->tip_off_r, lim->tip);
    if (e->crop) { /* estimation.py: canopy top and clearance from the readings taken as if level */
        float bs = e->half_span * ob_sinf(e->beta);
        echo_push(&e->echo_l, hl + bs, inp->tip_left_m.count);
        echo_push(&e->echo_r, hr - bs, inp->tip_right_m.count);
        e->clear_l = e->echo_l.far - bs;
        e->clear_r = e->echo_r.far + bs;
        hl = echo_track(&e->echo_l) - bs;
        hr = echo_track(&e->echo_r) + bs;
    } else {
        e->clear_l = hl;
        e->clear_r = hr;
    }
    e->tip_l = hl;
    e->tip_r = hr;
    ga = ob_atanf((hr - hl) * e->inv_span);
    e->ground_angle = ga;
    e->ground_slope = e->beta - ga;
}
