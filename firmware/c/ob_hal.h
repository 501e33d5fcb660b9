/* hal/hal.py: the drivers behind one receive entry and one transmit schedule, fed and drained by the
 * application (no bus access here: frames come in through ob_hal_rx_frame, go out through ob_hal_tx_next).
 *
 * Identifiers carry SocketCAN's flag bits: OB_CAN_EFF (29-bit), OB_CAN_RTR (remote), OB_CAN_ERR (an error
 * frame; OB_CAN_ERR_BUSOFF in it: the controller went bus-off). */
#ifndef OB_HAL_H
#define OB_HAL_H

#include "ob_candrv.h"
#include "ob_ionode.h"
#include "ob_operator.h"
#include "ob_sbgdrv.h"
#include "ob_ultrasonic.h"
#include "ob_valve.h"

#define OB_CAN_EFF 0x80000000UL
#define OB_CAN_RTR 0x40000000UL
#define OB_CAN_ERR 0x20000000UL
#define OB_CAN_ERR_BUSOFF 0x00000040UL
#define OB_CAN_ID_MASK 0x1FFFFFFFUL

/* frames handled per tick at most (hal.hal.RX_BUDGET: over 8 ms of a saturated 500 kbit/s bus); a tick that
 * reaches it counts a receive overrun into link.error_frames */
#define OB_HAL_RX_BUDGET 32u
#define OB_HAL_TXQ 8u /* frames one tick can queue: VALVE_CMD, LIFT_REQ, CTRL_STATUS(2), DTC, and room */
#define OB_HAL_STATE_CHECK_US 100000UL
#define OB_DTC_BASE 0x100u
#define OB_HAL_FOREIGN_HOLD_US 1000000UL /* link.foreign_sender stays set this long after a foreign frame */
#define OB_HAL_STATUS2_EVENT_US 10000UL   /* CTRL_STATUS2 also at once on a new nonce, at most this often */
#define OB_DTC_CAL_BASE 0x200u /* + the OB_CAL_* reason of a refused calibration image */
#define OB_FMI_OUT_OF_CALIBRATION 13u

typedef struct {
    uint32_t id; /* with the OB_CAN_* flag bits */
    uint16_t dlc;
    uint16_t octets[8];
} ob_frame_t;

typedef struct {
    ob_valve_t valve;
    ob_ionode_t ionode;
    ob_ultrasonic_t ultrasonic;
    ob_operator_t op;
    ob_sbgdrv_t sbg;
    ob_drv_stats_t stats; /* bus level: frames, unknown_ids, bus_errors, bus_off, send_failures */
    uint32_t foreign;     /* frames with one of our own identifiers sent by another node */
    uint32_t foreign_last_us;
    uint32_t rx_budget_hits, rx_max_per_poll;
    uint16_t rx_this_poll;
    bool bus_error_state; /* the platform's controller reports its error state (bus-off) */
    uint32_t next_cmd_us, next_status_us, next_dtc_us, next_state_us;
    bool cmd_sched, status_sched, dtc_sched;
    uint32_t next_lift_us; /* LIFT_REQ's schedule (hal.Hal._next_lift_us) */
    bool lift_sched;
    ob_e2e_sender_t status_tx, status2_tx, lift_tx;
    uint32_t lift_sent; /* LIFT_REQ frames queued (hal.lift.LiftDriver.sent) */
    uint32_t status2_us; /* when CTRL_STATUS2 last went out */
    uint32_t nonce_sent;
    bool status2_sent;
    uint32_t dtc_reported;
    uint32_t dtc_sent_bit; /* the bit of the DTC frame queued this tick (reverted should its send fail) */
    uint16_t dtc_occurrences[32];
    uint16_t cal_dtc; /* a refused image's DTC still to send (OB_DTC_CAL_BASE + reason), 0: none */
    ob_frame_t txq[OB_HAL_TXQ];
    uint16_t tx_head, tx_n;
    uint32_t tx_dropped; /* frames the queue had no room for (never in a tick's normal load) */
} ob_hal_t;

void ob_hal_init(ob_hal_t *h);
/* one received frame; false: this tick's receive budget is used up, the frame was not taken (keep it) */
bool ob_hal_rx_frame(ob_hal_t *h, ob_inputs_t *in, uint32_t id, const uint16_t *octets, uint16_t dlc,
                     uint32_t now_us);
void ob_hal_rx_serial(ob_hal_t *h, ob_inputs_t *in, const uint16_t *octets, uint32_t n, uint32_t now_us);
void ob_hal_note_bus_state(ob_hal_t *h, bool error_state);
/* the end of the receive part of a tick (hal.Hal.poll after its loop): budget, bus state, timeouts */
void ob_hal_poll_end(ob_hal_t *h, ob_inputs_t *in, uint32_t now_us);
/* hal.Hal.send: queue VALVE_CMD (2 ms), CTRL_STATUS (100 ms) and a DTC on a fault-flag change */
void ob_hal_send(ob_hal_t *h, ob_inputs_t *in, const ob_command_t *cmd, const ob_telemetry_t *tm, uint32_t now_us);
bool ob_hal_tx_next(ob_hal_t *h, ob_frame_t *f);
/* the platform could not send the frame with this identifier: counted (link.send_failures) */
void ob_hal_tx_failed(ob_hal_t *h, ob_inputs_t *in, uint32_t id);

#endif
