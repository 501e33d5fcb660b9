/* The Linux platform (boomctl-c): SocketCAN raw sockets, a termios serial port (or any readable path),
 * CLOCK_MONOTONIC, the Linux watchdog device, the calibration image in RAM slots. */
#ifndef OB_PLATFORM_LINUX_H
#define OB_PLATFORM_LINUX_H

#include "ob_platform.h"

struct ob_platform {
    int can_fd;
    int serial_fd;
    int watchdog_fd;
    long long t0_ns;
    bool bus_off;
    bool enable_line;
    uint32_t kicks;
    uint32_t serial_errors;
    uint16_t *nv_mem; /* 2 * OB_CAL_SLOT_LEN octets */
    ob_nv_t nv;
};

/* 0 ok; else -1 with a message in err (n octets) */
int ob_linux_open_can(int *fd, const char *channel, bool receive, char *err, unsigned n);
int ob_linux_open_serial(int *fd, const char *path, long baud, char *err, unsigned n);
int ob_linux_open_watchdog(int *fd, const char *path, char *err, unsigned n);
void ob_linux_close_watchdog(int fd, bool disarm);
long long ob_linux_mono_ns(void);
void ob_linux_sleep_until_ns(long long t_ns);
int ob_linux_can_write(int fd, const ob_frame_t *f);
/* the image (n octets) into RAM slot 0, slot 1 erased */
void ob_linux_nv_init(ob_platform_t *p, uint16_t *mem, const unsigned char *image, unsigned long n);

#endif
