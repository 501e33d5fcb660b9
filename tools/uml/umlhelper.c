/* umlhelper: what the UML guest's init needs and a minimal root filesystem may lack.
 *   umlhelper insmod FILE.ko...   finit_module(2) each (already loaded is fine)
 *   umlhelper drain TTY...        tcdrain(3) each tty, so the command's last output reaches the host
 *   umlhelper poweroff            sync(2), then reboot(RB_POWER_OFF): UML exits              */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/reboot.h>
#include <sys/syscall.h>
#include <termios.h>
#include <unistd.h>

int main(int argc, char **argv)
{
    int rc = 0;
    if (argc >= 2 && !strcmp(argv[1], "insmod")) {
        for (int i = 2; i < argc; i++) {
            int fd = open(argv[i], O_RDONLY | O_CLOEXEC);
            if (fd < 0 || (syscall(SYS_finit_module, fd, "", 0) != 0 && errno != EEXIST)) {
                fprintf(stderr, "insmod %s: %s\n", argv[i], strerror(errno));
                rc = 1;
            }
            if (fd >= 0)
                close(fd);
        }
        return rc;
    }
    if (argc >= 2 && !strcmp(argv[1], "drain")) {
        for (int i = 2; i < argc; i++) {
            int fd = open(argv[i], O_WRONLY | O_NOCTTY | O_CLOEXEC);
            if (fd < 0 || tcdrain(fd) != 0)
                rc = 1;
            if (fd >= 0)
                close(fd);
        }
        return rc;
    }
    if (argc == 2 && !strcmp(argv[1], "poweroff")) {
        sync();
        reboot(RB_POWER_OFF);
        perror("reboot");
        return 1;
    }
    fprintf(stderr, "usage: umlhelper insmod FILE... | drain TTY... | poweroff\n");
    return 2;
}
