/* fastclock: LD_PRELOAD for the command inside the UML guest (run-in-uml.sh, UML_FASTCLOCK=1, the default).
 *
 * Why: UML 6.1 has no working vDSO, so every clock_gettime() of a guest process is a real system call,
 * trapped through ptrace: 10-30 us each, against ~50 ns on the host. CPython and python-can read the clock
 * about 14 times per 1 ms tick (the loop's deadline, select() and sleep() deadlines, python-can's recv and
 * send), so `boom-sim serve` and `boomctl run` together spent most of the guest's single CPU reading the
 * clock, fell behind their 1 ms period and went SAFE on OVERRUN. Every other system call (SocketCAN
 * sockets, the pty, sleeping) still goes to the guest kernel.
 *
 * How: CLOCK_MONOTONIC and CLOCK_REALTIME are extrapolated from the TSC (constant and non-stop on the
 * hosts this runs on: run-in-uml.sh checks the constant_tsc and nonstop_tsc cpu flags) between readings
 * of the kernel's clock: a reading every 20 ms of TSC time re-anchors the extrapolation, and the rate is
 * the kernel's time over the TSC since the first reading (so it sharpens as the run goes on; the error
 * at 1 s is ~30 ppm of the 20 ms step, well under a microsecond). The result never goes backwards (it holds
 * at the last value until the kernel's clock catches up). The first 20 ms use the kernel's clock only.
 * Other clocks go to the kernel. One mutex per process (not a spin lock: the guest has one CPU); a forked
 * child keeps its parent's anchors. */
#define _GNU_SOURCE
#include <pthread.h>
#include <stdint.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>
#include <x86intrin.h>

#define RESYNC_NS 20000000LL

struct track {
    int have;              /* 0: no reading yet; 1: first reading only; 2: extrapolating */
    uint64_t tsc_first, tsc_anchor;
    int64_t ns_first, ns_anchor, ns_last;
    double ns_per_tick;
};

static struct track tracks[2]; /* [0] CLOCK_REALTIME, [1] CLOCK_MONOTONIC */
static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;

static void before_fork(void) { pthread_mutex_lock(&lock); }
static void after_fork(void) { pthread_mutex_unlock(&lock); }
__attribute__((constructor)) static void init(void) { pthread_atfork(before_fork, after_fork, after_fork); }

static int64_t kernel_ns(clockid_t id)
{
    struct timespec ts;
    syscall(SYS_clock_gettime, id, &ts);
    return (int64_t)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

static int64_t now_ns(clockid_t id, struct track *t)
{
    uint64_t tsc = __rdtsc();
    int64_t ns;
    if (t->have == 2) {
        ns = t->ns_anchor + (int64_t)((double)(tsc - t->tsc_anchor) * t->ns_per_tick);
        if (ns - t->ns_anchor < RESYNC_NS)
            goto out;
    }
    ns = kernel_ns(id);
    tsc = __rdtsc();
    if (t->have == 0) {
        t->tsc_first = tsc;
        t->ns_first = ns;
        t->have = 1;
    } else if (ns - t->ns_first >= RESYNC_NS && tsc > t->tsc_first) {
        t->ns_per_tick = (double)(ns - t->ns_first) / (double)(tsc - t->tsc_first);
        t->tsc_anchor = tsc;
        t->ns_anchor = ns;
        t->have = 2;
    }
out:
    if (ns < t->ns_last)
        ns = t->ns_last;
    t->ns_last = ns;
    return ns;
}

int clock_gettime(clockid_t id, struct timespec *ts)
{
    if (id != CLOCK_REALTIME && id != CLOCK_MONOTONIC)
        return (int)syscall(SYS_clock_gettime, id, ts);
    pthread_mutex_lock(&lock);
    int64_t ns = now_ns(id, &tracks[id == CLOCK_MONOTONIC]);
    pthread_mutex_unlock(&lock);
    ts->tv_sec = ns / 1000000000LL;
    ts->tv_nsec = ns % 1000000000LL;
    return 0;
}
