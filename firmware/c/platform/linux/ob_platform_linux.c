/* The Linux platform functions (ob_platform.h). */
#define _DEFAULT_SOURCE
#include "ob_platform_linux.h"

#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <linux/watchdog.h>
#include <net/if.h>
#include <stdio.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

long long ob_linux_mono_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long long)t.tv_sec * 1000000000LL + (long long)t.tv_nsec;
}

void ob_linux_sleep_until_ns(long long t_ns)
{
    struct timespec t;
    t.tv_sec = (time_t)(t_ns / 1000000000LL);
    t.tv_nsec = (long)(t_ns % 1000000000LL);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, NULL) == EINTR) {
    }
}

uint32_t ob_plat_now_us(ob_platform_t *p)
{
    return (uint32_t)(((ob_linux_mono_ns() - p->t0_ns) / 1000LL) & 0xFFFFFFFFLL);
}

int ob_linux_open_can(int *fd, const char *channel, bool receive, char *err, unsigned n)
{
    struct sockaddr_can addr;
    struct ifreq ifr;
    can_err_mask_t mask = CAN_ERR_MASK;
    int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
    if (s < 0) {
        snprintf(err, n, "SocketCAN socket: %s", strerror(errno));
        return -1;
    }
    memset(&ifr, 0, sizeof ifr);
    strncpy(ifr.ifr_name, channel, IFNAMSIZ - 1);
    if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) {
        snprintf(err, n, "CAN interface %s: %s", channel, strerror(errno));
        close(s);
        return -1;
    }
    memset(&addr, 0, sizeof addr);
    addr.can_family = AF_CAN;
    addr.can_ifindex = ifr.ifr_ifindex;
    if (receive) {
        (void)setsockopt(s, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &mask, sizeof mask);
    } else {
        (void)setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, NULL, 0); /* a sender only: reads nothing */
    }
    if (bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) {
        snprintf(err, n, "bind %s: %s", channel, strerror(errno));
        close(s);
        return -1;
    }
    (void)fcntl(s, F_SETFL, fcntl(s, F_GETFL) | O_NONBLOCK);
    *fd = s;
    return 0;
}

static speed_t speed_of(long baud)
{
    switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    case 460800: return B460800;
    case 921600: return B921600;
    default: return 0;
    }
}

int ob_linux_open_serial(int *fd, const char *path, long baud, char *err, unsigned n)
{
    struct termios t;
    int s = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (s < 0) {
        snprintf(err, n, "cannot open serial port '%s': %s", path, strerror(errno));
        return -1;
    }
    if (isatty(s) && tcgetattr(s, &t) == 0) {
        speed_t sp = speed_of(baud);
        if (sp == 0) {
            snprintf(err, n, "--baud %ld: not a termios rate", baud);
            close(s);
            return -1;
        }
        cfmakeraw(&t);
        cfsetispeed(&t, sp);
        cfsetospeed(&t, sp);
        t.c_cc[VMIN] = 0;
        t.c_cc[VTIME] = 0;
        (void)tcsetattr(s, TCSANOW, &t);
    }
    *fd = s;
    return 0;
}

int ob_linux_open_watchdog(int *fd, const char *path, char *err, unsigned n)
{
    int s = open(path, O_WRONLY);
    if (s < 0) {
        snprintf(err, n, "cannot open watchdog '%s': %s", path, strerror(errno));
        return -1;
    }
    *fd = s;
    return 0;
}

void ob_linux_close_watchdog(int fd, bool disarm)
{
    if (fd < 0) {
        return;
    }
    if (disarm) {
        (void)write(fd, "V", 1); /* the magic close: a clean stop disarms it */
    }
    close(fd);
}

int ob_linux_can_write(int fd, const ob_frame_t *f)
{
    struct can_frame cf;
    uint16_t i;
    memset(&cf, 0, sizeof cf);
    cf.can_id = (canid_t)f->id;
    cf.can_dlc = (unsigned char)f->dlc;
    for (i = 0; i < f->dlc && i < 8u; i++) {
        cf.data[i] = (unsigned char)(f->octets[i] & 0xFFu);
    }
    return write(fd, &cf, sizeof cf) == (ssize_t)sizeof cf ? 0 : -1;
}

int16_t ob_plat_can_send(ob_platform_t *p, const ob_frame_t *f)
{
    return (int16_t)ob_linux_can_write(p->can_fd, f);
}

int16_t ob_plat_can_recv(ob_platform_t *p, ob_frame_t *f)
{
    struct can_frame cf;
    uint16_t i;
    ssize_t r = read(p->can_fd, &cf, sizeof cf);
    if (r < 0) {
        return (errno == EAGAIN || errno == EWOULDBLOCK) ? 0 : -1;
    }
    if (r != (ssize_t)sizeof cf) {
        return -1;
    }
    f->id = (uint32_t)cf.can_id;
    f->dlc = cf.can_dlc;
    for (i = 0; i < 8u; i++) {
        f->octets[i] = i < cf.can_dlc ? (uint16_t)cf.data[i] : 0u;
    }
    if ((cf.can_id & CAN_ERR_FLAG) != 0u && (cf.can_id & CAN_ERR_BUSOFF) != 0u) {
        p->bus_off = true;
    }
    return 1;
}

int32_t ob_plat_serial_read(ob_platform_t *p, uint16_t *octets, uint32_t max)
{
    unsigned char b[OB_LOOP_SERIAL_CHUNK];
    uint32_t i;
    ssize_t r;
    if (p->serial_fd < 0) {
        return 0;
    }
    r = read(p->serial_fd, b, max < sizeof b ? max : sizeof b);
    if (r < 0) {
        if (errno != EAGAIN && errno != EWOULDBLOCK) {
            p->serial_errors++;
        }
        return 0;
    }
    for (i = 0; i < (uint32_t)r; i++) {
        octets[i] = b[i];
    }
    return (int32_t)r;
}

void ob_plat_watchdog_kick(ob_platform_t *p)
{
    p->kicks++;
    if (p->watchdog_fd >= 0) {
        (void)ioctl(p->watchdog_fd, WDIOC_KEEPALIVE, 0);
    }
}

void ob_plat_valve_enable(ob_platform_t *p, bool on)
{
    p->enable_line = on; /* no separate line on this host: VALVE_CMD's Enable carries it */
}

bool ob_plat_bus_off(ob_platform_t *p)
{
    return p->bus_off;
}

static int16_t nv_read(void *ctx, uint16_t slot, uint32_t offset, uint16_t *octets, uint32_t n)
{
    ob_platform_t *p = (ob_platform_t *)ctx;
    uint32_t i;
    if (slot > 1u || offset > OB_CAL_SLOT_LEN || n > OB_CAL_SLOT_LEN - offset) {
        return -1;
    }
    for (i = 0; i < n; i++) {
        octets[i] = p->nv_mem[slot * OB_CAL_SLOT_LEN + offset + i];
    }
    return 0;
}

static int16_t nv_write(void *ctx, uint16_t slot, uint32_t offset, const uint16_t *octets, uint32_t n)
{
    ob_platform_t *p = (ob_platform_t *)ctx;
    uint32_t i;
    if (slot > 1u || offset > OB_CAL_SLOT_LEN || n > OB_CAL_SLOT_LEN - offset) {
        return -1;
    }
    for (i = 0; i < n; i++) {
        p->nv_mem[slot * OB_CAL_SLOT_LEN + offset + i] = (uint16_t)(octets[i] & 0xFFu);
    }
    return 0;
}

void ob_linux_nv_init(ob_platform_t *p, uint16_t *mem, const unsigned char *image, unsigned long n)
{
    /* slot 0 as the bench flashes it: a slot header (sequence 1) and the image's octets as given (what
     * does not fit is cut, so the reader names the reason of a wrong one); slot 1 erased */
    uint16_t h[OB_CAL_SLOT_HEADER_LEN] = {0x4Fu, 0x42u, 0x43u, 0x53u, 1u, 0u, 0u, 0u, 0u, 0u, 0u, 0u};
    uint32_t c = ob_crc32_update(0u, h, 8u);
    uint32_t i;
    p->nv_mem = mem;
    p->nv.ctx = p;
    p->nv.read = nv_read;
    p->nv.write = nv_write;
    for (i = 0; i < 2u * OB_CAL_SLOT_LEN; i++) {
        mem[i] = 0xFFu;
    }
    for (i = 0; i < 4u; i++) {
        h[8u + i] = (uint16_t)((c >> (8u * i)) & 0xFFu);
    }
    for (i = 0; i < OB_CAL_SLOT_HEADER_LEN; i++) {
        mem[i] = h[i];
    }
    for (i = 0; i < n && i < OB_CAL_IMAGE_LEN; i++) {
        mem[OB_CAL_SLOT_HEADER_LEN + i] = image[i];
    }
}
