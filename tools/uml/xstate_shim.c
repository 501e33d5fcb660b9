/*
 * xstate_shim.c: LD_PRELOAD shim that lets Debian's user-mode-linux 6.1 run on hosts whose XSAVE area is
 * larger than the 2696 bytes UML was built for (AVX-512 + AMX hosts: 11008 bytes).
 *
 * UML restores its guest processes' FP state with ptrace(PTRACE_SETREGSET, NT_X86_XSTATE) and its own,
 * shorter length; the host kernel rejects any such call whose length is not the host's full size with
 * EFAULT, and UML panics ("ptrace set fp regs failed, errno = 14"). Here a short SETREGSET is widened: read
 * the tracee's full state, overlay UML's prefix, take the XSTATE_BV bits of the components inside that
 * prefix from UML and the rest from the current state, and write the full size. Everything else passes
 * through. Newer UML kernels probe the size themselves and need no shim.
 */
#define _GNU_SOURCE
#include <cpuid.h>
#include <dlfcn.h>
#include <errno.h>
#include <stdarg.h>
#include <stdint.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/syscall.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

#define PT_GETREGSET 0x4204
#define PT_SETREGSET 0x4205
#define NT_XSTATE 0x202
#define HDR_OFF 512 /* XSAVE header: XSTATE_BV at 512 */
#define BUF_LEN (64 * 1024)

typedef long (*ptrace_fn)(int, ...);
static ptrace_fn next_ptrace;
static size_t host_len; /* learned from the first GETREGSET */
static char buf_static[BUF_LEN] __attribute__((aligned(64)));
static volatile int buf_busy;

static long sys_ptrace(long req, pid_t pid, void *addr, void *data)
{
    return syscall(SYS_ptrace, req, (long)pid, addr, data);
}

/* XSAVE components (standard format) that lie wholly inside [0, len). */
static uint64_t components_within(size_t len)
{
    uint64_t mask = len >= HDR_OFF ? 3u : 0u; /* x87, SSE: legacy area */
    for (unsigned i = 2; i < 63; i++) {
        unsigned size, off, flags, d;
        __cpuid_count(0xd, i, size, off, flags, d);
        if (size == 0 || (flags & 1)) /* absent, or supervisor state */
            continue;
        if ((size_t)off + size <= len)
            mask |= 1ull << i;
    }
    return mask;
}

static long widened_setregset(pid_t pid, struct iovec *uiov)
{
    static uint64_t mask;
    static size_t mask_len;
    size_t ulen = uiov->iov_len;
    char *buf = buf_static;
    int mapped = 0;
    long r;
    if (__sync_lock_test_and_set(&buf_busy, 1)) { /* re-entered from a signal: own buffer */
        buf = mmap(NULL, BUF_LEN, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
        if (buf == MAP_FAILED) {
            errno = ENOMEM;
            return -1;
        }
        mapped = 1;
    }
    struct iovec giov = {buf, BUF_LEN};
    r = sys_ptrace(PT_GETREGSET, pid, (void *)NT_XSTATE, &giov);
    if (r < 0)
        goto out;
    host_len = giov.iov_len;
    if (ulen >= host_len || ulen < HDR_OFF + 64) {
        r = sys_ptrace(PT_SETREGSET, pid, (void *)NT_XSTATE, uiov);
        goto out;
    }
    if (mask_len != ulen) {
        mask = components_within(ulen);
        mask_len = ulen;
    }
    uint64_t cur_bv, bv;
    memcpy(&cur_bv, buf + HDR_OFF, 8);
    memcpy(buf, uiov->iov_base, ulen);
    memcpy(&bv, buf + HDR_OFF, 8);
    bv = (bv & mask) | (cur_bv & ~mask);
    memcpy(buf + HDR_OFF, &bv, 8);
    struct iovec siov = {buf, host_len};
    r = sys_ptrace(PT_SETREGSET, pid, (void *)NT_XSTATE, &siov);
out : {
    int e = errno;
    if (mapped)
        munmap(buf, BUF_LEN);
    else
        __sync_lock_release(&buf_busy);
    errno = e;
}
    return r;
}

long ptrace(int req, ...)
{
    va_list ap;
    va_start(ap, req);
    pid_t pid = va_arg(ap, pid_t);
    void *addr = va_arg(ap, void *);
    void *data = va_arg(ap, void *);
    va_end(ap);
    if (req == PT_SETREGSET && (long)addr == NT_XSTATE && data) {
        struct iovec *iov = data;
        if (host_len == 0 || iov->iov_len < host_len)
            return widened_setregset(pid, iov);
    }
    if (!next_ptrace)
        next_ptrace = (ptrace_fn)dlsym(RTLD_NEXT, "ptrace");
    return next_ptrace(req, pid, addr, data);
}
