/* openboom controller core, C99 single precision: the same 1 ms tick as firmware/core.py.
 *
 * Parts, order and names follow the Python modules one to one (estimation.py, reference.py,
 * observers.py, adapt.py, laws.py, excitelaw.py, supervisor.py, core.py); see those for the equations and the
 * paper's equation numbers. All state lives in caller-owned structs (no malloc, no static mutable data:
 * several cores can run side by side); loops have fixed counts; no recursion, no VLAs; every division
 * is guarded by construction (parameter ranges, clamps). Types: float, int16/32, uint16/32, bool only
 * (C28x: 16-bit char). Time: a uint32_t microsecond counter, every difference modular (ob_sdiff_us).
 */
#ifndef OB_CORE_H
#define OB_CORE_H

#include <stdbool.h>
#include <stdint.h>

#include "ob_adapt.h"
#include "ob_estimation.h"
#include "ob_fmath.h"
#include "ob_laws.h"
#include "ob_linkage.h"
#include "ob_modes.h"
#include "ob_nonce.h"
#include "ob_observers.h"
#include "ob_params.h"
#include "ob_records.h"
#include "ob_reference.h"
#include "ob_supervisor.h"

#define OB_VALVE_LIN_V 0.01f /* deadband compensation linear inside |u| < this */

/* ---- core.py ---------------------------------------------------------------------------------- */
typedef struct {
    ob_params_t p;
    int16_t law_name;
    ob_inputs_t inputs;   /* written by the HAL glue before every tick */
    ob_command_t command; /* read by the HAL glue after every tick */
    ob_telemetry_t telemetry;
    float u_prev, du_max, u_max, gain_min_eig, th4, th5, th6, v_null, v_db2;
    bool v_comp, m3_zeta, params_invalid;
    bool lift_on;        /* raising or holding the main lift (core.py _lift) since lift_t0_us */
    uint32_t lift_t0_us;
    int16_t param_error_index; /* first invalid parameter (struct order), -1 none */
    ob_estimator_t est;
    ob_reference_t ref;
    ob_observers_t obs;
    ob_adapt_t adapt; /* online theta4/theta5 (adapt_gain 0: off) */
    ob_supervisor_t sup;
    ob_law_t law;
    ob_law_t fallback; /* VFPI with pendulum feed-forward: DEGRADED without pressures */
    uint32_t tick_count;
    uint32_t last_now_us;
    bool obs_held; /* the observers are held while the pressures are lost */
    uint32_t op_count; /* op_request.count of the last OPERATOR_CMD acted on */
    int16_t op_prev;   /* its request code; -1: not synchronised */
    bool op_refused;   /* the last arm/reset request was refused */
    ob_nonce_t nonce;  /* the operator nonce (nonce.py) */
    uint16_t op_refuse; /* why the last ARM/RESET frame was refused (OB_REFUSE_*) */
} ob_core_t;

/* core.py */
void ob_core_init(ob_core_t *c, int16_t law); /* default parameters, hold reference */
void ob_core_seed_nonce(ob_core_t *c, uint32_t seed);
/* false: refused while ACTIVE/DEGRADED (nothing changed), or invalid set (defaults kept, ACTIVE refused),
 * or eq. 29 gain check failed */
bool ob_core_set_params(ob_core_t *c, const ob_params_t *p);
float ob_core_gain_check(ob_core_t *c, bool paper_form);
/* a reference trajectory: reference.py Reference.set's arguments (ob_reference_cfg_default: its defaults) */
typedef struct {
    int16_t kind; /* OB_REF_* */
    float amplitude_rad, freq_rad_s, phase_rad;
    uint32_t t0_us;
    float offset_rad, f0_hz, f1_hz, duration_s;
} ob_reference_cfg_t;
void ob_reference_cfg_default(ob_reference_cfg_t *r, int16_t kind);
/* 0 ok, else ob_reference_set's refusal code (nothing changed) */
int16_t ob_core_set_reference(ob_core_t *c, const ob_reference_cfg_t *r);
bool ob_core_arm(ob_core_t *c);
bool ob_core_reset(ob_core_t *c);
void ob_core_disarm(ob_core_t *c);
void ob_core_note_overrun(ob_core_t *c, uint32_t missed_cycles);
void ob_core_note_lateness(ob_core_t *c, uint32_t late_us);
void ob_core_note_exception(ob_core_t *c, uint32_t now_us);
bool ob_core_watchdog_ok(const ob_core_t *c);
void ob_core_set_machine(ob_core_t *c, uint32_t machine_id); /* bind the calibration's machine_id */
void ob_core_waive_test_stroke(ob_core_t *c);                /* in-process rigs only (core.py) */
void ob_core_operator(ob_core_t *c, uint32_t count, float request, float height_mode);
void ob_core_tick(ob_core_t *c, uint32_t now_us);

#endif
