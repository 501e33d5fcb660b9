/* boomctl-c: the whole C controller on Linux (SocketCAN, a termios serial port), `boomctl run`'s command line
 * and behaviour (hal/boomctl.py):
 *
 *   boomctl-c run --can interface=socketcan,channel=vcan0 --serial /dev/ttyUSB0 --calibration cal.toml|cal.bin
 *                 [--law nrcdc|flc|rfc|vfpi] [--scenario lab|field] [--duration S] [--arm] [--baud N]
 *                 [--stats-json PATH] [--spin-us N] [--rt-priority N] [--watchdog DEV] [--quiet]
 *
 * --calibration: an image (firmware/calimage.py, "OBCI") is loaded as it is; a calibration TOML is converted
 * first by `$OPENBOOM_PYTHON -m firmware.calimage` (default python3: the bench's tool; on a target without
 * Python, export the image on the bench). The loop: absolute 1 ms deadlines on CLOCK_MONOTONIC, sleep then
 * spin, ob_loop_tick (the application counts lateness as overruns and decides the watchdog). --arm makes
 * this process the cab terminal too (its own socket: OPERATOR_CMD every 100 ms, one arm press once STANDBY
 * with no fault from 0.3 s on, a refusal reported and not retried). SIGINT/SIGTERM: disarm, five neutral
 * disabled commands 2 ms apart, the JSON summary on stdout (and --stats-json), exit 0. */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <math.h>
#include <sched.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "ob_dbc.h"
#include "ob_e2e.h"
#include "ob_platform_linux.h"

extern char **environ;

static volatile sig_atomic_t g_stop = 0;

static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static const char *LAWS[] = {"nrcdc", "flc", "rfc", "vfpi"};
/* indexed by OB_MODE_* (ob_records.h); TEST: the supervised test stroke */
static const char *MODES[OB_N_MODES] = {"INIT", "STANDBY", "ACTIVE", "DEGRADED", "SAFE", "TEST"};
static const char *FAULTS[32] = {"STROKE_STALE", "PRESSURE_STALE", "IMU_STALE", "TIP_LEFT_STALE",
    "TIP_RIGHT_STALE", "VALVE_STATUS_STALE", "RANGE", "E2E", "DEVICE", "PLAUSIBILITY_RATE", "PLAUSIBILITY_TIPS",
    "STUCK", "BUS_OFF", "SEND_FAIL", "OVERRUN", "GAIN_CHECK", "PARAMS_INVALID", "VALVE_FAULT", "BUS_ERRORS",
    "SERIAL_ERRORS", "NON_FINITE", "BOOM_LIMIT", "TICK_EXCEPTION", "MOTION", "SPOOL", "TRACKING", "OPERATOR",
    "FOREIGN_SENDER", "VALVE_ECHO", "TEST_STROKE", "INSTABILITY", "CROSSCHECK"};
static const char *CAL_REASONS[] = {"OK", "EMPTY", "LENGTH", "MAGIC", "VERSION", "TABLE", "CRC", "IDENTITY",
                                    "PARAMS", "MACHINE", "NV_ERROR"};

#define ARM_FROM_US 300000u
#define SETTLE_US 2000000u
#define SAFE_TICKS 10
#define MAX_TRANSITIONS 32

typedef struct {
    int fd;
    uint32_t nonce; /* the operator nonce the terminal read (CTRL_STATUS2 Nonce: here the controller's own) */
    ob_e2e_sender_t tx;
    uint32_t next_us, release_at, sent, presses, failures;
    bool release_pending;
    uint32_t last_request;
} cab_t;

static void cab_send(cab_t *c, uint32_t request)
{
    ob_dbc_operator_cmd_t m;
    ob_frame_t f;
    memset(&m, 0, sizeof m);
    m.request = request;
    m.height_mode = 0u;
    m.nonce = c->nonce;
    f.id = OB_DBC_OPERATOR_CMD_ID;
    f.dlc = OB_DBC_OPERATOR_CMD_DLC;
    ob_dbc_operator_cmd_pack(&m, f.octets);
    ob_e2e_sender_protect(&c->tx, f.octets, f.dlc);
    if (ob_linux_can_write(c->fd, &f) == 0) {
        c->sent++;
        c->last_request = request;
    } else {
        c->failures++;
    }
}

/* hal.operator.CabTerminal.step: the key's release, then the cyclic NONE frame when due */
static void cab_step(cab_t *c, uint32_t now_us)
{
    if (c->release_pending) {
        if ((int32_t)(now_us - c->release_at) < 0) {
            return;
        }
        c->release_pending = false;
        cab_send(c, OB_OP_NONE);
    }
    if ((int32_t)(now_us - c->next_us) >= 0) {
        c->next_us = now_us + 1000u * OB_DBC_OPERATOR_CMD_CYCLE_MS;
        cab_send(c, OB_OP_NONE);
    }
}

static void cab_press(cab_t *c, uint32_t request, uint32_t now_us)
{
    c->presses++;
    if (c->last_request != OB_OP_NONE) {
        cab_send(c, OB_OP_NONE);
    }
    cab_send(c, request);
    c->release_at = now_us + 20000u;
    c->release_pending = true;
}

typedef struct {
    const char *can, *serial, *calibration, *scenario, *stats_json, *watchdog;
    int law;
    long baud;
    double duration_s;
    bool arm, quiet;
    long spin_us;
    int rt_priority;
} args_t;

static int usage(const char *why)
{
    fprintf(stderr, "boomctl-c: %s\nusage: boomctl-c run --can interface=socketcan,channel=NAME --serial PORT "
                    "--calibration FILE [--law nrcdc|flc|rfc|vfpi] [--scenario lab|field] [--duration S] [--arm] "
                    "[--baud N] [--stats-json PATH] [--spin-us N] [--rt-priority N] [--watchdog DEV] [--quiet]\n",
            why);
    return 2;
}

static int parse(int argc, char **argv, args_t *a)
{
    int i;
    memset(a, 0, sizeof *a);
    a->law = 0;
    a->baud = 115200;
    a->scenario = "lab";
    a->spin_us = 200;
    a->duration_s = -1.0;
    if (argc < 2 || strcmp(argv[1], "run") != 0) {
        return usage("the command is `run`");
    }
    for (i = 2; i < argc; i++) {
        const char *o = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (strcmp(o, "--arm") == 0) {
            a->arm = true;
            continue;
        }
        if (strcmp(o, "--quiet") == 0) {
            a->quiet = true;
            continue;
        }
        if (v == NULL) {
            return usage("an option lacks its value");
        }
        i++;
        if (strcmp(o, "--can") == 0) {
            a->can = v;
        } else if (strcmp(o, "--serial") == 0) {
            a->serial = v;
        } else if (strcmp(o, "--calibration") == 0) {
            a->calibration = v;
        } else if (strcmp(o, "--scenario") == 0) {
            if (strcmp(v, "lab") != 0 && strcmp(v, "field") != 0) {
                return usage("--scenario is lab or field");
            }
            a->scenario = v;
        } else if (strcmp(o, "--stats-json") == 0) {
            a->stats_json = v;
        } else if (strcmp(o, "--watchdog") == 0) {
            a->watchdog = v;
        } else if (strcmp(o, "--baud") == 0) {
            a->baud = strtol(v, NULL, 10);
        } else if (strcmp(o, "--spin-us") == 0) {
            a->spin_us = strtol(v, NULL, 10);
        } else if (strcmp(o, "--rt-priority") == 0) {
            a->rt_priority = (int)strtol(v, NULL, 10);
        } else if (strcmp(o, "--duration") == 0) {
            a->duration_s = strtod(v, NULL);
            if (!(a->duration_s > 0.0)) {
                fprintf(stderr, "boomctl-c: --duration %s must be positive\n", v);
                return 2;
            }
        } else if (strcmp(o, "--law") == 0) {
            int k;
            a->law = -1;
            for (k = 0; k < 4; k++) {
                if (strcmp(v, LAWS[k]) == 0) {
                    a->law = k;
                }
            }
            if (a->law < 0) {
                return usage("--law is nrcdc, flc, rfc or vfpi");
            }
        } else if (strcmp(o, "--core") == 0) {
            if (strcmp(v, "c") != 0) {
                return usage("boomctl-c is the C controller: --core c only (boomctl runs the Python one)");
            }
        } else {
            fprintf(stderr, "boomctl-c: unknown option %s\n", o);
            return 2;
        }
    }
    if (a->can == NULL || a->serial == NULL) {
        return usage("--can and --serial are required");
    }
    return 0;
}

/* "interface=socketcan,channel=vcan0" -> "vcan0" (the only transport of this platform) */
static int can_channel(const char *cfg, char *out, size_t n)
{
    const char *ch = strstr(cfg, "channel=");
    size_t k = 0;
    if (strstr(cfg, "interface=socketcan") == NULL || ch == NULL) {
        fprintf(stderr, "boomctl-c: --can %s: this platform has SocketCAN only (interface=socketcan,channel=NAME)\n",
                cfg);
        return -1;
    }
    ch += 8;
    while (ch[k] != '\0' && ch[k] != ',' && k + 1 < n) {
        out[k] = ch[k];
        k++;
    }
    out[k] = '\0';
    return k > 0 ? 0 : -1;
}

/* the calibration image, read or converted from a TOML; returns its length, -1 on error (message printed) */
static long load_image(const char *path, unsigned char *buf, size_t cap)
{
    char tmp[] = "/tmp/boomctl-c-XXXXXX";
    const char *use = path;
    FILE *f;
    long n;
    unsigned char head[4] = {0, 0, 0, 0};
    f = fopen(path, "rb");
    if (f == NULL) {
        fprintf(stderr, "boomctl-c: %s: cannot read (%s)\n", path, strerror(errno));
        return -1;
    }
    n = (long)fread(head, 1, 4, f);
    fclose(f);
    if (!(n == 4 && memcmp(head, "OBCI", 4) == 0)) {
        const char *py = getenv("OPENBOOM_PYTHON");
        char *av[7];
        pid_t pid;
        int st = 0;
        int rc;
        int fd = mkstemp(tmp);
        if (fd < 0) {
            fprintf(stderr, "boomctl-c: no temporary file: %s\n", strerror(errno));
            return -1;
        }
        close(fd);
        av[0] = (char *)(py != NULL ? py : "python3");
        av[1] = (char *)"-m";
        av[2] = (char *)"firmware.calimage";
        av[3] = (char *)path;
        av[4] = (char *)"--out";
        av[5] = tmp;
        av[6] = NULL;
        posix_spawn_file_actions_t fa;
        posix_spawn_file_actions_init(&fa);
        posix_spawn_file_actions_adddup2(&fa, 2, 1); /* the converter's report to stderr: stdout is the summary */
        rc = posix_spawnp(&pid, av[0], &fa, NULL, av, environ);
        posix_spawn_file_actions_destroy(&fa);
        if (rc != 0 || waitpid(pid, &st, 0) < 0 || !WIFEXITED(st) || WEXITSTATUS(st) != 0) {
            fprintf(stderr, "boomctl-c: %s: not an image and `%s -m firmware.calimage` did not convert it "
                            "(see above; export the image on the bench: boom-bench calibration export)\n",
                    path, av[0]);
            unlink(tmp);
            return -1;
        }
        use = tmp;
    }
    f = fopen(use, "rb");
    if (f == NULL) {
        fprintf(stderr, "boomctl-c: %s: cannot read (%s)\n", use, strerror(errno));
        return -1;
    }
    n = (long)fread(buf, 1, cap, f);
    fclose(f);
    if (use != path) {
        unlink(tmp);
    }
    return n;
}

static void json_stats(FILE *o, const char *name, const ob_drv_stats_t *s, bool comma)
{
    fprintf(o, "\"%s\": {\"frames\": %u, \"ok\": %u, \"wrong_dlc\": %u, \"e2e_errors\": %u, \"repeated\": %u, "
               "\"invalid\": %u, \"lost\": %u, \"range_errors\": %u, \"device_errors\": %u, \"implausible\": %u, "
               "\"timeouts\": %u, \"unknown_ids\": %u, \"send_failures\": %u, \"bus_errors\": %u, \"bus_off\": %u}%s",
            name, s->frames, s->ok, s->wrong_dlc, s->e2e_errors, s->repeated, s->invalid, s->lost, s->range_errors,
            s->device_errors, s->implausible, s->timeouts, s->unknown_ids, s->send_failures, s->bus_errors,
            s->bus_off, comma ? ", " : "");
}

typedef struct {
    uint32_t mode_ms[OB_N_MODES];
    bool armed, want_arm, went_active;
    uint32_t arm_requests, arm_refusals, pressed_us;
    bool pressed;
    uint32_t active_since_us;
    uint32_t n_err;
    float sum_e2, max_e;
    int last_mode;
    int n_tr;
    uint32_t tr_t_us[MAX_TRANSITIONS];
    int tr_mode[MAX_TRANSITIONS];
    uint32_t tr_faults[MAX_TRANSITIONS];
    char reason[160];
} monitor_t;

static void faults_json(FILE *o, uint32_t bits)
{
    int k;
    bool first = true;
    fputc('[', o);
    for (k = 0; k < 32; k++) {
        if ((bits >> k) & 1u) {
            fprintf(o, "%s\"%s\"", first ? "" : ", ", FAULTS[k]);
            first = false;
        }
    }
    fputc(']', o);
}

static void summary(FILE *o, const args_t *a, const ob_app_t *app, const monitor_t *m, const ob_platform_t *p,
                    const char *sched, bool stopped, int16_t cal)
{
    const ob_hal_t *h = &app->hal;
    const ob_sbgdrv_t *s = &h->sbg;
    int k;
    bool first = true;
    const char *kind = strcmp(a->scenario, "lab") == 0 ? "sine" : "terrain";
    fprintf(o, "{\"law\": \"%s\", \"reference\": \"%s\", \"controller\": \"boomctl-c\", \"stopped_by_signal\": %s, "
               "\"mode_at_end\": \"%s\", \"faults_at_end\": %u, \"calibration\": \"%s\", ",
            LAWS[a->law], kind, stopped ? "true" : "false", MODES[app->core.sup.mode], app->core.telemetry.faults,
            CAL_REASONS[cal]);
    fprintf(o, "\"loop\": {\"ticks\": %u, \"overruns\": %u, \"missed_periods\": %u, \"max_late_us\": %u, "
               "\"watchdog_kicks\": %u}, ",
            app->stats.ticks, app->stats.overruns, app->stats.missed_periods, app->stats.max_late_us, p->kicks);
    fputs("\"modes_ms\": {", o);
    for (k = 0; k < (int)OB_N_MODES; k++) {
        if (m->mode_ms[k] != 0u) {
            fprintf(o, "%s\"%s\": %u", first ? "" : ", ", MODES[k], m->mode_ms[k]);
            first = false;
        }
    }
    fprintf(o, "}, \"armed\": %s, \"arm_requests\": %u, \"arm_refusals\": %u, \"went_active\": %s, ",
            m->armed ? "true" : "false", m->arm_requests, m->arm_refusals, m->went_active ? "true" : "false");
    if (m->arm_refusals != 0u && !m->armed) {
        fprintf(o, "\"arm_reason\": \"%s\", ", m->reason);
    }
    fputs("\"transitions\": [", o);
    for (k = 0; k < m->n_tr; k++) {
        fprintf(o, "%s{\"t_s\": %.6f, \"mode\": \"%s\", \"faults\": ", k ? ", " : "", (double)m->tr_t_us[k] / 1e6,
                MODES[m->tr_mode[k]]);
        faults_json(o, m->tr_faults[k]);
        fputc('}', o);
    }
    fputs("], \"tracking\": ", o);
    if (m->n_err > 0u) {
        fprintf(o, "{\"samples\": %u, \"rms_deg\": %.6f, \"max_deg\": %.6f}, ", m->n_err,
                (double)sqrtf(m->sum_e2 / (float)m->n_err) * 57.29577951308232, (double)m->max_e * 57.29577951308232);
    } else {
        fprintf(o, "{\"samples\": 0, \"rms_deg\": null, \"max_deg\": null}, ");
    }
    fprintf(o, "\"sched\": \"%s\", \"hal\": {", sched);
    json_stats(o, "bus", &h->stats, true);
    json_stats(o, "valve", &h->valve.stats, true);
    json_stats(o, "ionode", &h->ionode.stats, true);
    json_stats(o, "ultrasonic", &h->ultrasonic.stats, true);
    json_stats(o, "operator", &h->op.stats, true);
    fprintf(o, "\"foreign\": %u, \"rx\": {\"budget\": %u, \"budget_hits\": %u, \"max_per_poll\": %u}, ", h->foreign,
            (unsigned)OB_HAL_RX_BUDGET, h->rx_budget_hits, h->rx_max_per_poll);
    fprintf(o, "\"sbg\": {\"frames\": %u, \"euler\": %u, \"imu\": %u, \"status\": %u, \"too_short\": %u, "
               "\"old_ts\": %u, \"invalid_solution\": %u, \"imu_invalid\": %u, \"range_errors\": %u, "
               "\"read_errors\": %u, \"crc_errors\": %u, \"etx_errors\": %u, \"bad_headers\": %u, "
               "\"bytes_dropped\": %u}}}\n",
            s->stats.frames, s->stats.euler, s->stats.imu, s->stats.status, s->stats.too_short, s->stats.old_ts,
            s->stats.invalid_solution, s->stats.imu_invalid, s->stats.range_errors, p->serial_errors,
            s->parser.crc_errors, s->parser.etx_errors, s->parser.bad_headers, s->parser.bytes_dropped);
}

/* boomctl's Monitor: mode counts, transitions, tracking after 2 s ACTIVE, the --arm cab terminal */
static void monitor(monitor_t *m, ob_app_t *app, cab_t *cab, uint32_t now_us)
{
    const ob_core_t *c = &app->core;
    int mode = (int)c->sup.mode;
    bool active = mode == (int)OB_MODE_ACTIVE || mode == (int)OB_MODE_DEGRADED;
    m->mode_ms[mode]++;
    if (mode != m->last_mode) {
        m->last_mode = mode;
        if (m->n_tr < MAX_TRANSITIONS) {
            m->tr_t_us[m->n_tr] = now_us;
            m->tr_mode[m->n_tr] = mode;
            m->tr_faults[m->n_tr] = c->telemetry.faults;
            m->n_tr++;
        }
    }
    if (active) {
        if (!m->went_active) {
            m->went_active = true;
            m->active_since_us = now_us;
        } else if (now_us - m->active_since_us >= SETTLE_US) {
            float e = c->telemetry.beta_rad - c->telemetry.x1d_rad;
            m->n_err++;
            m->sum_e2 += e * e;
            if (fabsf(e) > m->max_e) {
                m->max_e = fabsf(e);
            }
        }
    }
    if (cab != NULL) {
        cab->nonce = c->telemetry.op_nonce; /* what CTRL_STATUS2 publishes: this process's terminal reads it */
        if (m->want_arm && !m->armed) {
            if (active) {
                m->armed = true;
            } else if (!m->pressed) {
                /* as boomctl's Monitor: a bound calibration waits for the I/O node to name the machine
                 * (NODE_INFO, every 1 s); pressed before that, the ARM is refused (MACHINE_MISMATCH) */
                if (now_us >= ARM_FROM_US && mode == (int)OB_MODE_STANDBY && c->telemetry.faults == 0u &&
                    (!c->sup.machine_bound || c->sup.machine_seen != 0u)) {
                    m->arm_requests++;
                    m->pressed = true;
                    m->pressed_us = now_us;
                    cab_press(cab, OB_OP_ARM, now_us);
                }
            } else if (mode != (int)OB_MODE_TEST && now_us - m->pressed_us >= 50000u) {
                /* the first ARM runs the supervised test stroke (TEST) before ACTIVE: only a press that
                 * left the controller neither ACTIVE nor in TEST after 50 ms is a refusal */
                m->want_arm = false; /* refused (or lost): reported, not retried */
                m->arm_refusals++;
                snprintf(m->reason, sizeof m->reason, "not armed: mode %s, faults 0x%x", MODES[mode],
                         c->telemetry.faults);
            }
        }
        cab_step(cab, now_us);
    }
}

int main(int argc, char **argv)
{
    static ob_app_t app; /* the application's state: one caller-owned struct (static storage here, not stack) */
    static uint16_t nv_mem[2 * OB_CAL_SLOT_LEN];
    static unsigned char image[4096];
    ob_platform_t plat;
    ob_loop_t loop;
    monitor_t mon;
    cab_t cab;
    ob_reference_cfg_t ref;
    args_t a;
    char channel[64];
    char err[256];
    char sched[32] = "default";
    long n_img;
    int16_t cal;
    long long t_next_ns;
    long long end_ns = 0;
    uint32_t now_us;
    int rc = parse(argc, argv, &a);
    int k;
    if (rc != 0) {
        return rc;
    }
    if (a.calibration == NULL) {
        fprintf(stderr, "boomctl-c: refusing to start without --calibration FILE: the built-in defaults are the lab "
                        "bench's data-sheet values with the ground-clearance monitor off, not a machine's "
                        "calibration\n");
        return 2;
    }
    if (can_channel(a.can, channel, sizeof channel) != 0) {
        return 2;
    }
    n_img = load_image(a.calibration, image, sizeof image);
    if (n_img < 0) {
        return 2;
    }
    memset(&plat, 0, sizeof plat);
    plat.watchdog_fd = -1;
    plat.serial_fd = -1;
    if (ob_linux_open_can(&plat.can_fd, channel, true, err, sizeof err) != 0) {
        fprintf(stderr, "boomctl-c: %s\n", err);
        return 2;
    }
    if (ob_linux_open_serial(&plat.serial_fd, a.serial, a.baud, err, sizeof err) != 0) {
        fprintf(stderr, "boomctl-c: %s\n", err);
        return 2;
    }
    ob_app_init(&app, (int16_t)a.law);
    {
        /* the operator nonce's seed, fresh per boot (boomctl: os.urandom), so a recording from an earlier
         * power cycle carries nonces this one never publishes */
        uint32_t seed = (uint32_t)ob_linux_mono_ns();
        FILE *r = fopen("/dev/urandom", "rb");
        if (r != NULL) {
            if (fread(&seed, sizeof seed, 1, r) != 1) {
                seed ^= (uint32_t)getpid();
            }
            fclose(r);
        }
        ob_core_seed_nonce(&app.core, seed);
    }
    ob_linux_nv_init(&plat, nv_mem, image, (unsigned long)n_img);
    cal = ob_app_load_calibration(&app, &plat.nv);
    if (cal != OB_CAL_OK) {
        fprintf(stderr, "boomctl-c: calibration refused: %s (image reason %s%s%s); the defaults stay and ACTIVE is "
                        "refused\n",
                a.calibration, CAL_REASONS[cal], app.cal.param_index >= 0 ? ", parameter " : "",
                app.cal.param_index >= 0 ? OB_PARAM_SPECS[app.cal.param_index].name : "");
    } else if (!app.cal_loaded) {
        fprintf(stderr, "boomctl-c: calibration refused by the core (eq. 29 gain check)\n");
    }
    /* boomctl: the echo check accepts status frames up to half the valve-status timeout of commands old */
    ob_valve_set_echo_tolerance(&app.hal.valve, (uint32_t)(app.core.p.timeout_valve_us * 0.5f));
    /* boomctl's REFERENCES: lab the 0.05 sin(t) rad bench trajectory, field terrain following */
    ob_reference_cfg_default(&ref, strcmp(a.scenario, "lab") == 0 ? OB_REF_SINE : OB_REF_TERRAIN);
    (void)ob_core_set_reference(&app.core, &ref);
    memset(&cab, 0, sizeof cab);
    cab.fd = -1;
    if (a.arm) {
        if (ob_linux_open_can(&cab.fd, channel, false, err, sizeof err) != 0) {
            fprintf(stderr, "boomctl-c: cab terminal: %s\n", err);
            return 2;
        }
        ob_e2e_sender_init(&cab.tx, OB_DBC_OPERATOR_CMD_E2E_DATA_ID);
    }
    memset(&mon, 0, sizeof mon);
    mon.last_mode = -1;
    mon.want_arm = a.arm;
    if (a.rt_priority > 0) {
        struct sched_param sp;
        sp.sched_priority = a.rt_priority;
        if (sched_setscheduler(0, SCHED_FIFO, &sp) != 0) {
            fprintf(stderr, "boomctl-c: --rt-priority %d: %s\n", a.rt_priority, strerror(errno));
            return 2;
        }
        snprintf(sched, sizeof sched, "fifo:%d", a.rt_priority);
    }
    if (a.watchdog != NULL && ob_linux_open_watchdog(&plat.watchdog_fd, a.watchdog, err, sizeof err) != 0) {
        fprintf(stderr, "boomctl-c: %s\n", err);
        return 2;
    }
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    printf("controller: boomctl-c, law %s, reference %s, CAN %s, IMU %s; ", LAWS[a.law],
           strcmp(a.scenario, "lab") == 0 ? "sine" : "terrain", a.can, a.serial);
    if (a.duration_s > 0.0) {
        printf("%g s\n", a.duration_s);
    } else {
        printf("until SIGINT/SIGTERM\n");
    }
    fflush(stdout);
    ob_loop_init(&loop);
    plat.t0_ns = ob_linux_mono_ns();
    t_next_ns = plat.t0_ns;
    if (a.duration_s > 0.0) {
        end_ns = plat.t0_ns + (long long)(a.duration_s * 1e9);
    }
    while (!g_stop) {
        long long now_ns;
        /* sleep to the application's next deadline (less the spin), then spin */
        t_next_ns = plat.t0_ns + (long long)(uint32_t)(ob_app_next_deadline(&app)) * 1000LL;
        if (!app.started) {
            t_next_ns = plat.t0_ns;
        }
        if (t_next_ns - ob_linux_mono_ns() > a.spin_us * 1000L) {
            ob_linux_sleep_until_ns(t_next_ns - a.spin_us * 1000L);
        }
        while (ob_linux_mono_ns() < t_next_ns) {
        }
        now_ns = ob_linux_mono_ns();
        if (end_ns != 0 && now_ns >= end_ns) {
            break;
        }
        now_us = ob_plat_now_us(&plat);
        ob_loop_tick(&loop, &app, &plat, now_us);
        monitor(&mon, &app, a.arm ? &cab : NULL, now_us);
        if (!a.quiet && app.stats.ticks > 0u
            && app.stats.ticks % 1000u == 0u) {
            fprintf(stderr, "t=%7.1f s  %-8s beta=%+6.2f deg x1d=%+6.2f deg u=%+6.2f V faults=0x%x  overruns=%u "
                            "max_late=%u us\n",
                    (double)now_us / 1e6, MODES[app.core.sup.mode], (double)app.core.telemetry.beta_rad * 57.29578,
                    (double)app.core.telemetry.x1d_rad * 57.29578, (double)app.core.telemetry.u_law_v,
                    app.core.telemetry.faults, app.stats.overruns, app.stats.max_late_us);
        }
    }
    /* the safe state: disarm, then SAFE_TICKS more ticks on the schedule, so the neutral disabled command
     * goes out SAFE_TICKS / 2 times (VALVE_CMD every 2 ms) through the normal E2E path */
    ob_core_disarm(&app.core);
    for (k = 0; k < SAFE_TICKS; k++) {
        ob_linux_sleep_until_ns(plat.t0_ns + (long long)ob_app_next_deadline(&app) * 1000LL);
        ob_loop_tick(&loop, &app, &plat, ob_plat_now_us(&plat));
    }
    summary(stdout, &a, &app, &mon, &plat, sched, g_stop != 0, cal);
    fflush(stdout);
    if (a.stats_json != NULL) {
        char tmp[1024];
        FILE *o;
        snprintf(tmp, sizeof tmp, "%s.tmp", a.stats_json);
        o = fopen(tmp, "w");
        if (o != NULL) {
            summary(o, &a, &app, &mon, &plat, sched, g_stop != 0, cal);
            fflush(o);
            fsync(fileno(o));
            fclose(o);
            rename(tmp, a.stats_json);
        }
    }
    ob_linux_close_watchdog(plat.watchdog_fd, true);
    if (cab.fd >= 0) {
        close(cab.fd);
    }
    close(plat.can_fd);
    if (plat.serial_fd >= 0) {
        close(plat.serial_fd);
    }
    return 0;
}
