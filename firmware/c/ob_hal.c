/* hal/hal.py: dispatch by identifier, the receive budget, the transmit schedule and the DTC frames. */
#include "ob_hal.h"

#include "ob_dbc.h"

/* DTC failure mode identifiers (J1939 FMI) by Fault bit index (hal.hal._FMI_BY_BIT; 31: other) */
static uint16_t fmi_of(uint16_t bit)
{
    switch (bit) {
    case 0: case 1: case 2: case 3: case 4: case 5: case 26:
        return 9u;
    case 6:
        return 2u;
    case 7: case 12: case 13: case 18: case 19:
        return 19u;
    case 8: case 17:
        return 12u;
    default:
        return 31u;
    }
}

void ob_hal_init(ob_hal_t *h)
{
    uint16_t i;
    ob_valve_init(&h->valve);
    ob_ionode_init(&h->ionode);
    ob_ultrasonic_init(&h->ultrasonic);
    ob_operator_init(&h->op);
    ob_sbgdrv_init(&h->sbg);
    ob_drv_stats_init(&h->stats);
    h->foreign = 0u;
    h->foreign_last_us = 0u;
    h->rx_budget_hits = 0u;
    h->rx_max_per_poll = 0u;
    h->rx_this_poll = 0u;
    h->bus_error_state = false;
    h->next_cmd_us = h->next_status_us = h->next_dtc_us = 0u;
    h->next_state_us = 0u;
    h->cmd_sched = h->status_sched = h->dtc_sched = false;
    h->next_lift_us = 0u;
    h->lift_sched = false;
    h->lift_sent = 0u;
    ob_e2e_sender_init(&h->lift_tx, OB_DBC_LIFT_REQ_E2E_DATA_ID);
    ob_e2e_sender_init(&h->status_tx, OB_DBC_CTRL_STATUS_E2E_DATA_ID);
    ob_e2e_sender_init(&h->status2_tx, OB_DBC_CTRL_STATUS2_E2E_DATA_ID);
    h->status2_us = 0u;
    h->nonce_sent = 0u;
    h->status2_sent = false;
    h->dtc_reported = 0u;
    h->dtc_sent_bit = 0u;
    h->cal_dtc = 0u;
    for (i = 0; i < 32u; i++) {
        h->dtc_occurrences[i] = 0u;
    }
    h->tx_head = 0u;
    h->tx_n = 0u;
    h->tx_dropped = 0u;
}

/* a frame with one of our own transmit identifiers from another node: a second commander (FOREIGN_SENDER) */
static void on_foreign(ob_hal_t *h, ob_inputs_t *in, uint32_t now_us)
{
    h->foreign += 1u;
    h->foreign_last_us = now_us;
    in->link.foreign_frames += 1u;
    in->link.foreign_sender = true;
}

bool ob_hal_rx_frame(ob_hal_t *h, ob_inputs_t *in, uint32_t id, const uint16_t *octets, uint16_t dlc,
                     uint32_t now_us)
{
    if (h->rx_this_poll >= OB_HAL_RX_BUDGET) {
        return false;
    }
    h->rx_this_poll++;
    h->stats.frames += 1u;
    if ((id & OB_CAN_ERR) != 0UL) {
        h->stats.bus_errors += 1u;
        in->link.error_frames += 1u;
        if ((id & OB_CAN_ERR_BUSOFF) != 0UL) {
            h->stats.bus_off += 1u;
            in->link.bus_off = true; /* latched: no automatic recovery */
        }
        return true;
    }
    if ((id & (OB_CAN_EFF | OB_CAN_RTR)) != 0UL || dlc > 8u) {
        h->stats.unknown_ids += 1u;
        in->link.unknown_ids += 1u;
        return true;
    }
    switch (id) {
    case OB_DBC_VALVE_STATUS_ID:
        ob_valve_on_status(&h->valve, in, octets, dlc, now_us);
        break;
    case OB_DBC_CYL_POS_ID:
        ob_ionode_on_cyl(&h->ionode, in, octets, dlc, now_us);
        break;
    case OB_DBC_PRESS_ID:
        ob_ionode_on_press(&h->ionode, in, octets, dlc, now_us);
        break;
    case OB_DBC_US_LEFT_ID:
        ob_ultrasonic_on_frame(&h->ultrasonic, in, false, octets, dlc, now_us);
        break;
    case OB_DBC_US_RIGHT_ID:
        ob_ultrasonic_on_frame(&h->ultrasonic, in, true, octets, dlc, now_us);
        break;
    case OB_DBC_OPERATOR_CMD_ID:
        ob_operator_on_cmd(&h->op, in, octets, dlc, now_us);
        break;
    case OB_DBC_NODE_INFO_ID:
        ob_ionode_on_node_info(&h->ionode, in, octets, dlc, now_us);
        break;
    case OB_DBC_VALVE_CMD_ID:
    case OB_DBC_CTRL_STATUS_ID:
    case OB_DBC_CTRL_STATUS2_ID:
    case OB_DBC_DTC_ID:
    case OB_DBC_LIFT_REQ_ID:
        on_foreign(h, in, now_us);
        break;
    default:
        h->stats.unknown_ids += 1u;
        in->link.unknown_ids += 1u;
        break;
    }
    return true;
}

void ob_hal_rx_serial(ob_hal_t *h, ob_inputs_t *in, const uint16_t *octets, uint32_t n, uint32_t now_us)
{
    ob_sbgdrv_feed(&h->sbg, in, octets, n, now_us);
}

void ob_hal_note_bus_state(ob_hal_t *h, bool error_state)
{
    h->bus_error_state = error_state;
}

void ob_hal_poll_end(ob_hal_t *h, ob_inputs_t *in, uint32_t now_us)
{
    uint16_t n = h->rx_this_poll;
    h->rx_this_poll = 0u;
    if (n >= OB_HAL_RX_BUDGET) {
        h->rx_budget_hits += 1u; /* a receive overrun, as a controller's RX FIFO overflow */
        in->link.error_frames += 1u;
    }
    if ((uint32_t)n > h->rx_max_per_poll) {
        h->rx_max_per_poll = n;
    }
    if ((int32_t)(now_us - h->next_state_us) >= 0) {
        h->next_state_us = now_us + OB_HAL_STATE_CHECK_US;
        if (h->bus_error_state && !in->link.bus_off) {
            h->stats.bus_off += 1u;
            in->link.bus_off = true;
        }
    }
    if (in->link.foreign_sender && now_us - h->foreign_last_us > OB_HAL_FOREIGN_HOLD_US) {
        in->link.foreign_sender = false;
    }
    ob_rx_check_timeout(&h->valve.status, &h->valve.stats, now_us);
    ob_rx_check_timeout(&h->ionode.cyl, &h->ionode.stats, now_us);
    ob_rx_check_timeout(&h->ionode.press, &h->ionode.stats, now_us);
    ob_rx_check_timeout(&h->ionode.node_info, &h->ionode.stats, now_us);
    ob_rx_check_timeout(&h->ultrasonic.rx_left, &h->ultrasonic.stats, now_us);
    ob_rx_check_timeout(&h->ultrasonic.rx_right, &h->ultrasonic.stats, now_us);
    ob_rx_check_timeout(&h->op.cmd, &h->op.stats, now_us);
}

static ob_frame_t *push(ob_hal_t *h, uint32_t id, uint16_t dlc)
{
    ob_frame_t *f;
    uint16_t i;
    if (h->tx_n >= OB_HAL_TXQ) {
        h->tx_dropped += 1u;
        return 0;
    }
    f = &h->txq[(h->tx_head + h->tx_n) % OB_HAL_TXQ];
    h->tx_n++;
    f->id = id;
    f->dlc = dlc;
    for (i = 0; i < 8u; i++) {
        f->octets[i] = 0u;
    }
    return f;
}

/* hal.Hal._due: due now -> true with *next the next deadline (absolute cadence; resync after a stall) */
static bool due(uint32_t now_us, uint32_t *next, bool *sched, uint32_t period_us)
{
    int32_t d = (int32_t)(now_us - *next);
    if (!*sched || d >= (int32_t)period_us) {
        *sched = true;
        *next = now_us + period_us;
        return true;
    }
    if (d >= 0) {
        *next += period_us;
        return true;
    }
    return false;
}

/* hal.Hal._send_status2: the operator nonce, why the last ARM/RESET was refused, the test stroke, and the
 * E2E receivers' summary (bit order CYL_POS, PRESS, VALVE_STATUS, OPERATOR_CMD) */
static void send_status2(ob_hal_t *h, const ob_telemetry_t *tm, uint32_t now_us)
{
    const ob_rx_channel_t *rx[4] = {&h->ionode.cyl, &h->ionode.press, &h->valve.status, &h->op.cmd};
    ob_dbc_ctrl_status2_t m;
    ob_frame_t *f;
    uint32_t nv = 0u;
    uint32_t jumps = 0u;
    uint32_t tos = 0u;
    uint16_t i;
    h->status2_us = now_us;
    h->status2_sent = true;
    h->nonce_sent = tm->op_nonce;
    for (i = 0; i < 4u; i++) {
        if (rx[i]->e2e.sm_state != OB_E2E_SM_VALID) {
            nv |= 1UL << i;
        }
        jumps += rx[i]->e2e.n.jumps;
        tos += rx[i]->timeouts;
    }
    f = push(h, OB_DBC_CTRL_STATUS2_ID, OB_DBC_CTRL_STATUS2_DLC);
    if (f == 0) {
        return;
    }
    m.crc = m.counter = m.data_id_nibble = 0u;
    m.nonce = tm->op_nonce;
    m.refuse_reason = tm->refuse_reason;
    m.test_stroke = tm->test_stroke;
    m.e2e_not_valid = nv;
    m.e2e_jumps = jumps & 0xFFu;
    m.e2e_timeouts = tos & 0xFFu;
    ob_dbc_ctrl_status2_pack(&m, f->octets);
    ob_e2e_sender_protect(&h->status2_tx, f->octets, OB_DBC_CTRL_STATUS2_DLC);
}

void ob_hal_send(ob_hal_t *h, ob_inputs_t *in, const ob_command_t *cmd, const ob_telemetry_t *tm, uint32_t now_us)
{
    ob_frame_t *f;
    uint32_t changed;
    h->dtc_sent_bit = 0u;
    if (due(now_us, &h->next_cmd_us, &h->cmd_sched, 1000u * OB_DBC_VALVE_CMD_CYCLE_MS)) {
        f = push(h, OB_DBC_VALVE_CMD_ID, OB_DBC_VALVE_CMD_DLC);
        if (f != 0) {
            ob_valve_encode_command(&h->valve, cmd, f->octets, now_us);
        }
    }
    if (due(now_us, &h->next_lift_us, &h->lift_sched, 1000u * OB_DBC_LIFT_REQ_CYCLE_MS)) {
        /* hal/lift.py LiftDriver.encode: the core's request; a code outside the DBC's table goes out as NONE */
        f = push(h, OB_DBC_LIFT_REQ_ID, OB_DBC_LIFT_REQ_DLC);
        if (f != 0) {
            ob_dbc_lift_req_t m;
            m.crc = m.counter = m.data_id_nibble = 0u;
            m.request = cmd->lift <= (uint16_t)OB_DBC_LIFT_REQ_REQUEST_HOLD ? (uint32_t)cmd->lift
                                                                           : (uint32_t)OB_DBC_LIFT_REQ_REQUEST_NONE;
            ob_dbc_lift_req_pack(&m, f->octets);
            ob_e2e_sender_protect(&h->lift_tx, f->octets, OB_DBC_LIFT_REQ_DLC);
            h->lift_sent += 1u;
        }
    }
    if (due(now_us, &h->next_status_us, &h->status_sched, 1000u * OB_DBC_CTRL_STATUS_CYCLE_MS)) {
        f = push(h, OB_DBC_CTRL_STATUS_ID, OB_DBC_CTRL_STATUS_DLC);
        if (f != 0) {
            ob_dbc_ctrl_status_t m;
            m.crc = m.counter = m.data_id_nibble = 0u;
            m.mode = tm->mode;
            m.saturated = tm->saturated ? 1u : 0u;
            m.bus_off = in->link.bus_off ? 1u : 0u;
            m.op_refused = tm->op_refused ? 1u : 0u;
            m.faults = tm->faults;
            m.tick_count = tm->tick_count & 0xFFu;
            ob_dbc_ctrl_status_pack(&m, f->octets);
            ob_e2e_sender_protect(&h->status_tx, f->octets, OB_DBC_CTRL_STATUS_DLC);
        }
        send_status2(h, tm, now_us);
    } else if (tm->op_nonce != h->nonce_sent
               && (!h->status2_sent || now_us - h->status2_us >= OB_HAL_STATUS2_EVENT_US)) {
        send_status2(h, tm, now_us); /* a fresh nonce goes out at once (after an ARM/RESET) */
    }
    changed = tm->faults ^ h->dtc_reported;
    if (h->cal_dtc != 0u && (!h->dtc_sched || (int32_t)(now_us - h->next_dtc_us) >= 0)) {
        /* a refused calibration image, once, before the fault changes: its reason on the bus */
        f = push(h, OB_DBC_DTC_ID, OB_DBC_DTC_DLC);
        if (f != 0) {
            ob_dbc_dtc_t m;
            m.dtc_code = h->cal_dtc;
            m.fmi = OB_FMI_OUT_OF_CALIBRATION;
            m.active = 1u;
            m.occurrence_count = 1u;
            m.uptime = (float)((now_us + 500u) / 1000u) * 0.001f;
            ob_dbc_dtc_pack(&m, f->octets);
            h->dtc_sched = true;
            h->next_dtc_us = now_us + 1000u * OB_DBC_DTC_CYCLE_MS;
            h->cal_dtc = 0u;
        }
        changed = 0u; /* one DTC frame per interval */
    }
    if (changed != 0u && (!h->dtc_sched || (int32_t)(now_us - h->next_dtc_us) >= 0)) {
        uint32_t bit = changed & (~changed + 1u);
        uint16_t idx = 0u;
        bool active = (tm->faults & bit) != 0u;
        while ((bit >> idx) != 1u) {
            idx++;
        }
        h->dtc_sched = true;
        h->next_dtc_us = now_us + 1000u * OB_DBC_DTC_CYCLE_MS;
        if (active && h->dtc_occurrences[idx] < 255u) {
            h->dtc_occurrences[idx]++;
        }
        f = push(h, OB_DBC_DTC_ID, OB_DBC_DTC_DLC);
        if (f != 0) {
            ob_dbc_dtc_t m;
            m.dtc_code = OB_DTC_BASE + idx;
            m.fmi = fmi_of(idx);
            m.active = active ? 1u : 0u;
            m.occurrence_count = h->dtc_occurrences[idx];
            /* whole milliseconds (rounded as the Python HAL's round(now_us * 1e-6 / 0.001)), exact in a float
             * for 4.6 h (the signal's LSB is 1 ms) */
            m.uptime = (float)((now_us + 500u) / 1000u) * 0.001f;
            ob_dbc_dtc_pack(&m, f->octets);
            h->dtc_reported ^= bit;
            h->dtc_sent_bit = bit;
        }
    }
}

bool ob_hal_tx_next(ob_hal_t *h, ob_frame_t *f)
{
    if (h->tx_n == 0u) {
        return false;
    }
    *f = h->txq[h->tx_head];
    h->tx_head = (uint16_t)((h->tx_head + 1u) % OB_HAL_TXQ);
    h->tx_n--;
    return true;
}

void ob_hal_tx_failed(ob_hal_t *h, ob_inputs_t *in, uint32_t id)
{
    in->link.send_failures += 1u;
    if (id == OB_DBC_VALVE_CMD_ID) {
        h->valve.stats.send_failures += 1u;
        ob_valve_send_failed(&h->valve);
    } else {
        h->stats.send_failures += 1u;
        if (id == OB_DBC_DTC_ID) {
            h->dtc_reported ^= h->dtc_sent_bit; /* not reported: sent again at the next chance */
            h->dtc_sent_bit = 0u;
        }
    }
}
